"""Track a video from Python as ``glaam track`` does: models resolved, person model, output files.

For example (``glaam.track`` is :func:`track`)::

    result = glaam.track("my_video.mp4", out="glaam-out/my_video")
    result.params        # (frames, 12): pose and action units, NaN where no face
    result.landmarks     # (frames, 113, 2): the CANDIDE-3 vertices in frame pixels
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from glaam._version import __version__
from glaam.activemodel import ActiveModel, default_model_path, load_active_model
from glaam.candide.locate import load_default_model
from glaam.candide.model import CandideModel
from glaam.errors import GlaamError, TooFewFitsError
from glaam.io import signals
from glaam.io.atomic import output_folder
from glaam.io.video import VideoSource, open_video
from glaam.outputs.files import TrackOutputs
from glaam.person.bootstrap import BootstrapSettings, bootstrap_person_model
from glaam.person.teacher import (LandmarkStarts, TeacherSettings, teach_person_model, teacher_available,
                                  teacher_options)
from glaam.tracking import kernel
from glaam.tracking.tracker import Tracker, TrackerSettings
from glaam.tracking.video import TrackResult, track_info, track_video
from glaam.warp import NormalisedLayout, make_backend
from glaam.warp.base import WarpBackend

#: Frames the person bootstrap uses by default: a minute at 25 fps.  It tracks
#: them about 12 times (3 rounds, 9 mouth placements), so an hour-long video
#: would otherwise take 12 times its tracking time to adapt.  The landmark
#: teacher labels a fixed number of frames whatever the video's length, so by
#: default it spreads them over the whole video: a person model learnt from the
#: first quarter of a clip alone loses the frames whose pose or expression the
#: rest holds (skyreels_2: half its frames; jocker: a quarter).
ADAPT_FRAMES = 1500
#: a video whose frames come to at most this many bytes is decoded once: the labelling's pass
#: keeps them and the tracking pass reads them from memory (:func:`hold_short`): a 512x512 clip
#: of 13 s at 25 frames a second, 720p of 3.6 s; a second decoding costs a 512x512 HEVC clip
#: about 4 ms a frame and a reader thread beside the tracker, where the tracker alone takes 1
HOLD_BYTES = 256 << 20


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
        if model is None and not path.exists():
            raise GlaamError(f"model file not found: {path}; train one with `glaam train "
                             f"../shared/data/faces-300w --out {path}` (or run `make demo`)")
        active = load_active_model(path)
    if mode and mode != active.mode:
        raise GlaamError(f"{path or 'the model'} is a {active.mode} model, not {mode}; "
                         f"train one with `glaam train ... --mode {mode}`")
    return active


def person_model(video, generic: ActiveModel, candide: CandideModel, backend: str | None = None,
                 settings: BootstrapSettings | TeacherSettings | None = None,
                 log: Callable[[str], None] = _stderr, source=None, layout: NormalisedLayout | None = None):
    """A person-specific model learnt from ``video`` with ``generic``, on a training backend.

    ``settings`` chooses the route: :class:`~glaam.person.teacher.TeacherSettings`
    trains on frames the landmark teacher labelled
    (:func:`~glaam.person.teacher.teach_person_model`),
    :class:`~glaam.person.bootstrap.BootstrapSettings` (the default)
    bootstraps from the generic model's own fits.  ``backend`` names the
    backend (``"gl"``, ``"cpu"``, ``None`` for the default); ``log``
    receives the progress lines; ``source``: ``video`` already open
    (:class:`~glaam.io.video.VideoSource`), which the teacher labels from;
    ``layout``: ``candide``'s, made already (it takes tens of milliseconds).
    Returns ``(model, report)``.  Raises
    :class:`GlaamError` for an unreadable video, and
    :class:`~glaam.errors.TooFewFitsError` when the video holds too few usable frames.
    """
    generic.require_action_units(candide, "the generic model")
    warp = make_backend(backend, layout or NormalisedLayout(candide))
    try:
        if isinstance(settings, TeacherSettings):
            return teach_person_model(candide, generic, warp, video, settings, progress=log, source=source)
        return bootstrap_person_model(candide, generic, warp, video, settings, progress=log)
    finally:
        warp.close()


def uses_teacher(teacher: bool | None) -> bool:
    """Whether to use the landmark teacher: ``teacher`` as given, ``None`` where it is installed.

    Raises :class:`GlaamError` when it is asked for and not installed.
    """
    if teacher and not teacher_available():
        raise GlaamError("the landmark teacher is not installed: pip install 'glaam[teacher]'")
    return teacher_available() if teacher is None else bool(teacher)


def person_settings(adapt_frames: int | None = None, teacher: bool | None = None,
                    max_frames: int | None = None) -> BootstrapSettings | TeacherSettings:
    """How ``glaam track`` learns a person model: with the landmark teacher where it is
    installed (``teacher=None``) or asked for, else by bootstrap; from the first
    ``adapt_frames`` frames, or by default the whole video for the teacher and
    :data:`ADAPT_FRAMES` for the bootstrap, and at most the ``max_frames`` tracked.

    Raises :class:`GlaamError` when the teacher is asked for and not installed, and for fewer
    than 3 frames.
    """
    teacher = uses_teacher(teacher)
    if adapt_frames is None and not teacher:
        adapt_frames = ADAPT_FRAMES
    limits = [n for n in (adapt_frames, max_frames) if n is not None]
    frames = min(limits) if limits else None
    if frames is not None and frames < 3:
        raise GlaamError("--adapt needs --adapt-frames and --max-frames >= 3")
    return TeacherSettings(max_frames=frames) if teacher else BootstrapSettings(max_frames=frames)


def track(video, model: ActiveModel | str | os.PathLike | None = None, *, out=None, mode: str | None = None,
          adapt: bool | None = None, adapt_frames: int | None = None, teacher: bool | None = None,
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
        First learn a person-specific model from the first ``adapt_frames``
        frames (default: the whole video with the teacher, :data:`ADAPT_FRAMES`
        by bootstrap; :func:`person_settings`) with ``model`` as the generic
        one, saved as ``out/model.npz`` and reused by the next run on the
        same video and generic model; a video with too few good
        fits is tracked with ``model``, with a warning through ``log``.
        ``None`` (the default): adapt unless ``model`` is a person model
        (:attr:`~glaam.activemodel.ActiveModel.is_person_model`).
    teacher
        Use dlib's landmark teacher (``glaam[teacher]``): the person model
        learns from frames it labelled, and the tracker also starts from its
        landmarks over each face it (re)finds, or whose fit's error jumps
        (:class:`~glaam.person.teacher.LandmarkStarts`).  ``False``: the
        person model is bootstrapped from the generic model's own fits, and
        re-initialisation starts from the detector's box alone.  ``None``:
        the teacher where it is installed.
    candide
        The CANDIDE-3 model, its file, or ``None`` for the default file.
    backend
        ``"gl"``, ``"cpu"``, ``None`` (GL on a GPU, else the CPU), or a backend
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
    if max_frames is not None and max_frames < 1:
        raise GlaamError("--max-frames must be >= 1")
    candide = resolve_candide(candide)
    active = resolve_model(model, mode)
    if adapt_frames is not None and adapt is False:
        raise GlaamError("--adapt-frames is for learning a person model, which --no-adapt leaves out")
    if adapt is None:
        adapt = not active.is_person_model
        if adapt_frames is not None and not adapt:
            raise GlaamError("--adapt-frames is for learning a person model, and the model is one already, "
                             "used as it is (--adapt learns from it anyway)")
    use_teacher = uses_teacher(teacher)
    active.require_action_units(candide)
    layout = backend.layout if isinstance(backend, WarpBackend) else NormalisedLayout(candide)
    active.require_layout(layout, str(model) if model is not None and not isinstance(model, ActiveModel)
                          else "the model")
    source = open_video(video, fps=fps)  # a missing or unreadable video: its one-line error before any work
    with source:
        out = output_folder(out) if out is not None else None  # a bad --out: its error before any work
        warp = backend if isinstance(backend, WarpBackend) else make_backend(backend, layout)
        settings = _search_for_length(settings, source.n_frames, max_frames)
        try:
            if adapt:
                trainer = backend.name if isinstance(backend, WarpBackend) else backend
                active = _adapted(video, active, candide, trainer, out, adapt_frames, max_frames, use_teacher,
                                  log, source, warp.layout)
            box_starts = None
            if use_teacher and finder is not None:
                box_starts = LandmarkStarts(candide, active.shape_levels)
            tracker = Tracker(candide, active, warp, detector=detector, settings=settings, finder=finder,
                              box_starts=box_starts)
            if out is None:
                return track_video(tracker, source, max_frames=max_frames, keep_frames=keep_frames,
                                   progress=progress)
            # a stop signal while the outputs close waits for them: they close complete
            with signals.deferred(drop_late=True), \
                    TrackOutputs(out, track_info(tracker, source), candide, overlay=overlay) as outputs:
                result = track_video(tracker, source, max_frames=max_frames, keep_frames=keep_frames,
                                     progress=progress, on_frame=outputs.write)
                outputs.close(result.status, result.signum)
            result.out = out
            return result
        finally:
            if warp is not backend:
                warp.close()


def hold_short(source: VideoSource, max_bytes: int | None = None) -> bool:
    """Have ``source`` keep its frames in its next pass (:meth:`~glaam.io.video.VideoSource.hold`)
    where the video's declared frames, as BGR ``uint8`` arrays (``n_frames x H x W x 3`` bytes),
    come to at most ``max_bytes`` (default :data:`HOLD_BYTES`); whether it was asked to."""
    max_bytes = HOLD_BYTES if max_bytes is None else max_bytes
    w, h = source.frame_size
    if not source.n_frames or source.n_frames * w * h * 3 > max_bytes:
        return False
    source.hold(max_bytes)
    return True


def _search_for_length(settings: TrackerSettings | None, n_frames: int | None, max_frames: int | None):
    """``settings`` with an ``"auto"`` search resolved for the video's length
    (:func:`glaam.tracking.kernel.kernel_for`: short videos are searched with NumPy, which needs no loading)."""
    settings = settings or TrackerSettings()
    if settings.search.kernel != "auto":
        return settings
    lengths = [n for n in (n_frames, max_frames) if n is not None]
    chosen = kernel.kernel_for(min(lengths) if lengths else None)
    return dataclasses.replace(settings, search=dataclasses.replace(settings.search, kernel=chosen))


def file_fingerprint(path: str | os.PathLike) -> str:
    """What identifies a video file's content cheaply: its size, modification time and the
    SHA-256 of its first and last MiB (a folder: the names, sizes and times of its files)."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(path.iterdir()):
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode("utf-8", "surrogateescape"))
        return h.hexdigest()
    st = path.stat()
    h.update(f"{st.st_size}:{st.st_mtime_ns}:".encode())
    with open(path, "rb") as f:
        h.update(f.read(1 << 20))
        if st.st_size > 2 << 20:
            f.seek(-(1 << 20), os.SEEK_END)
            h.update(f.read())
    return h.hexdigest()


