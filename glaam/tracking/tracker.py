"""Frame-to-frame tracking: search from the last frame, re-initialise on failure.

Per frame: crop the working window around the predicted parameters (the
last fit plus the last motion), upload it once, run
:class:`~glaam.tracking.search.FixedUpdateSearch` from there; when that ends
well above the last frame's error, search again from the last fit itself.  The fit is kept
when it is *plausible* (finite, within the parameter ranges below, the face
on the frame) and its error is under the model's failure threshold, or has
been above it for fewer than ``error_patience`` frames (the paper
re-initialises when the error *stays* high); a fit above the threshold is
first retried at the other start scales.  Otherwise, and on the first frame
or after a shot cut, the face detector (:mod:`glaam.detect.finder`) finds
the faces, and each is tried in order of prominence (the largest, then the
nearest the frame's centre; the one the track was on first when it was lost
recently, without a cut) from its box at a few scales (turned as the detector
saw the face, and from the last good fit when that lies on it, and from the
starts ``box_starts`` gives over the box, as they are: the landmark teacher's
fit of the face, :class:`glaam.person.teacher.LandmarkStarts`); the first
face with a plausible fit under the threshold whose box agrees with the
detection's is taken.  A frame
without one reports ``success = False`` and the next frame re-initialises
again.  A fit that leaves a person model's recorded action-unit range
(:func:`action_unit_bounds`) is re-initialised with every search held within
that range, from the last good pose with each recorded expression too; where
that finds nothing, it is searched again from itself held within the range,
and kept as it was where that fails too.

What the error cannot tell, two checks do.  Every fit's warped texture,
before normalisation, must have a face's structure
(:mod:`glaam.texture.structure`: contrast and sharpness), so a black, flat
or blurred frame is never a face whatever its error.  And a kept track is
re-confirmed by the detector on a crop around it every ``verify_interval``
frames and whenever its error jumps; the detector's box must agree with
the fit's in position and size (``agree_offset``, ``agree_ratio``: a
quarter of the inter-ocular distance, a step of the detector's pyramid).
A track whose face the detector does not find is dropped
(``success = False``) and the frame re-initialised; one it finds beside the
fit is re-initialised from the detector's box; one whose error jumped, on
the face it confirms, is also searched from the ``box_starts`` over that
box, and the lower error kept.  Re-initialised fits must
agree with their detector's box the same way.  ``confidence`` (0..1)
is 0.5 plus half the fit's margin under the error threshold for a face
reported, 0 otherwise.

Convention: frames are OpenCV BGR ``uint8`` ``(H, W, 3)``; parameters are in
frame pixels (:mod:`glaam.candide.pose`).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.detect.detectors import Detector, box_start, params_box, view_starts
from glaam.detect.finder import FaceBox, FaceFinder, default_finder
from glaam.io.images import to_mode
from glaam.texture.structure import texture_structure
from glaam.tracking import kernel
from glaam.tracking.residual_choice import choose_residual
from glaam.tracking.result import FrameResult
from glaam.tracking.search import FixedUpdateSearch, SearchSettings
from glaam.warp.base import WarpBackend
from glaam.warp.window import Window, cut_window


@dataclass(frozen=True)
class Plausibility:
    """Ranges outside which a fit is taken as lost (radians, AU levels)."""

    max_pitch: float = 0.9
    max_yaw: float = 1.0
    max_roll: float = 1.0
    #: beyond 2 units an action unit has left CANDIDE's sense; pursed lips fit
    #: the lip stretcher down to about -2
    au_range: tuple[float, float] = (-2.0, 2.5)
    #: a person model whose training labels recorded their range
    #: (``training["action_unit_range"]``: the landmark teacher's, and those of
    #: ``glaam train`` on one person's labelled frames) keeps each
    #: unit within it, widened on each side by this fraction of its width plus
    #: ``person_pad`` units: the labels span the video's expressions, and a fit
    #: far outside them is a wrong minimum (a wide-open mouth fitted closed by
    #: the upper-lip raiser), not a new expression.  A tracked fit outside it
    #: is re-initialised within it; where no face the detector finds fits within
    #: it, the fit is searched again from itself held within it, and kept as it
    #: was where that fails too (a face the labels' expressions do not span)
    person_margin: float = 0.25
    person_pad: float = 0.1
    min_face_px: float = 24.0  # face width (the standard shape's, ~1.22 model units) in pixels


@dataclass(frozen=True)
class TrackerSettings:
    search: SearchSettings = field(default_factory=SearchSettings)
    plausibility: Plausibility = field(default_factory=Plausibility)
    #: failure threshold on the error, as a multiple of the training faces'
    #: 90th-percentile error (the model file records it).  Real frames sit
    #: well above a person model's training errors, so the factor is large;
    #: wrong fits are caught by the plausibility ranges, the texture's
    #: structure and the detector's confirmations, not by the error alone
    max_error_factor: float = 10.0
    #: a floor for that threshold (normalised units), for models whose
    #: training errors are tiny (synthetic, person-specific)
    min_max_error: float = 0.05
    #: shot cut: mean absolute difference of 32x24 green-channel thumbnails, 0..1
    shot_cut: float = 0.18
    #: relative scales tried around each detection
    init_scales: tuple[float, ...] = (1.0, 0.9, 1.1)
    #: rolls (radians) tried from each upright detector box, the face
    #: detectors' boxes carrying none: the update matrix is learned from
    #: perturbations of up to 0.1 radians (6 degrees), and a start 15 degrees off a rolled
    #: face can settle in another minimum
    init_rolls: tuple[float, ...] = (0.0, -0.26, 0.26)
    #: rolls tried from a box only when none of ``init_rolls``' starts gives a fit: a face
    #: held or filmed 20-35 degrees off upright, which dlib's upright detector still boxes,
    #: lies outside their reach (``benchmarks/altered_clips.py --alter rolled:20``)
    wide_rolls: tuple[float, ...] = (-0.52, 0.52)
    #: start each frame from a constant-velocity prediction (all parameters)
    #: of the last two frames.  Predicting the action units too matters on
    #: speech, where the mouth moves as much between frames as the head
    predict_motion: bool = True
    #: ... but a noisy action-unit velocity can throw the start off: when the
    #: search from the prediction ends above this multiple of the last frame's
    #: error, it is also run from the last fit itself and the better kept: it
    #: makes the action units' accuracy insensitive to tiny changes of the
    #: sample positions
    retry_factor: float = 1.5
    #: ... and above this fraction of the failure threshold, or whatever the error when the
    #: search accepted no step, so that an unconfirmed prediction cannot carry its velocity
    #: on from frame to frame.  Lower, the
    #: retry also fires on the error's frame-to-frame noise, and choosing the
    #: lower of two noisy errors there tracks the real clips' lips worse
    #: (``benchmarks/real_clips.py --bootstrap``).  An error jump under it
    #: does not call for a confirmation either (``verify_error_jump``)
    retry_floor: float = 0.3
    #: the working window is the face's extent at the starting parameters plus
    #: this margin (model units, ~0.16 of the face's width) all round: room
    #: for the search to move within one frame, and about half the pixels of
    #: the pose-independent square crop (the window costs as much as the search)
    window_margin: float = 0.2
    #: ... and its width and height rounded up to whole multiples of this many window pixels
    #: (:func:`~glaam.warp.window.working_window`'s ``size_step``: the far edges move out, the
    #: pixels stay): the GL backend keeps a frame texture per window size, and allocating one
    #: costs about 0.2 ms on llvmpipe, where a size wandering by a pixel a frame made a new
    #: size on every other frame of Table 1's sequence
    window_size_step: int = 8
    #: frames a geometrically plausible fit may stay above the error threshold
    #: before the tracker gives up on it and re-initialises ("when the error
    #: stays above a threshold"): a passing shadow or expression the texture
    #: model has not seen should not throw a good fit away
    error_patience: int = 12
    #: after losing the face, the last good fit is tried as a start (beside the
    #: detector's) for this many frames: the face rarely moves far meanwhile
    recall_frames: int = 25
    #: after each search, search again from its result with these action units
    #: moved (one restart per entry, each a tuple of ``(action unit, change)``;
    #: units the model lacks are ignored) and keep the lowest error.  The
    #: fixed update matrix is a local predictor, and a mouth whose lips part
    #: over the teeth can hold it in a worse minimum.  Off by default: each
    #: restart is another search.  The bootstrap uses them
    #: (:data:`glaam.person.bootstrap.MOUTH_RESTARTS`)
    restarts: tuple[tuple[tuple[str, float], ...], ...] = ()
    #: frames between the detector's confirmations of a kept track: 1.6 s at
    #: 25 fps.  A crop check costs ~1.5-2 ms (dlib), the time of 2-3 tracked
    #: frames, so this keeps it at a few percent of the tracking time, and
    #: under a tenth on 3-second clips (``benchmarks/verify_cost.py``)
    verify_interval: int = 40
    #: ... and a check when the error exceeds this multiple of the track's
    #: recent level (a running mean): a fit sliding off the face, or onto
    #: another, raises its error several times over, while expressions and
    #: turns move it by a few tens of percent from frame to frame.  Only
    #: above ``retry_floor`` of the failure threshold: a person model's
    #: errors on its own face are a hundredth of the threshold, where a
    #: frame's noise doubles them and a fit off the face is far above
    verify_error_jump: float = 2.5
    #: how closely a fit must agree with the detector's box of its face to be
    #: confirmed (the fit's box, :func:`~glaam.detect.detectors.params_box`,
    #: against the detector's): centres within this fraction of the wider box.
    #: 0.17 box widths is a quarter of the inter-ocular distance (the standard
    #: shape's outer eye corners lie 0.68 box widths apart): a fit farther off
    #: has left the face, though the face is still in the crop around it (the
    #: same face, for :meth:`~glaam.detect.finder.FaceBox.matches`, is half a
    #: box).  dlib's boxes of well-fitted faces lie within about 0.1 of theirs
    agree_offset: float = 0.17
    #: ... and widths within this ratio: one step of dlib's image pyramid
    #: (6/5), which quantises its boxes' sizes, and a tenth for its jitter
    agree_ratio: float = 1.3
    #: a face texture's least contrast, in [0, 1] intensity units (the gray
    #: texture's standard deviation): 6 gray levels.  The eyes, brows,
    #: nostrils and lips of a face differ from its skin by tens of levels in
    #: any usable exposure; a black or flat frame by the codec's noise (1-2)
    min_contrast: float = 6.0 / 255.0
    #: a face texture's least sharpness (:mod:`glaam.texture.structure`), as a
    #: fraction of the model's mean texture's.  The mean of many faces is
    #: smoother than any one of them, so a real face sits above it; a
    #: Gaussian blur of s texture pixels divides it by about 4 s^2, so 0.25
    #: rejects a face blurred by more than a texture pixel (~1/40 of its width)
    #: beyond the mean's own softness
    min_sharpness_factor: float = 0.25


def action_unit_bounds(active: ActiveModel, plausibility: Plausibility):
    """Each action unit's plausible range for ``active``: ``(low, high)`` ``(k,)`` arrays, or ``None``.

    The range its training labels recorded (``training["action_unit_range"]``,
    a person model's), widened by :attr:`Plausibility.person_margin` and
    :attr:`Plausibility.person_pad`, within :attr:`Plausibility.au_range`;
    ``None`` for a model without the record, and for a generic model (its
    labels are other people's).
    """
    record = active.training.get("action_unit_range")
    k = len(active.action_units)
    if record is None or not active.is_person_model or np.shape(record) != (2, k):
        return None
    low, high = np.asarray(record, float)
    widen = plausibility.person_margin * (high - low) + plausibility.person_pad
    lo, hi = plausibility.au_range
    return np.clip(low - widen, lo, hi), np.clip(high + widen, lo, hi)


@dataclass(frozen=True)
class PreparedFrame:
    """A video frame with the per-frame work that does not depend on the track done.

    :meth:`Tracker.prepare` makes it; :func:`~glaam.tracking.video.track_video`
    has the reader thread do so beside the tracker.  ``image`` is what the
    working windows are cropped from: the whole frame converted to gray for
    a gray model where it was prepared so (``convert``: Table 1's frames), else
    the frame itself (each window then converts its crop only).  ``thumb`` is the
    shot-cut thumbnail (:func:`shot_cut_thumbnail`); ``change`` its
    difference (:func:`thumbnail_change`) from ``previous``, the thumbnail of
    the frame before, when the preparer saw that frame (:meth:`Tracker.preparer`).

    Convention: ``bgr`` the OpenCV BGR (or gray) ``uint8`` frame; ``image``
    ``(H, W)`` gray or ``bgr`` itself, in the same pixels; ``thumb`` and
    ``previous`` ``uint8`` about ``24 x 32``; ``change`` in [0, 1] or None.
    """

    bgr: np.ndarray
    image: np.ndarray
    thumb: np.ndarray
    previous: np.ndarray | None = None
    change: float | None = None


def thumbnail_change(thumb: np.ndarray, previous: np.ndarray | None) -> float | None:
    """The mean absolute difference of two :func:`shot_cut_thumbnail` results, in [0, 1]; None without a previous one of the same shape."""
    if previous is None or previous.shape != thumb.shape:
        return None
    return cv2.norm(thumb, previous, cv2.NORM_L1) / (255.0 * thumb.size)


class FramePreparer:
    """:meth:`Tracker.prepare` over one video's frames in order, each with its change from the one before.

    Track-independent, so a reader thread runs it beside the tracker
    (:func:`~glaam.tracking.video.track_video`); the tracker uses ``change``
    when it processed that frame before too, and otherwise compares the
    thumbnails itself.
    """

    def __init__(self, tracker: Tracker, convert: bool = True):
        self._prepare, self._convert, self._thumb = tracker.prepare, convert, None

    def __call__(self, frame_bgr: np.ndarray) -> PreparedFrame:
        """Convention: ``frame_bgr`` an OpenCV BGR (or gray) ``uint8`` frame, the video's next."""
        prepared = self._prepare(frame_bgr, convert=self._convert)
        previous, self._thumb = self._thumb, prepared.thumb
        return PreparedFrame(prepared.bgr, prepared.image, prepared.thumb, previous,
                             thumbnail_change(prepared.thumb, previous))


def shot_cut_thumbnail(frame_bgr: np.ndarray) -> np.ndarray:
    """Point samples of the green channel (most of the luminance) on a 32x24 grid.

    A cut changes most of them, and they cost 30x less than a resize.

    Convention: ``frame_bgr`` BGR ``(H, W, 3)`` or gray ``(H, W)`` ``uint8``;
    the result ``uint8`` ``(~24, ~32)``, contiguous.
    """
    h, w = frame_bgr.shape[:2]
    grid = frame_bgr[h // 48 :: max(1, h // 24), w // 64 :: max(1, w // 32)]
    return np.ascontiguousarray(grid[..., 1] if grid.ndim == 3 else grid)


def restart_offsets(model: CandideModel, restarts) -> list[np.ndarray]:
    """:attr:`TrackerSettings.restarts` as parameter offsets ``(6 + k,)``, skipping units ``model`` lacks.

    >>> from glaam.candide.locate import load_default_model
    >>> restart_offsets(load_default_model(), [[("jaw_drop", -0.2)], [("eyes_closed", 1.0)]])[0][6:].tolist()
    [-0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    keys = list(model.action_unit_keys)
    out = []
    for restart in restarts:
        offset = np.zeros(6 + len(keys))
        for name, change in restart:
            if name in keys:
                offset[6 + keys.index(name)] += change
        if offset.any():
            out.append(offset)
    return out


#: ``box_starts(frame_bgr, box) -> [p, ...]``: starts ``(6 + k,)`` in frame pixels over the face
#: of ``box`` (a :class:`~glaam.detect.finder.FaceBox` of the finder) in the BGR ``uint8`` frame
BoxStarts = Callable[[np.ndarray, FaceBox], list]


class Tracker:
    """Tracks one face through a video, frame by frame."""

    def __init__(self, model: CandideModel, active: ActiveModel, backend: WarpBackend,
                 detector: Detector | None = None, shape_levels=None,
                 settings: TrackerSettings | None = None, residual=None,
                 finder: FaceFinder | None | str = "default", box_starts: BoxStarts | None = None):
        """``detector``: starting points for re-initialisation (``None``: every face
        ``finder`` finds).  ``finder``: the face detector that finds and
        confirms faces (``"default"``: :func:`~glaam.detect.finder.default_finder`;
        ``None``: no face checks, the detector's starts are trusted, as for
        synthetic video with a known start).  ``box_starts``: more starts over
        each face the finder finds at re-initialisation, and over the box it
        confirms for a fit whose error jumped, searched as they are
        (:data:`BoxStarts`; e.g. :class:`glaam.person.teacher.LandmarkStarts`)."""
        self.model = model
        self.active = active
        self.backend = backend
        self.settings = settings or TrackerSettings()
        self.residual_timings: dict[str, float] = {}
        if residual is None:
            residual, self.residual_timings = choose_residual(active, backend)
        self.search = FixedUpdateSearch(model, active, backend, self.settings.search, residual)
        self.finder = default_finder() if finder == "default" else finder
        self.detector = detector
        self.box_starts = box_starts
        if detector is None and self.finder is None:
            raise ValueError("Tracker needs a detector or a face finder")
        layout = backend.layout
        mean = np.asarray(active.texture.mean, np.float64).reshape(layout.n_pixels, -1)
        self.min_sharpness = self.settings.min_sharpness_factor * texture_structure(
            mean, np.ones(layout.n_pixels, bool), layout).sharpness
        self.shape_levels = np.asarray(active.shape_levels if shape_levels is None else shape_levels, float)
        p90 = float(active.training.get("error_p90", 0.0))
        self.max_error = max(self.settings.max_error_factor * p90, self.settings.min_max_error)
        self._face_width = float(np.ptp(model.standard_shape[:, 0]))  # model units (~1.22)
        self._restarts = restart_offsets(model, self.settings.restarts)
        # each fit's texture structure: compiled beside a compiled search, the same sums
        self._structure = (kernel.CompiledStructure(layout) if self.search.kernel == "compiled"
                           else lambda j, valid: texture_structure(j, valid, layout))
        self._au_bounds = action_unit_bounds(active, self.settings.plausibility)
        # the same as (low, high) pairs of Python floats: checked once a frame, on a fit's few units
        self._au_ranges = None if self._au_bounds is None else list(zip(*(b.tolist() for b in self._au_bounds)))
        examples = np.asarray(active.training.get("action_unit_examples", []), float)
        self._au_examples = examples if examples.ndim == 2 and examples.shape[1] == len(active.action_units) \
            else np.zeros((0, len(active.action_units)))
        self.reset()

    def reset(self) -> None:
        self.params: np.ndarray | None = None
        self._previous: np.ndarray | None = None  # the frame before, for the prediction
        self._thumb: np.ndarray | None = None
        self._high_error = 0  # consecutive frames kept above the error threshold
        self._last_good: tuple[int, np.ndarray] | None = None  # (frame index, params)
        self._last_error = float("inf")  # the error of the fit self.params
        self._verified_at = -1  # frame index of the last detector confirmation
        self._level = float("inf")  # running mean of the kept fits' errors

    def predicted(self) -> np.ndarray:
        """Where the search starts: the last fit, plus the last motion if enabled."""
        if not self.settings.predict_motion or self._previous is None:
            return self.params
        return self.params + (self.params - self._previous)

    # -- one frame -------------------------------------------------------------
    def prepare(self, frame_bgr: np.ndarray, convert: bool = True) -> PreparedFrame:
        """``frame_bgr`` with the per-frame work that does not depend on the track done (:class:`PreparedFrame`).

        ``convert``: convert the whole frame for a gray model (Table 1's
        frames, prepared before its timings: the tracker then only crops);
        else the windows convert their crops, a quarter of the frame's pixels
        or fewer (``glaam track``: less work in all, and a reader thread that
        decodes a large video's frames keeps up with the tracker sooner).
        Either way the windows hold the same pixels: the gray conversion is
        per pixel.

        Convention: ``frame_bgr`` an OpenCV BGR (or gray) ``uint8`` frame.
        """
        image = frame_bgr
        if convert and self.active.mode == "gray" and frame_bgr.ndim == 3:
            image = to_mode(frame_bgr, "gray")
        return PreparedFrame(frame_bgr, image, shot_cut_thumbnail(frame_bgr))

    def preparer(self, convert: bool = True) -> FramePreparer:
        """A :class:`FramePreparer` for the frames of one video, in order (a reader thread's);
        ``convert`` as :meth:`prepare`'s."""
        return FramePreparer(self, convert)

    def process(self, frame: np.ndarray | PreparedFrame, index: int, timestamp: float) -> FrameResult:
        """Track one frame: an OpenCV BGR frame, or one :meth:`prepare` made of it."""
        t_start = time.perf_counter()
        prepared = frame if isinstance(frame, PreparedFrame) else self.prepare(frame, convert=False)
        frame_bgr, image = prepared.bgr, prepared.image
        cut = self._shot_cut(prepared)
        stats = {"ms_warp": 0.0, "ms_delta_p": 0.0, "ms_window": 0.0, "iterations": 0, "ms_detect": 0.0,
                 "ms_verify": 0.0}
        best = boxes = outside = drifted = None
        reinit = self.params is None or cut
        if not reinit:
            best = self._fit(image, self.predicted(), stats)
            e = best[1].error
            stayed = len(best[1].errors) == 1  # no step accepted: the start is the prediction alone
            if self._previous is not None and e > self.settings.retry_factor * self._last_error \
                    and (e > self.settings.retry_floor * self.max_error or stayed):
                cand = self._fit(image, self.params, stats)
                if cand[1].error < best[1].error:
                    best = cand
            if best[1].error > self.max_error:
                # drifting: restarts at the other scales can pull it back
                for f in self.settings.init_scales[1:]:
                    cand = self._fit(image, self._scaled(self.params, f), stats)
                    if cand[1].error < best[1].error:
                        best = cand
            keep = self._keep(best, frame_bgr.shape)
            face_like = self._face_like(best[1])
            if face_like and not self._within_person_range(best[0]):
                # outside the person's range, kept or not: re-initialised within it (where no
                # face found gives a fit there, the track goes on from this fit, below)
                drifted, outside, best, reinit = best, (best if keep else None), None, True
            elif not keep or not face_like:
                best, reinit = None, True
            elif self.finder is not None and self._verification_due(index, best[1].error):
                confirmed, fit_box = self._confirm(frame_bgr, best[0], stats)
                if confirmed is None:
                    best, reinit = None, True
                elif not self._agrees(confirmed, fit_box):
                    # the face is there but the fit lies off it: start again from the detector's box
                    best, reinit, boxes = None, True, [confirmed]
                else:
                    if self.box_starts is not None and self._jumped(best[1].error):
                        best = self._after_jump(frame_bgr, image, best, confirmed, stats)
                    self._verified_at, self._level = index, best[1].error
        if reinit:
            best = self._reinitialise(frame_bgr, image, index, cut, stats, boxes,
                                     within_range=drifted is not None)
            going_on = None
            if best is None and drifted is not None:
                # no face the detector finds to start from: the track goes on from where it is,
                # within the range where a fit there is plausible; confirmed where one is due, as a
                # kept fit is (else a fit that leaves the range on every frame would never be)
                going_on = self._into_range(image, frame_bgr.shape, drifted, stats) or outside
                if going_on is not None and self.finder is not None \
                        and self._verification_due(index, going_on[1].error):
                    confirmed, fit_box = self._confirm(frame_bgr, going_on[0], stats)
                    if confirmed is None or not self._agrees(confirmed, fit_box):
                        going_on = None
                    else:
                        self._verified_at = index
            if going_on is not None:
                best, reinit = going_on, False
            else:
                self._high_error = 0
                if best is not None:
                    self._verified_at, self._level = index, best[1].error
        ms_total = (time.perf_counter() - t_start) * 1e3
        success = best is not None
        self._previous = None if reinit or not success else self.params
        self.params = best[0] if success else None
        self._last_error = float(best[1].error) if success else float("inf")
        if success:
            self._level = 0.9 * self._level + 0.1 * self._last_error
        if success and best[1].error <= self.max_error:
            self._last_good = (index, self.params)
        p = self.params
        margin = max(0.0, 1.0 - self._last_error / self.max_error) if success else 0.0
        return FrameResult(
            index=index, timestamp=timestamp, success=success, reinit=bool(reinit),
            iterations=stats["iterations"], error=float(best[1].error) if success else float("nan"),
            params=None if p is None else p.copy(),
            landmarks=None if p is None else self._landmarks(best),
            ms_warp=stats["ms_warp"], ms_delta_p=stats["ms_delta_p"], ms_window=stats["ms_window"],
            ms_search=ms_total - stats["ms_detect"] - stats["ms_verify"], ms_detect=stats["ms_detect"],
            ms_verify=stats["ms_verify"], confidence=0.5 + 0.5 * margin if success else 0.0,
        )

    def _confirm(self, frame_bgr: np.ndarray, p: np.ndarray, stats: dict):
        """``(the detector's box of the face at p or None, the fit's box)``: one confirmation, its time
        in ``stats["ms_verify"]``.

        Convention: ``frame_bgr`` BGR ``uint8``; ``p`` ``(6 + k,)`` and the boxes in its pixels.
        """
        t0 = time.perf_counter()
        fit_box = params_box(p, self.finder.method)
        confirmed = self.finder.confirm(frame_bgr, fit_box)
        stats["ms_verify"] += (time.perf_counter() - t0) * 1e3
        return confirmed, fit_box

    def _jumped(self, error: float) -> bool:
        """Whether a kept fit's error ``|r|^2 / D`` jumped above the track's level (``verify_error_jump``,
        ``retry_floor``)."""
        s = self.settings
        return error > max(s.verify_error_jump * self._level, s.retry_floor * self.max_error)

    def _after_jump(self, frame_bgr: np.ndarray, image: np.ndarray, best, confirmed: FaceBox, stats: dict):
        """``best``, or the fit from the :attr:`box_starts` over the detector's ``confirmed`` box where
        that is lower: the error jumped on a face the detector confirms, so the search may have
        stayed near the last fit while the face changed faster (a mouth opened wide).

        Convention: as :meth:`_best_start`; ``best`` ``(p, SearchResult)`` in frame pixels.
        """
        t0 = time.perf_counter()
        starts = self.box_starts(frame_bgr, confirmed)
        stats["ms_detect"] += (time.perf_counter() - t0) * 1e3
        found = self._best_start(image, frame_bgr.shape, starts, starts, confirmed, stats)
        if found is not None and found[1].error < best[1].error and self._within_person_range(found[0]):
            return found
        return best

    def _verification_due(self, index: int, error: float) -> bool:
        """Whether the detector should re-confirm this frame's fit (see ``verify_interval``)."""
        return index - self._verified_at >= self.settings.verify_interval or self._jumped(error)

    def _agrees(self, detected: FaceBox, fit_box: FaceBox) -> bool:
        """Whether a fit's box lies on the detector's box of its face (``agree_offset``, ``agree_ratio``)."""
        return detected.matches(fit_box, self.settings.agree_offset, self.settings.agree_ratio)

    def _reinitialise(self, frame_bgr: np.ndarray, image: np.ndarray, index: int, cut: bool, stats: dict,
                      boxes: list[FaceBox] | None = None, within_range: bool = False):
        """The fit of the first face (in order of prominence) that converges and passes the face checks, or None.

        ``boxes``: the faces to start from (the detector's box of a face a
        verification found the fit off); when none gives a fit, and by
        default, the faces the detector finds in the whole frame.
        ``within_range``: the track's fit left the person model's action-unit
        range (:func:`action_unit_bounds`): every search stays within it, and the
        last good fit's pose is also tried with each recorded expression.

        Convention: ``frame_bgr`` BGR ``uint8``, ``image`` the windows' source
        (:class:`PreparedFrame`), in the same pixels; boxes in those pixels;
        returns ``(p in frame pixels, SearchResult)``.
        """
        if boxes is not None:
            found = self._reinitialise_from(frame_bgr, image, index, cut, stats, list(boxes), within_range)
            return found if found is not None else self._reinitialise(frame_bgr, image, index, cut, stats,
                                                                      within_range=within_range)
        t0 = time.perf_counter()
        if self.detector is None:
            boxes = list(self.finder.find(frame_bgr))
        else:
            boxes = [None]
        stats["ms_detect"] += (time.perf_counter() - t0) * 1e3
        return self._reinitialise_from(frame_bgr, image, index, cut, stats, boxes, within_range)

    def _reinitialise_from(self, frame_bgr: np.ndarray, image: np.ndarray, index: int, cut: bool, stats: dict,
                           boxes: list[FaceBox | None], within_range: bool = False):
        """:meth:`_reinitialise` over given faces (``None``: the ``detector``'s starts, no box)."""
        t0 = time.perf_counter()
        # the box_starts first, searched as they are
        fitted = [self.box_starts(frame_bgr, b) if self.box_starts is not None and b is not None else []
                  for b in boxes]
        faces = [extra + [self._rolled(box_start(self.model, b), r) for r in self.settings.init_rolls]
                 + view_starts(self.model, b) if b is not None
                 else [np.array(p0, float) for p0 in self.detector(frame_bgr)] for extra, b in zip(fitted, boxes)]
        stats["ms_detect"] += (time.perf_counter() - t0) * 1e3
        recall = None
        if self._last_good is not None and not cut and index - self._last_good[0] <= self.settings.recall_frames:
            recall = self._last_good[1]
        as_is = []  # starts searched as they are, not at the other scales
        if recall is not None:
            # the face the track was on first, with the last good fit as one more start (and that
            # pose with each of the person's recorded expressions: the fit had left them)
            as_is = [recall] + ([np.r_[recall[:6], aus] for aus in self._au_examples] if within_range else [])
            near = [i for i, b in enumerate(boxes) if b is None
                    or b.matches(params_box(recall, b.method))]
            if near:
                i = near[0]
                faces.insert(0, as_is + faces.pop(i))
                boxes.insert(0, boxes.pop(i))
        as_is += [p for extra in fitted for p in extra]
        with self._searching_within(self._au_bounds if within_range else None):
            for starts, box in zip(faces, boxes):
                best = self._best_start(image, frame_bgr.shape, starts, as_is, box, stats)
                if best is None and box is not None and self.settings.wide_rolls:
                    wide = [self._rolled(box_start(self.model, box), r) for r in self.settings.wide_rolls]
                    best = self._best_start(image, frame_bgr.shape, wide, [], box, stats)
                if best is not None and self._detected(frame_bgr, best[0], box, stats):
                    return best
            return None

    @contextlib.contextmanager
    def _searching_within(self, bounds):
        """Every search in the block held within the action-unit ``bounds`` (``(low, high)``, or ``None``)."""
        self.search.bounds = bounds
        try:
            yield
        finally:
            self.search.bounds = None

    def _into_range(self, image: np.ndarray, frame_shape, drifted, stats: dict):
        """A fit that ``drifted`` out of the person's action-unit range searched again from there,
        its action units clipped into the range and the search held within it: that fit where it
        is plausible and face-like, else ``None``.

        A fit that has left the range drifts on from there frame after frame (a face the model
        sees worse than its training faces: overexposed, turned further) until it leaves the
        plausible range too and the track is lost; held within the range, the next frames start
        from a fit the model's training covers.

        Convention: ``image`` the windows' source, ``frame_shape`` the frame's; ``drifted``
        ``(p, SearchResult)`` with ``p`` in frame pixels.
        """
        low, high = self._au_bounds
        p0 = drifted[0].copy()
        np.clip(p0[6:], low, high, out=p0[6:])  # before the search clips it: the window is cut for p0
        with self._searching_within(self._au_bounds):
            held = self._fit(image, p0, stats)
        if self.plausible(held[0], held[1].error, frame_shape) and self._face_like(held[1]):
            return held
        return None

    def _best_start(self, image: np.ndarray, frame_shape, starts: list, as_is: list, box: FaceBox | None,
                    stats: dict):
        """The lowest-error fit from ``starts`` (each at every ``init_scales``, but those in ``as_is``)
        that is plausible, face-like and on ``box`` (when given); or None.

        Convention: ``image`` the windows' source (:class:`PreparedFrame`), ``frame_shape`` the
        frame's; ``starts`` ``(6 + k,)`` each and ``box`` in its pixels; returns ``(p, SearchResult)``.
        """
        best = None
        for p0 in [q for s in starts for q in ([s] if any(s is a for a in as_is) else
                                               [self._scaled(s, f) for f in self.settings.init_scales])]:
            cand = self._fit(image, p0, stats)
            if self.plausible(cand[0], cand[1].error, frame_shape) and self._face_like(cand[1]) and \
                    (box is None or self._agrees(box, params_box(cand[0], box.method))) and \
                    (best is None or cand[1].error < best[1].error):
                best = cand
        return best

    def _detected(self, frame_bgr: np.ndarray, p: np.ndarray, box: FaceBox | None, stats: dict) -> bool:
        """Whether the fit ``p`` lies on the face the detector found (``box``), or on one it confirms.

        Convention: ``frame_bgr`` BGR ``uint8``; ``p`` ``(6 + k,)`` and ``box`` in its pixels.
        """
        if self.finder is None:
            return True
        if box is not None:
            return self._agrees(box, params_box(p, box.method))
        t0 = time.perf_counter()
        fit_box = params_box(p, self.finder.method)
        confirmed = self.finder.confirm(frame_bgr, fit_box)
        ok = confirmed is not None and self._agrees(confirmed, fit_box)
        stats["ms_detect"] += (time.perf_counter() - t0) * 1e3
        return ok

    def _face_like(self, result) -> bool:
        """Whether a search result's texture, as sampled, has a face's structure (:mod:`glaam.texture.structure`)."""
        return result.structure.is_face_like(self.settings.min_contrast, self.min_sharpness)

    @staticmethod
    def _rolled(p0: np.ndarray, roll: float) -> np.ndarray:
        """Convention: ``p0`` ``(6 + k,)``; ``roll`` radians added to ``rz``."""
        p = p0.copy()
        p[2] += roll
        return p

    @staticmethod
    def _scaled(p0: np.ndarray, factor: float) -> np.ndarray:
        p = p0.copy()
        p[5] *= factor
        return p

    def _keep(self, fit, frame_shape) -> bool:
        """Whether to go on from this frame's fit (see ``error_patience``)."""
        p, result = fit
        if not self.plausible_geometry(p, frame_shape) or not math.isfinite(result.error):
            return False
        if result.error <= self.max_error:
            self._high_error = 0
            return True
        self._high_error += 1
        return self._high_error <= self.settings.error_patience

    def window(self, image: np.ndarray, p0: np.ndarray) -> Window:
        """The working window of a search from ``p0``: the face's extent there plus ``window_margin``.

        Convention: ``image`` an OpenCV BGR (or gray) ``uint8`` frame, ``p0``
        in its pixels; the window holds the crop in the model's mode.
        """
        rect = self.search.window_rect(p0, self.shape_levels, self.settings.window_margin, image.shape,
                                       self.settings.window_size_step)
        return cut_window(image, rect, self.active.mode)

    def _fit(self, image: np.ndarray, p0: np.ndarray, stats: dict):
        """Search from ``p0``, then from each restart of the best so far; returns (p in frame pixels, result).

        Convention: ``image`` the windows' source (:class:`PreparedFrame`), ``p0`` in its pixels.
        """
        best = self._search_from(image, p0, stats)
        for offset in self._restarts:
            cand = self._search_from(image, best[0] + offset, stats)
            if cand[1].error < best[1].error:
                best = cand
        return best

    def _search_from(self, image: np.ndarray, p0: np.ndarray, stats: dict):
        """Search from ``p0`` inside its working window; returns (p in frame pixels, result)."""
        t0 = time.perf_counter()
        window = self.window(image, p0)
        self.backend.set_frame(window.image)
        stats["ms_window"] += (time.perf_counter() - t0) * 1e3
        p, result = self.search.fit(window, p0, self.shape_levels)
        if result.structure is None:  # the compiled search measures its own
            sampled = result.sampled
            if not isinstance(sampled, tuple):  # a GPU texture: sample the fit once more for the checks
                sampled = self.backend.sample_at(self.search.geometry(self.shape_levels).samples.rows(result.params))
            result.structure = self._structure(sampled[0], sampled[1])
        stats["ms_warp"] += result.ms_warp
        stats["ms_delta_p"] += result.ms_delta_p
        stats["iterations"] += result.iterations
        return p, result

    def _landmarks(self, fit) -> np.ndarray:
        """The vertices at a fit ``(p, SearchResult)`` in frame pixels: the search's, where it measured them."""
        p, result = fit
        return result.landmarks if result.landmarks is not None else self.search.vertices(p, self.shape_levels)

    def plausible(self, p: np.ndarray, error: float, frame_shape) -> bool:
        """A fit worth reporting: plausible geometry and an error under the threshold."""
        return bool(np.isfinite(error)) and error <= self.max_error and self.plausible_geometry(p, frame_shape)

    def plausible_geometry(self, p: np.ndarray, frame_shape) -> bool:
        """Finite parameters within :class:`Plausibility`'s ranges, the face on the frame.

        Convention: ``p`` in frame pixels; ``frame_shape`` ``(H, W[, C])``.
        """
        r = self.settings.plausibility
        h, w = frame_shape[:2]
        lo, hi = r.au_range
        rx, ry, rz, tx, ty, scale, *aus = p.tolist()  # once per fit: plain floats, and NaN fails every test
        return (abs(rx) <= r.max_pitch and abs(ry) <= r.max_yaw and abs(rz) <= r.max_roll
                and r.min_face_px <= self._face_width * scale <= 3.0 * max(h, w)
                and 0 <= tx < w and 0 <= ty < h
                and all(lo <= a <= hi for a in aus))

    def _within_person_range(self, p: np.ndarray) -> bool:
        """Whether ``p``'s action units lie within :func:`action_unit_bounds` (any, without them)."""
        b = self._au_ranges
        return b is None or all(lo <= a <= hi for (lo, hi), a in zip(b, p[6:].tolist()))

    def _shot_cut(self, frame: PreparedFrame) -> bool:
        """Whether this frame's thumbnail differs from the last processed frame's by a cut.

        The preparer's ``change`` holds when this tracker's last frame is the
        one the preparer compared with (the same thumbnail array); else the
        thumbnails are compared here.
        """
        prev, self._thumb = self._thumb, frame.thumb
        change = frame.change
        if change is None or prev is None or frame.previous is not prev:
            change = thumbnail_change(frame.thumb, prev)
        return change is not None and change > self.settings.shot_cut
