"""Track a video from Python as ``glaam track`` does: models resolved, person model, output files.

For example (``glaam.track`` is :func:`track`)::

    result = glaam.track("my_video.mp4", adapt=True, out="glaam-out/my_video")
    result.params        # (frames, 12): pose and action units, NaN where no face
    result.landmarks     # (frames, 113, 2): the CANDIDE-3 vertices in frame pixels
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

from glaam.activemodel import ActiveModel, default_model_path, load_active_model
from glaam.candide.locate import load_default_model
from glaam.candide.model import CandideModel
from glaam.errors import GlaamError, TooFewFitsError
from glaam.io.video import open_video
from glaam.outputs.files import TrackOutputs
from glaam.person.bootstrap import BootstrapReport, BootstrapSettings, bootstrap_person_model
from glaam.tracking.tracker import Tracker, TrackerSettings
from glaam.tracking.video import TrackResult, track_info, track_video
from glaam.warp import NormalisedLayout, make_backend, training_backend
from glaam.warp.base import WarpBackend

#: Frames the person bootstrap uses by default: a minute at 25 fps.  It tracks
#: them about 12 times (3 rounds, 9 mouth placements), so an hour-long video
#: would otherwise take 12 times its tracking time to adapt.
ADAPT_FRAMES = 1500


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def resolve_candide(candide: CandideModel | str | os.PathLike | None) -> CandideModel:
    """A :class:`CandideModel` as given, or read from a path, or the default file."""
    return candide if isinstance(candide, CandideModel) else load_default_model(candide)


def resolve_model(model: ActiveModel | str | os.PathLike | None, mode: str | None = None) -> ActiveModel:
    """An :class:`ActiveModel` as given, or read from a path, or the default generic model of ``mode``.

    Raises :class:`GlaamError` when the file is missing, or its mode is not ``mode``.
    """
    if isinstance(model, ActiveModel):
        active, path = model, None
    else:
        path = Path(model) if model is not None else default_model_path(mode or "gray")
        if model is None and not path.is_file():
            raise GlaamError(f"model file not found: {path}; train one with `glaam train "
                             f"../shared/data/faces-300w --out {path}` (or run `make demo`)")
        active = load_active_model(path)
    if mode and mode != active.mode:
        raise GlaamError(f"{path or 'the model'} is a {active.mode} model, not {mode}; "
                         f"train one with `glaam train ... --mode {mode}`")
    return active


def person_model(video, generic: ActiveModel, candide: CandideModel, backend: str | None = None,
                 settings: BootstrapSettings | None = None, fps: float | None = None,
                 log: Callable[[str], None] = _stderr) -> tuple[ActiveModel, BootstrapReport]:
    """A person-specific model bootstrapped from ``video`` with ``generic``, on a training backend.

    ``backend`` names it (``"gl"``, ``"cpu"``, ``None`` for the default);
    ``log`` receives the bootstrap's progress lines.  Raises
    :class:`GlaamError` for an unreadable video, and when the video holds too
    few well-converged fits.
    """
    open_video(video, fps=fps).close()  # a missing or unreadable video: its one-line error first
    generic.require_action_units(candide, "the generic model")
    warp = training_backend(backend, NormalisedLayout(candide))
    try:
        return bootstrap_person_model(candide, generic, warp, video, settings, progress=log)
    finally:
        warp.close()


def track(video, model: ActiveModel | str | os.PathLike | None = None, *, out=None, mode: str | None = None,
          adapt: bool = False, adapt_frames: int | None = None,
          candide: CandideModel | str | os.PathLike | None = None, backend: str | WarpBackend | None = None,
          overlay: bool = False, max_frames: int | None = None, fps: float | None = None,
          detector=None, finder="default", settings: TrackerSettings | None = None, keep_frames: bool = True,
          progress: bool = False, log: Callable[[str], None] = _stderr) -> TrackResult:
    """Track the face in ``video`` (a file OpenCV reads, or a folder of images).

    Parameters
    ----------
    video
        The video file or image folder.
    model
        An :class:`ActiveModel`, a model file, or ``None`` for the generic
        model of ``mode`` (:func:`glaam.activemodel.default_model_path`).
    out
        Write ``params.csv``, ``landmarks.csv``, ``track.fap``, ``timing.json``
        (and ``overlay.mp4`` with ``overlay``) into this folder; ``None``
        writes nothing.
    adapt
        First bootstrap a person-specific model from the first
        ``adapt_frames`` frames (default :data:`ADAPT_FRAMES`) with ``model`` as the generic one (saved as
        ``out/model.npz``); a video with too few good fits is tracked with
        ``model``, with a warning through ``log``.
    candide
        The CANDIDE-3 model, its file, or ``None`` for the default file.
    backend
        ``"gl"``, ``"cpu"``, ``None`` (GL when it works), or a backend
        instance (left open).
    max_frames, fps
        Track the first ``max_frames`` frames only; an image folder's rate.
    detector, finder, settings
        The tracker's (re)initialisation detector, face finder
        (:class:`~glaam.detect.finder.FaceFinder`; ``"default"`` the best
        installed, ``None`` no face checks) and settings.
    keep_frames
        Keep every frame's result in memory (the array properties of
        :class:`TrackResult`); ``False`` keeps totals only.

    Returns
    -------
    TrackResult
        Per-frame results and totals; ``out`` is the folder written.
    """
    candide = resolve_candide(candide)
    active = resolve_model(model, mode)
    active.require_action_units(candide)
    if max_frames is not None and max_frames < 1:
        raise GlaamError("--max-frames must be >= 1")
    out = Path(out) if out is not None else None
    if adapt:
        active = _adapted(video, active, candide, backend, out, adapt_frames, max_frames, fps, log)
    warp = backend if isinstance(backend, WarpBackend) else make_backend(backend, NormalisedLayout(candide))
    try:
        tracker = Tracker(candide, active, warp, detector=detector, settings=settings, finder=finder)
        source = open_video(video, fps=fps)
        with source:
            if out is None:
                return track_video(tracker, source, max_frames=max_frames, keep_frames=keep_frames,
                                   progress=progress)
            info = track_info(tracker, source)
            with TrackOutputs(out, info, candide, overlay=overlay) as outputs:
                result = track_video(tracker, source, max_frames=max_frames, keep_frames=keep_frames,
                                     progress=progress, on_frame=outputs.write)
            result.out = out
            return result
    finally:
        if warp is not backend:
            warp.close()


def _adapted(video, generic: ActiveModel, candide: CandideModel, backend, out: Path | None, adapt_frames: int,
             max_frames: int | None, fps: float | None, log) -> ActiveModel:
    adapt_frames = ADAPT_FRAMES if adapt_frames is None else adapt_frames
    frames = min(adapt_frames, max_frames or adapt_frames)
    if frames < 3:
        raise GlaamError("--adapt needs --adapt-frames and --max-frames >= 3")
    name = backend.name if isinstance(backend, WarpBackend) else backend
    try:
        person, report = person_model(video, generic, candide, name, BootstrapSettings(max_frames=frames), fps, log)
    except TooFewFitsError as exc:
        log(f"warning: cannot adapt the model to this video ({exc}); tracking with the generic model")
        return generic
    if out is not None:
        person.save(out / "model.npz")
        log(f"{out / 'model.npz'}: person-specific model, {report.seconds:.1f} s ({report})")
    return person