def model_fingerprint(active: ActiveModel) -> str:
    """The SHA-256 of a model's arrays: the same for the same model, whatever file holds it."""
    h = hashlib.sha256()
    for a in (active.texture.mean, active.texture.components, active.update, active.shape_levels):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def person_cache_key(video, generic: ActiveModel, settings) -> dict:
    """What a cached person model must have been made from to be reused: the video, the generic
    model, the route and its settings (the teacher's options with them), and this glaam."""
    key = {"video": file_fingerprint(video), "generic": model_fingerprint(generic),
           "route": type(settings).__name__, "settings": repr(settings), "glaam": __version__}
    if isinstance(settings, TeacherSettings):
        key["teacher"] = teacher_options()
    return key


def _cached_person(path: Path, key: dict) -> ActiveModel | None:
    if not path.is_file():
        return None
    try:
        cached = load_active_model(path)
    except GlaamError:
        return None  # unreadable: made again
    return cached if cached.training.get("cache") == key else None


def _adapted(video, generic: ActiveModel, candide: CandideModel, backend, out: Path | None,
             adapt_frames: int | None, max_frames: int | None, teacher: bool | None, log, source=None,
             layout=None) -> ActiveModel:
    settings = person_settings(adapt_frames, teacher, max_frames)
    key = person_cache_key(video, generic, settings)
    if out is not None and (cached := _cached_person(out / "model.npz", key)) is not None:
        log(f"{out / 'model.npz'}: the person model made from this video and generic model before, reused")
        return cached
    if source is not None and isinstance(settings, TeacherSettings) and adapt_frames is None \
            and max_frames is None:
        hold_short(source)
    try:
        person, report = person_model(video, generic, candide, backend, settings, log, source, layout)
    except TooFewFitsError as exc:
        log(f"warning: cannot adapt the model to this video ({exc}); tracking with the generic model")
        return generic
    person.training = dict(person.training) | {"cache": key}
    if out is not None:
        person.save(out / "model.npz")
        log(f"{out / 'model.npz'}: person-specific model, {report.seconds:.1f} s ({report})")
    return person
