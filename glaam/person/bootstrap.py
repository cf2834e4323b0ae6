"""A person-specific model bootstrapped from the person's own video.

The paper's "semi-automatic" adaptation, automated: a generic (many-people)
active model tracks the video; the frames where it converged well, spread
over the video and over the head poses seen, become training faces with
their fitted parameters as the adaptation; a model trained on them alone
(no mirroring: one person's face is not symmetric) replaces the generic
one, and the video is tracked again.  A few rounds let the person's model
find better fits, and so better training faces, than the generic one did.

The person's face shape is adapted too, where it matters most for the
lips: the generic model's mean shape (one set of shape levels for all
people) can put the mouth above a person's lips and narrower than theirs,
and no action unit moves the whole mouth, so every round would inherit the
error.  The last round therefore trains one model
per :data:`PLACEMENTS` offset of the mouth's vertical position and width,
tracks the video with each (one track of the video per placement), and
keeps the one whose track lost the fewest frames, then had the lowest mean
error (the generic shape unless another is clearly better:
:data:`PLACEMENT_MARGIN`): the placement under which one mean texture
explains the most frames registers them alike.  The criterion is not the
reference metric: it is what the video itself can tell.

Well-converged: the tracker reported success from the previous frame (not a
re-initialisation), the error is in the lower part of that round's errors
for frames of a similar yaw (:data:`YAW_BIN`), and the pose agrees with the
two neighbouring frames' (no jump).  The kept frames are the best of equal
stretches of the video, plus the candidates farthest from those in pose and
action units (greedy farthest point).  While it bootstraps, the tracker
searches every fit again from its result with the mouth's action units moved
(:data:`MOUTH_RESTARTS`), so the labels are the best of those fits.

Convention: frames are OpenCV BGR ``uint8``; parameters in frame pixels
(:mod:`glaam.candide.pose`); errors ``|r|^2 / D`` of the model that tracked.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.detect.detectors import colour_first_detector
from glaam.errors import GlaamError, TooFewFitsError
from glaam.io.images import to_mode
from glaam.io.video import first_frames, open_video
from glaam.numerics import median
from glaam.tracking.tracker import Tracker, TrackerSettings
from glaam.tracking.video import track_video
from glaam.training.faces import FaceSource, TrainingFace
from glaam.training.trainer import train_active_model
from glaam.warp.base import WarpBackend


@dataclass
class FrameFit:
    index: int
    success: bool
    reinit: bool
    error: float
    params: np.ndarray | None


@dataclass
class BootstrapRound:
    """One round: the track with the model of the round before, and the frames kept from it."""

    frames: int
    found: int
    reinits: int
    median_error: float  # over the frames found, in the tracking model's units
    candidates: int
    kept: list[int] = field(default_factory=list)
    iterations: float = 0.0  # mean per frame

    def to_json(self) -> dict:
        return {"frames": self.frames, "found": self.found, "reinits": self.reinits,
                "median_error": round(self.median_error, 6), "candidates": self.candidates,
                "kept": list(self.kept), "iterations_per_frame": round(self.iterations, 3)}


#: CANDIDE-3 shape units the last round adapts to the person.
PLACEMENT_UNITS = ("mouth_vertical_position", "mouth_width")
#: Offsets (levels added to the generic model's, in :data:`PLACEMENT_UNITS`
#: order) tried in the last round: lower and wider mouths only, because the
#: generic mean shape raises the mouth (+0.2 levels) and narrows it (-0.11)
#: and its fits sit above the real lips, never well below.  Steps of one
#: level, down to -2: beyond that the lowest placement wins on small margins
#: of the mean error and tracks the lips worse (``benchmarks/real_clips.py
#: --bootstrap --placement=M,W`` forces a placement to compare).
PLACEMENTS = tuple((m, w) for w in (0.0, 1.0, 2.0) for m in (0.0, -1.0, -2.0))
#: How much lower (a fraction) another placement's mean error must be to
#: replace the generic shape.  Near-ties are noise: on clips whose mouth the
#: generic shape places well, some other placement still lowers the mean
#: error by 5-15% while tracking the lips worse; a misplaced mouth gives
#: 25-50% (``benchmarks/real_clips.py --bootstrap --placement-margin F``).
PLACEMENT_MARGIN = 0.2


#: Width (radians) of the yaw bins within which a frame's error is ranked
#: when the bootstrap picks its training frames.  A frontal person model
#: explains a turned face worse, so ranked against all frames the turned
#: heads' fits drop out of the candidates, each round's model sees fewer of
#: them, and head turns end up tracked at several times the frontal error
#: (``benchmarks/real_clips.py --bootstrap --no-yaw-bins`` to compare).
YAW_BIN = 0.1
#: Found frames a yaw bin needs to rank its own errors.
MIN_BIN_FRAMES = 5

#: The bootstrap's tracker restarts every search from its result once with
#: the upper-lip raiser raised by 0.3 and once with the jaw drop lowered by
#: 0.2 (:attr:`glaam.tracking.tracker.TrackerSettings.restarts`), so that its
#: training labels are the best of three fits: lips parted over the teeth
#: can hold the fixed update matrix in a minimum with the mesh's mouth nearly
#: closed, and a person model learns whatever labels it is given.  The final
#: track has no restarts and costs the same (``benchmarks/real_clips.py
#: --bootstrap --no-restarts`` to compare; ``benchmarks/lip_frames.py``
#: draws the mesh on such frames).
MOUTH_RESTARTS = ((("upper_lip_raiser", 0.3),), (("jaw_drop", -0.2),))


@dataclass
class Placement:
    """One shape tried in the last round: its offsets and how its model tracked the video."""

    offsets: tuple[float, ...]
    failed: int  # frames without a fit
    median_error: float  # over the frames found
    mean_error: float = float("nan")  # over the frames found

    @property
    def score(self) -> tuple[int, float]:
        """Lower is better: frames lost first, then the mean error.

        The mean, not the median: a misplaced mouth costs most on the
        frames with the mouth open, often fewer than half of them, which
        the median does not see (on GRID swiz3n the median preferred the
        generic shape, lip r 0.15; the mean a lower, wider mouth, 0.84).
        """
        return self.failed, self.mean_error if np.isfinite(self.mean_error) else np.inf

    def to_json(self) -> dict:
        return {"offsets": list(self.offsets), "failed": self.failed,
                "median_error": round(self.median_error, 6), "mean_error": round(self.mean_error, 6)}


@dataclass
class BootstrapReport:
    rounds: list[BootstrapRound] = field(default_factory=list)
    seconds: float = 0.0
    placements: list[Placement] = field(default_factory=list)
    placement: tuple[float, ...] | None = None  # the offsets kept, None without a search

    def to_json(self) -> dict:
        out = {"rounds": [r.to_json() for r in self.rounds], "seconds": round(self.seconds, 3)}
        if self.placements:
            out |= {"placement_units": list(PLACEMENT_UNITS), "placements": [p.to_json() for p in self.placements],
                    "placement": list(self.placement)}
        return out

    def __str__(self) -> str:
        text = "; ".join(f"round {i + 1}: found {r.found}/{r.frames}, reinit {r.reinits}, "
                         f"median error {r.median_error:.4f}, kept {len(r.kept)} of {r.candidates}"
                         for i, r in enumerate(self.rounds))
        if self.placement is not None:
            text += f"; mouth placement {self.placement} of {len(self.placements)}"
        return text


def track_fits(video, active: ActiveModel, model: CandideModel, backend: WarpBackend, detector=None,
               settings: TrackerSettings | None = None, max_frames: int | None = None
               ) -> tuple[list[FrameFit], float]:
    """Track ``video`` (a path) in memory: a :class:`FrameFit` per frame and mean iterations per frame.

    The tracker uses ``active.shape_levels`` (the person's shape a model was trained with).
    """
    if detector is None:
        # the colour detector's starts (with the skin blob's roll), and the face
        # finder's where colour finds nothing
        detector = colour_first_detector(model)
    # No detector confirmations while bootstrapping: the bootstrap keeps the frames
    # whose error ranks best and needs their fits in sequence; dropping the frames a
    # crop check misses (turned heads) changes which frames it keeps and can cost the
    # person model its mouth.  The structure check still holds (no black, flat or
    # blurred frame is a fit), and the final track confirms its face as usual.
    tracker = Tracker(model, active, backend, detector=detector, settings=settings, finder=None)
    result = track_video(tracker, video, max_frames=max_frames)
    fits = [FrameFit(r.index, r.success, r.reinit, r.error, r.params) for r in result.frames]
    return fits, result.mean_iterations


def select_frames(fits: list[FrameFit], keep: int, error_quantile: float = 0.6,
                  max_jump: float = 0.04, min_gap: int = 3,
                  yaw_bin: float | None = YAW_BIN) -> tuple[list[int], int]:
    """Indexes (into ``fits``) of up to ``keep`` well-converged frames, and the candidate count.

    ``error_quantile``: candidates have an error at or below this quantile of
    the errors of the found frames in the same yaw bin: bins ``yaw_bin``
    radians wide, centred on ``k yaw_bin`` (``None``: one bin for all).  A
    bin with fewer than :data:`MIN_BIN_FRAMES` found frames uses the
    quantile of all.  ``max_jump``: the largest distance (model
    units: pixels over ``scale``) of the face centre from the mean of its two
    neighbours, and the largest relative scale change, allowed.  ``min_gap``:
    kept frames are at least this many frames apart (neighbouring frames are
    nearly the same training face).
    """
    n = len(fits)
    ok = np.array([f.success and not f.reinit and f.params is not None for f in fits])
    if ok.sum() == 0:
        return [], 0
    errors = np.array([f.error if f.success else np.inf for f in fits])
    bound = np.full(n, np.quantile(errors[ok], error_quantile))
    if yaw_bin is not None:
        # bins centred on the frontal pose: a frontal clip's frames share one bin
        bins = np.array([np.round(f.params[1] / yaw_bin) if o else np.nan for f, o in zip(fits, ok)])
        for b in np.unique(bins[ok]):
            same = ok & (bins == b)
            if same.sum() >= MIN_BIN_FRAMES:
                bound[same] = np.quantile(errors[same], error_quantile)
    cand = []
    for i in np.flatnonzero(ok & (errors <= bound)):
        if i == 0 or i == n - 1 or not (ok[i - 1] and ok[i + 1]):
            continue
        p, a, b = fits[i].params, fits[i - 1].params, fits[i + 1].params
        jump = np.hypot(*(p[3:5] - (a[3:5] + b[3:5]) / 2)) / p[5]
        if jump <= max_jump and abs(np.log(p[5] / np.sqrt(a[5] * b[5]))) <= max_jump:
            cand.append(int(i))
    if not cand:
        return [], 0
    cand = np.array(cand)
    chosen: list[int] = []

    def far_enough(i):
        return all(abs(i - j) >= min_gap for j in chosen)

    # half: the lowest error of each of keep/2 equal stretches of the video
    n_time = max(1, (keep + 1) // 2)
    for seg in np.array_split(np.arange(n), n_time):
        inside = cand[(cand >= seg[0]) & (cand <= seg[-1])] if len(seg) else cand[:0]
        inside = [i for i in inside if far_enough(i)]
        if inside:
            chosen.append(int(min(inside, key=lambda i: errors[i])))
    # the rest: farthest in pose and action units from those chosen
    feats = np.array([np.r_[fits[i].params[:3], fits[i].params[6:]] for i in cand])
    scale = feats.std(axis=0) + 1e-6
    feats = feats / scale
    pos = {int(i): k for k, i in enumerate(cand)}
    while len(chosen) < keep:
        rest = [i for i in cand if i not in chosen and far_enough(i)]
        if not rest:
            break
        if chosen:
            d = [min(np.linalg.norm(feats[pos[i]] - feats[pos[j]]) for j in chosen) for i in rest]
        else:
            d = [-errors[i] for i in rest]
        chosen.append(int(rest[int(np.argmax(d))]))
    return sorted(chosen), len(cand)


def read_frames(video, indexes) -> dict[int, np.ndarray]:
    """The frames of ``video`` with these indexes (BGR), decoded in one pass."""
    want, out = set(int(i) for i in indexes), {}
    if not want:
        return out
    with open_video(video) as v:
        for index, _, frame in first_frames(v, max(want) + 1):
            if index in want:
                out[index] = frame.copy()
    return out


def frame_sources(frames: dict[int, np.ndarray], fits: dict[int, np.ndarray], shape_levels,
                  name: str = "frame") -> list[FaceSource]:
    """Training sources for tracked frames: image, fitted parameters, the model's shape levels."""

    def source(i: int) -> FaceSource:
        def load(mode: str) -> TrainingFace:
            return TrainingFace(f"{name}#{i}", to_mode(frames[i], mode), np.array(fits[i], float),
                                np.array(shape_levels, float))

        return FaceSource(f"{name}#{i}", load, "adaptation")

    return [source(i) for i in sorted(frames)]


def placement_shape(model: CandideModel, base: np.ndarray, offsets) -> np.ndarray:
    """``base`` shape levels ``(n_shape_units,)`` with ``offsets`` added to :data:`PLACEMENT_UNITS`."""
    shape = np.array(base, float)
    for name, offset in zip(PLACEMENT_UNITS, offsets):
        shape[list(model.shape_unit_keys).index(name)] += offset
    return shape


def choose_placement(model: CandideModel, train: Callable[[np.ndarray], ActiveModel],
                     track: Callable[[ActiveModel], list[FrameFit]], base: np.ndarray,
                     placements, margin: float = PLACEMENT_MARGIN,
                     ) -> tuple[ActiveModel, list[FrameFit], Placement, list[Placement]]:
    """Train (``train(shape_levels)``) and track (``track(model)``) once per placement; the best wins.

    The first placement is the prior (no offset, in :data:`PLACEMENTS`): the
    best of the others replaces it only when its track lost fewer frames, or
    as many and a mean error lower by more than the fraction ``margin``.
    Among the others, ties go to the one tried first.  Returns the winning
    model, its track, its :class:`Placement`, and every placement in the
    order tried.

    Convention: ``base`` ``(n_shape_units,)`` shape levels; ``placements``
    rows of offsets in :data:`PLACEMENT_UNITS` order (shape-unit levels).
    """
    runs, tried = [], []
    for offsets in placements:
        active = train(placement_shape(model, base, offsets))
        fits = track(active)
        errors = [f.error for f in fits if f.success]
        tried.append(Placement(tuple(float(o) for o in offsets), len(fits) - len(errors),
                               float(median(errors)) if errors else float("nan"),
                               float(np.mean(errors)) if errors else float("nan")))
        runs.append((active, fits))
    won = 0
    if len(tried) > 1:
        other = 1 + min(range(len(tried) - 1), key=lambda i: tried[1 + i].score)
        failed, error = tried[0].score
        if tried[other].score < (failed, error * (1.0 - margin)):
            won = other
    return runs[won][0], runs[won][1], tried[won], tried


def _train_person(model, generic: ActiveModel, backend, frames, params, name, components, ridge,
                  shape_levels) -> ActiveModel:
    """A person model from tracked frames (no mirroring: one person's face is not symmetric).

    Convention: ``frames`` index -> BGR ``uint8`` image; ``params`` index ->
    fitted ``(6 + n_action_units,)`` parameters in frame pixels;
    ``shape_levels`` ``(n_shape_units,)`` the person's shape for every frame.
    """
    sources = frame_sources(frames, params, shape_levels, name=name)
    return train_active_model(model, sources, generic.mode, backend, components,
                              protocol=generic.protocol, mirror=False, ridge=ridge)[0]


@dataclass(frozen=True)
class BootstrapSettings:
    """How :func:`bootstrap_person_model` learns a person model from a video."""

    #: track-and-retrain rounds
    rounds: int = 3
    #: frames kept per round (:func:`select_frames`)
    keep: int = 40
    #: eigentextures of the person's model (a count, a variance fraction, or 0
    #: for the mean texture alone, no projection: one person's frames vary
    #: little, and each eigentexture projects out part of the action units'
    #: gradients)
    components: int | float = 0
    #: ridge of the update matrix's least squares (:func:`~glaam.training.trainer.train_active_model`)
    ridge: float = 0.0
    #: the bootstrap uses the first ``max_frames`` frames only (``None``: all)
    max_frames: int | None = None
    #: candidates' error quantile within their yaw bin (:func:`select_frames`)
    error_quantile: float = 0.6
    #: mouth placements tried in the last round (:data:`PLACEMENTS`); empty keeps the generic shape
    placements: tuple = PLACEMENTS
    #: see :func:`choose_placement`
    placement_margin: float = PLACEMENT_MARGIN
    #: see :func:`select_frames`
    yaw_bin: float | None = YAW_BIN
    #: the tracker's restarts while it bootstraps (:data:`MOUTH_RESTARTS`; ``()`` for none)
    restarts: tuple = MOUTH_RESTARTS
    #: the tracker's settings, under ``restarts``
    tracker: TrackerSettings = field(default_factory=TrackerSettings)


def bootstrap_person_model(
    model: CandideModel,
    generic: ActiveModel,
    backend: WarpBackend,
    video,
    settings: BootstrapSettings | None = None,
    detector=None,
    progress: Callable[[str], None] | None = None,
) -> tuple[ActiveModel, BootstrapReport]:
    """Track with ``generic``, retrain on well-converged frames, repeat ``settings.rounds`` times.

    The last round tries each of ``settings.placements`` (offsets of the
    person's mouth position and width), each with its own model and track of
    the video, and keeps the best (:func:`choose_placement`).  ``progress``
    receives one line per step.

    Returns the last round's person-specific model (the texture mode and
    action units of ``generic``) and a report of every round.  Raises
    :class:`~glaam.errors.TooFewFitsError` when a round finds fewer than two usable frames.
    """
    cfg = settings or BootstrapSettings()
    rounds, keep, max_frames, placements = cfg.rounds, cfg.keep, cfg.max_frames, cfg.placements
    if rounds < 1:
        raise GlaamError("bootstrap rounds must be >= 1")
    if keep < 2:
        raise GlaamError("bootstrap needs to keep at least 2 frames")
    tracking = dataclasses.replace(cfg.tracker, restarts=tuple(cfg.restarts))
    t0 = time.perf_counter()
    report = BootstrapReport()
    active = generic
    for k in range(rounds):
        fits, its = track_fits(video, active, model, backend, detector, tracking, max_frames)
        found = [f for f in fits if f.success]
        chosen, n_cand = select_frames(fits, keep, cfg.error_quantile, yaw_bin=cfg.yaw_bin)
        rnd = BootstrapRound(len(fits), len(found), sum(f.reinit for f in fits),
                             float(median([f.error for f in found])) if found else float("nan"),
                             n_cand, [fits[i].index for i in chosen], its)
        report.rounds.append(rnd)
        if progress:
            progress(f"round {k + 1}/{rounds}: found {rnd.found}/{rnd.frames}, keeping {len(chosen)} "
                     f"of {n_cand} well-converged frames")
        if len(chosen) < 2:
            raise TooFewFitsError(f"{video}: only {len(chosen)} well-converged frames in round {k + 1} "
                             f"(face found in {rnd.found} of {rnd.frames} frames); cannot bootstrap")
        frames = read_frames(video, rnd.kept)
        params = {fits[i].index: fits[i].params for i in chosen}
        train = partial(_train_person, model, generic, backend, frames, params, Path(video).name,
                        cfg.components, cfg.ridge)
        if k < rounds - 1 or not len(placements):
            active = train(generic.shape_levels)
            continue
        if progress:
            progress(f"round {k + 1}/{rounds}: trying {len(placements)} mouth placements")
        active, _, won, report.placements = choose_placement(
            model, train, lambda am: track_fits(video, am, model, backend, detector, tracking, max_frames)[0],
            generic.shape_levels, placements, cfg.placement_margin)
        report.placement = won.offsets
    report.seconds = time.perf_counter() - t0
    active.training = dict(active.training) | {"bootstrap": report.to_json() | {
        "video": str(video), "generic": dict(generic.training)}}
    return active, report
