"""A person model trained on frames a landmark detector labelled: the landmark teacher.

The self-bootstrap (:mod:`glaam.person.bootstrap`) can only learn the
expressions the generic model already tracks: its labels are its own fits.
Here another source of labels, a 68-point landmark detector (the
*teacher*), marks frames of the video itself; the landmark fit
(:func:`glaam.adapt.fit.fit_landmarks`) turns each frame's points into
CANDIDE-3 pose and action units, and the trainer
(:func:`glaam.training.trainer.train_active_model`, no mirroring) learns the
person's texture and update matrix from them.  The tracker that then runs
is the paper's active model alone: the teacher labels training frames and
never produces output.

Steps (:func:`teach_person_model`):

1. *Label*: the teacher marks every ``stride``-th frame, at most
   :attr:`TeacherSettings.candidates` frames spread over the video.  A frame
   where it finds no face is dropped.
2. *Select*: of the labelled frames, :attr:`TeacherSettings.frames` are
   chosen to span the video and its expressions: a third evenly spaced in
   time, the rest by greedy farthest-point selection on the landmarks in
   the face's own frame (eye line horizontal, inter-ocular distance 1), so
   the open mouths, raised brows and turned heads a clip holds for a few
   frames are among them.  A teacher that averages each face with its
   mirror image (:class:`DlibTeacher`) predicts the mirror images of these
   frames alone (:func:`mirror_labels`).
3. *Fit*: the person's shape is the median of the shape units fitted
   freely on :attr:`TeacherSettings.shape_frames` of the selected frames;
   every selected frame is then fitted with that shape held: the tracker
   uses one shape for every frame, and a shape fitted per frame would take
   up part of the expression (the mouth-width unit and the lip stretcher
   move the same vertices).  Frames whose fit leaves a median inner-point
   residual above :attr:`TeacherSettings.max_fit_error` inter-ocular
   distances are dropped.
4. *Train* a person model on the rest (:attr:`TeacherSettings.components`
   eigentextures: the inside of an open mouth, teeth and tongue, needs
   texture variation that a mean texture cannot give).
5. Optionally (:attr:`TeacherSettings.refine`) track the video with that
   model and retrain on its well-converged frames
   (:func:`glaam.person.bootstrap.select_frames`) together with the
   teacher's.

The default teacher (:class:`DlibTeacher`) is dlib's 68-point shape
predictor with its HOG face detector, from the optional dependencies
``pip install 'glaam[teacher]'`` (``dlib-bin``, ``face_recognition_models``
for ``shape_predictor_68_face_landmarks.dat``).  That predictor was trained
on the iBUG 300-W data set, whose licence restricts it to research use.
Any callable ``teacher(frame) -> points or None`` can replace it.

Convention: frames OpenCV BGR ``uint8`` ``(H, W, 3)``; landmarks iBUG-68
``float64`` ``(68, 2)`` frame pixels ``(x, y)``, origin top-left, pixel
centres at integers; parameters as in :mod:`glaam.candide.pose` (frame
pixels of the image they label).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import importlib.util
import inspect
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from glaam.activemodel import ActiveModel
from glaam.adapt.fit import FitOptions, fit_landmarks, fit_landmarks_many
from glaam.candide.model import CandideModel
from glaam.detect.finder import DLIB_WINDOW, FaceBox, FaceFinder, hog_detector
from glaam.errors import GlaamError, TooFewFitsError
from glaam.io.reader import InTurn, ReadAhead
from glaam.io.threads import one_thread
from glaam.io.video import VideoSource, open_video
from glaam.numerics import median
from glaam.person.bootstrap import frame_sources, read_frames, select_frames, track_fits
from glaam.person.cascade import cascade_for
from glaam.tracking.tracker import TrackerSettings, shot_cut_thumbnail, thumbnail_change
from glaam.training.faces import reduction_for
from glaam.training.trainer import label_range, train_active_model
from glaam.warp.base import WarpBackend
from glaam.warp.window import shrink

#: ``teacher(frame_bgr) -> (68, 2) landmarks, or None where it finds no face``.
Teacher = Callable[[np.ndarray], "np.ndarray | None"]

#: iBUG-68 outer eye corners (subject's right, left): the face frame's axis and unit.
EYE_CORNERS = (36, 45)

#: The landmark fit's stopping tolerance on the teacher's labels (:attr:`FitOptions.tolerance`).
FIT_TOLERANCE = 1e-6
#: The fit of a frame's labels under the person's shape (:func:`held_fit`): pose and action units
#: from one yaw start
HELD_FIT = FitOptions(yaw_starts=(0.0,), shape_units=(), tolerance=FIT_TOLERANCE)

#: Each iBUG-68 point's mirror partner: the point at the same place on the face's other side
#: (the jaw's ends, brows, eyes, nostrils and mouth corners swap; the nose's ridge, the lips'
#: middle points and the chin keep their places).
IBUG_MIRROR = np.array(
    list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30] + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55] + [64, 63, 62, 61, 60, 67, 66, 65])

#: The least contrast (standard deviation of the gray values in the detector's box) the shape
#: predictor is given: a face below it is stretched to it first.  dlib's predictor was trained
#: on 300-W, where 49 faces in 50 have at least this contrast and half have 48 or more
#: (``benchmarks/teacher_conditions.py`` measures them): so a face that video holds at its own
#: contrast, however low, within the training faces' range is labelled as it is.  The
#: predictor's trees split on differences of two pixels against fixed thresholds, so a face
#: darker or flatter than that walks other branches: on frames darkened to 0.4 times their
#: values its points move by 0.017-0.036 inter-ocular distances, 0.008-0.012 with the face
#: stretched to this contrast.
PREDICTOR_CONTRAST = 25.0

#: The roll (degrees: the eye line's angle) beyond which a face is labelled again turned upright:
#: nine in ten of the 300-W faces the predictor was trained on are rolled by less than 14
#: degrees (``benchmarks/teacher_conditions.py``), and on a face rolled further its points
#: drift (frames turned by 20 degrees: 0.012-0.032 inter-ocular distances from the upright
#: frames' points, 0.008-0.013 labelled upright; by 30 degrees: 0.015-0.092, 0.007-0.015).
MAX_ROLL = 15.0


@dataclass(frozen=True)
class TeacherSettings:
    """How many frames the teacher labels and the person model learns from.

    ``frames``: training frames selected from the labelled ones;
    ``candidates``: at most this many frames are labelled, spread evenly
    over the video; ``components``: eigentextures of the person model (a
    count, or a variance fraction; 0 the mean texture alone);
    ``max_fit_error``: a frame whose landmark fit leaves a median
    inner-point residual above this fraction of the inter-ocular distance
    is dropped; ``shape_frames``: selected frames whose free fits give the
    person's shape; ``min_frames``: fewer usable frames is an error;
    ``refine``: one round of tracking with the teacher's model and
    retraining on its well-converged frames with the teacher's;
    ``max_frames``: only the first frames of the video;
    ``mirror_all``: a teacher with a ``mirror`` step (:class:`DlibTeacher`) predicts every
    labelled face's mirror image (``False``: only the selected frames' where more than
    :data:`DEFER_MIRRORS` times ``frames`` are labelled, :func:`mirror_labels`: the selection's
    spread needs no hundredth of the eye distance, and the others' mirror images were a
    twentieth of the command's CPU);
    ``detect_interval``: the face detector's boxes at most this many seconds
    of video apart (:func:`label_video`; 0: a box on every labelled frame);
    ``action_unit_scale``: the perturbation steps of the action units, as a
    multiple of the pose's (:class:`~glaam.activemodel.protocol.PerturbationProtocol`;
    ``None``: the generic model's); ``perturbation_step``: the protocol's step
    (``None``: the generic model's: 0.01 over the same +-0.1); ``ridge``: of the update matrix
    (:func:`~glaam.training.perturbation.update_matrix`).

    The defaults, measured on the shared clips (docs/expressions.md,
    benchmarks/teacher_clips.py), where a count moves by one clip with the
    labels' noise alone: the mean texture alone halves the expressive
    clips' brow count (brow r >= 0.6 on 5 of 12 against 10), 3
    eigentextures lose two lip counts, 120 frames two brow counts; 8
    eigentextures, a variance fraction, 40 of 100 frames, a refinement
    round (twice the time), larger action-unit steps or a ridge change no
    count by more than one.  Steps of 0.02 (ten a side) estimate each slope
    from half the warps of the generic protocol's 0.01 over the same range,
    with the same counts (lip r mean 0.867 against 0.855); 0.05 (four a
    side) the same counts too, at 0.857.
    """

    frames: int = 60
    candidates: int = 200
    mirror_all: bool = False
    components: int | float = 16
    max_fit_error: float = 0.05
    shape_frames: int = 15
    min_frames: int = 8
    refine: bool = False
    refine_keep: int = 30
    max_frames: int | None = None
    detect_interval: float = 0.15
    action_unit_scale: float | None = None
    perturbation_step: float | None = 0.02
    ridge: float = 0.0


@dataclass
class TeacherReport:
    """What the teacher labelled and what the person model was trained on (frame indexes)."""

    frames: int = 0  # frames of the video read
    labelled: int = 0  # frames the teacher was asked to label
    found: int = 0  # ... where it found a face
    selected: list[int] = field(default_factory=list)
    kept: list[int] = field(default_factory=list)  # selected frames with a good fit
    refined: list[int] = field(default_factory=list)  # tracked frames added by the refinement
    shape_levels: list[float] = field(default_factory=list)
    fit_error_median: float = float("nan")  # over the kept frames, inter-ocular distances
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"frames": self.frames, "labelled": self.labelled, "found": self.found,
                "selected": list(self.selected), "kept": list(self.kept), "refined": list(self.refined),
                "shape_levels": [round(float(v), 4) for v in self.shape_levels],
                "fit_error_median": round(self.fit_error_median, 5) if math.isfinite(self.fit_error_median)
                else None, "seconds": round(self.seconds, 3),
                "timings": {k: round(v, 3) for k, v in self.timings.items()}}

    def __str__(self) -> str:
        text = (f"teacher found a face in {self.found} of {self.labelled} frames labelled, "
                f"selected {len(self.selected)}, kept {len(self.kept)} "
                f"(median fit error {self.fit_error_median:.3f} IOD)")
        if self.refined:
            text += f", refined with {len(self.refined)} tracked frames"
        return text


def default_predictor_path():
    """``shape_predictor_68_face_landmarks.dat`` of the installed ``face_recognition_models``, or None.

    Found from the package's location without importing it: its import loads
    ``pkg_resources``, a quarter of a second of every ``glaam track --adapt``.
    """
    spec = importlib.util.find_spec("face_recognition_models")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        path = Path(folder) / "models" / "shape_predictor_68_face_landmarks.dat"
        if path.is_file():
            return path
    return None


def teacher_available() -> bool:
    """Whether the default teacher (dlib and its 68-point predictor file) can be loaded."""
    return importlib.util.find_spec("dlib") is not None and default_predictor_path() is not None


class DlibTeacher:
    """dlib's HOG face detector and 68-point shape predictor as a :data:`Teacher`.

    The face is found on the whole frame by the tracker's face finder
    (:class:`~glaam.detect.finder.FaceFinder` with dlib's detector: the frame
    shrunk to 480 pixels, the skin-colour prior for faces too small for
    that, a small frame enlarged); once a face was found, the next frame is
    first searched only around it, which costs two milliseconds instead of
    tens: a crop ``search`` times the face box (1.6 leaves 0.3 box widths
    each side for the face to move between labelled frames; a face that
    moved farther is searched for on the whole frame), scaled so the face is ``near_side``
    pixels wide (90: the detector's 80-pixel window and one step of its
    image pyramid, 6/5, within reach either way).  Its boxes lie as close
    to the whole frame's search as those of a crop twice the box with the
    face at 100 pixels, in half the time (median 0.07-0.09 box widths apart
    on three clips: ``benchmarks/teacher_steps.py``).  A face found on the
    whole frame is searched for again that way on the same frame, so every
    box comes from the detector at one scale of the face: a small face is
    enlarged to it.  The detector's boxes come in the sizes of its
    pyramid's levels, and a face under its 80-pixel window is boxed at that
    window, up to a fifth too wide (``benchmarks/teacher_scale.py``).  The
    predictor runs on the full-resolution gray frame, as the arrays of
    :mod:`glaam.person.cascade` (the same points without dlib's 0.6 s of
    loading, and with their fractions of a pixel) where they can be had,
    else as dlib's own ``shape_predictor`` (whole pixels).  A face with less
    contrast than ``contrast`` is stretched to it first, and a face whose
    points are rolled by more than ``max_roll`` degrees is labelled again
    turned upright (:meth:`landmarks`; ``None`` leaves either out).  With
    ``mirror`` each face is predicted twice, as it is and flipped left to
    right (:func:`mirror_crop`), and the flipped face's points, mapped back
    and paired by :data:`IBUG_MIRROR`, averaged with the others: the
    predictor's errors on a face and on its mirror image are partly
    independent (they differ by about a hundredth of the eye distance), its
    left-right bias cancels, and the labels of a frame flipped left to right
    are the labels flipped.  It costs one more prediction a face; on the
    shared clips the person models' median error fell on 21 of 25
    (docs/expressions.md, "Mirrored labels").

    Besides the :data:`Teacher` call it labels in two steps, which
    :func:`label_video` uses to predict several faces at once (the cascade
    runs them through each level together, in half the time of one by one, and in a
    thread of its own beside the detector):
    :meth:`detect` (in frame order: each frame is searched around the last
    face) and :meth:`landmarks`.

    Convention: ``__call__(frame)``: BGR ``uint8`` ``(H, W, 3)`` -> iBUG-68
    ``float64`` ``(68, 2)`` frame pixels, or ``None`` without a face.
    """

    def __init__(self, predictor_path=None, search: float = 1.6, near_side: float = 90.0,
                 contrast: float | None = PREDICTOR_CONTRAST, max_roll: float | None = MAX_ROLL,
                 mirror: bool = True):
        import dlib

        predictor_path = predictor_path or default_predictor_path()
        if predictor_path is None:
            raise GlaamError("dlib's 68-point shape predictor is not installed "
                             "(pip install 'glaam[teacher]': face_recognition_models ships it)")
        self._dlib = dlib
        self.detector = hog_detector()
        self.finder = FaceFinder("dlib")
        self.cascade = cascade_for(predictor_path)
        self.predictor = dlib.shape_predictor(str(predictor_path)) if self.cascade is None else None
        self.search = search
        self.near_side = near_side
        self.contrast = contrast
        self.max_roll = max_roll
        self.mirror = mirror
        self.reset()

    def reset(self) -> None:
        """Forget the last face (a new video)."""
        self.box: tuple[float, float, float, float] | None = None  # last face (x0, y0, x1, y1)

    def _detect(self, gray: np.ndarray, offset=(0.0, 0.0), k: float = 1.0):
        """The largest face box in ``gray`` scaled by ``k``, in the frame of ``gray`` moved by ``offset``."""
        small = gray if k == 1.0 else cv2.resize(gray, None, fx=k, fy=k,
                                                 interpolation=cv2.INTER_AREA if k < 1.0 else cv2.INTER_LINEAR)
        rects = self.detector(small, 0)
        if not len(rects):
            return None
        r = max(rects, key=lambda r: r.area())
        return (offset[0] + r.left() / k, offset[1] + r.top() / k,
                offset[0] + (r.right() + 1) / k, offset[1] + (r.bottom() + 1) / k)

    def near(self, gray: np.ndarray, box):
        """The detector's box of the face in ``box``, searched for in a crop :attr:`search` times
        ``box`` around it with the face scaled to :attr:`near_side` pixels; ``None`` when it finds
        no face there, or the crop is cut off by the frame's edge.

        Convention: ``gray`` ``uint8`` ``(H, W)``; boxes ``(x0, y0, x1, y1)`` in its pixels.
        """
        x0, y0, x1, y1 = box
        side = self.search * max(x1 - x0, y1 - y0)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        h, w = gray.shape
        a, b = int(max(0, cx - side / 2)), int(max(0, cy - side / 2))
        c, d = int(min(w, cx + side / 2)), int(min(h, cy + side / 2))
        k = self.near_side / max(x1 - x0, 1.0)
        if min(c - a, d - b) * k < DLIB_WINDOW:  # cut off by the frame's edge
            return None
        return self._detect(np.ascontiguousarray(gray[b:d, a:c]), (a, b), k)

    def detect(self, frame: np.ndarray):
        """``(gray frame, face box (x0, y0, x1, y1))`` of the most prominent face, or ``None``.

        Stateful: searches around the last frame's face first, so call it in frame order.

        Convention: ``frame`` BGR (or gray) ``uint8``; the box in its pixels, ``x1 - x0`` the
        width (dlib's right and bottom edges plus one).
        """
        gray = self.image(frame)
        box = self.near(gray, self.box) if self.box is not None else None
        if box is None:
            faces = self.finder.find(frame)
            if faces:
                f = faces[0]
                self.box = (f.x, f.y, f.x + f.w, f.y + f.h)
                box = self.near(gray, self.box) or self.box  # the box at the face's standard scale
        self.box = box
        return None if box is None else (gray, box)

    @staticmethod
    def image(frame: np.ndarray) -> np.ndarray:
        """The image :meth:`landmarks` reads a face of ``frame`` from (the gray frame :meth:`detect`
        gives with its box), for a box found otherwise.

        Convention: ``frame`` BGR (or gray) ``uint8``; the result gray ``uint8`` ``(H, W)``.
        """
        return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)

    def landmarks(self, grays, boxes) -> np.ndarray:
        """The landmarks ``(n, 68, 2)`` ``float64`` (frame pixels ``(x, y)``) of the faces
        :meth:`detect` found: its gray frames and boxes.

        With :attr:`contrast` set, a face whose box holds less contrast is
        read from a crop around it stretched to that contrast (:func:`face_crop`).
        With :attr:`max_roll` set, a face whose points are rolled by more is
        labelled again in a crop turned upright about it (:meth:`_upright`).
        """
        return self._landmarks(grays, boxes, defer=False)[0]

    def landmarks_deferred(self, grays, boxes) -> tuple[np.ndarray, list]:
        """:meth:`landmarks` with the mirror images left for later: ``(points, views)``, the
        points of each face as it is and, with :attr:`mirror`, a :class:`MirrorView` of each
        (``None`` entries without it); ``(points + mirrored(views)) / 2`` are the faces' landmarks,
        for the faces picked: :meth:`landmarks`' to rounding, except that the roll test and a
        rolled face's upright crop read the face's own points, not their mean with the mirror
        image's.
        """
        return self._landmarks(grays, boxes, defer=True)

    def _landmarks(self, grays, boxes, defer: bool):
        points, views = self._predict(grays, boxes, defer)
        if self.max_roll is not None:
            rolled = [i for i, pts in enumerate(points) if abs(eye_roll(pts)) > self.max_roll]
            if rolled:
                upright = [self._upright(grays[i], points[i]) for i in rolled]
                found = [(i, u) for i, u in zip(rolled, upright) if u is not None]
                if found:
                    again, seen = self._predict([u[0] for _, u in found], [u[1] for _, u in found], defer)
                    for (i, (_, _, back)), pts, view in zip(found, again, seen):
                        points[i] = pts @ back[:, :2].T + back[:, 2]
                        views[i] = view and view.then(back)
        return points, views

    def mirrored(self, views) -> np.ndarray:
        """The points ``(n, 68, 2)`` of the faces of ``views`` (:meth:`landmarks_deferred`) read
        from their mirror images, mapped back to the frames' pixels and paired by :data:`IBUG_MIRROR`."""
        if not views:
            return np.zeros((0, 68, 2))
        pts = self._points([v.crop for v in views], [v.box for v in views])
        return np.stack([v.back(p) for v, p in zip(views, pts)])

    def _predict(self, grays, boxes, defer: bool = False):
        """``(points, views)``: the predictor's points ``(n, 68, 2)`` in ``grays[i]``'s pixels for
        the face in ``boxes[i]`` (stretched to :attr:`contrast` where it holds less; with
        :attr:`mirror`, the mean of the face's and its mirror image's points, or with ``defer``
        the face's alone and each mirror image's :class:`MirrorView` in ``views``, else
        ``views`` ``None`` each).

        Convention: ``grays`` ``uint8`` ``(H, W)`` each; boxes ``(x0, y0, x1, y1)`` as :meth:`detect`
        gives them (rounded to whole pixels here); points ``float64`` ``(x, y)``.
        """
        boxes = [tuple(int(round(v)) for v in box) for box in boxes]  # as dlib's rectangle holds them
        n = len(boxes)
        offsets = np.zeros((n, 1, 2))
        if self.contrast is not None:
            grays, boxes = list(grays), list(boxes)
            for i, (g, b) in enumerate(zip(grays, boxes)):
                crop = face_crop(g, b, self.contrast)
                if crop is not None:
                    grays[i], offsets[i, 0], boxes[i] = crop
        if not self.mirror:
            return self._points(grays, boxes) + offsets, [None] * n
        # each face once as it is and once flipped left to right, its points mapped back
        views = [MirrorView(*mirror_crop(g, b), offset=tuple(o[0])) for g, b, o in zip(grays, boxes, offsets)]
        if defer:
            return self._points(grays, boxes) + offsets, views
        both = self._points(list(grays) + [v.crop for v in views], list(boxes) + [v.box for v in views])
        back = np.stack([v.back(p, offset=False) for v, p in zip(views, both[n:])])
        return (both[:n] + back) / 2 + offsets, [None] * n

    def _points(self, grays, boxes) -> np.ndarray:
        """The shape predictor's points ``(n, 68, 2)`` for whole-pixel ``boxes`` of ``grays``."""
        if self.cascade is not None:
            # dlib rounds its points to whole pixels, 0.29 px of error (RMS, each axis) on top of
            # the prediction's, 0.015 eye distances on a face 50 px wide: the labels keep the fractions
            return self.cascade.predict_many(grays, boxes, rounded=False)
        rects = [self._dlib.rectangle(*box) for box in boxes]
        return np.array([[[p.x, p.y] for p in self.predictor(g, r).parts()] for g, r in zip(grays, rects)],
                        dtype=np.float64).reshape(len(rects), 68, 2)

    def _upright(self, gray: np.ndarray, points: np.ndarray):
        """``(crop, box, back)``: the face of ``points`` in a crop of ``gray`` turned so its eye
        line is level, the detector's box of it there, and the ``(2, 3)`` affine map from the
        crop's pixels back to ``gray``'s; ``None`` when the detector finds no face in the crop.

        The crop reaches the points' extent each way from their centre (twice it across) and
        keeps the frame's resolution; the detector sees it scaled so the face is
        :attr:`near_side` wide.

        Convention: ``gray`` ``uint8`` ``(H, W)``; ``points`` iBUG-68 ``(68, 2)`` in its pixels.
        """
        centre = points.mean(axis=0)
        half = float(np.ptp(points, axis=0).max())
        h, w = gray.shape
        a, b = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
        c, d = int(min(w, centre[0] + half + 1)), int(min(h, centre[1] + half + 1))
        turn = cv2.getRotationMatrix2D((float(centre[0] - a), float(centre[1] - b)), -eye_roll(points), 1.0)
        crop = cv2.warpAffine(gray[b:d, a:c], turn, (c - a, d - b), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
        width = float(np.linalg.norm(points[16] - points[0]))  # the jaw's ends: about the detector's box
        box = self._detect(crop, k=self.near_side / max(width, 1.0))
        if box is None:
            return None
        back = cv2.invertAffineTransform(turn)
        back[:, 2] += (a, b)
        return crop, box, back

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        found = self.detect(frame)
        return None if found is None else self.landmarks([found[0]], [found[1]])[0]


class LandmarkStarts:
    """Starts for the tracker from the teacher's landmarks (a :data:`glaam.tracking.tracker.BoxStarts`,
    at re-initialisation and after an error jump): over a face box the finder found, the teacher's
    points fitted with the tracker's shape held (``shape_levels``: the active model's,
    :func:`~glaam.adapt.fit.fit_landmarks`), which give the face's pose and expression.

    :class:`DlibTeacher` predicts the points in the detector's box of that face at its standard
    scale (:meth:`DlibTeacher.near`; the finder's own box where it finds none there), as it
    labels; a teacher of whole frames (:data:`Teacher`) is asked for the frame's face.  The
    active model's search, not the teacher, gives the frame's fit: the start only puts it in
    the model's basin where the box's frontal, neutral starts lie outside it (a head turned or
    an expression held far from the last fit), and the tracker's checks still apply to it.  A
    fit whose inner points miss the teacher's by more than ``max_fit_error`` eye distances gives
    no start.

    Convention: ``__call__(frame_bgr, box)``: BGR (or gray) ``uint8`` frame and a
    :class:`~glaam.detect.finder.FaceBox` in its pixels; returns at most one start ``(6 + k,)``
    in the same pixels.
    """

    def __init__(self, model: CandideModel, shape_levels=None, teacher: Teacher | None = None,
                 max_fit_error: float = TeacherSettings.max_fit_error):
        # the tracker's own shape: a start fitted under another shape puts the face's pose off by
        # the difference (fitted with the shape free, the generic model's fits from these starts
        # lie off the montage's faces on 36 of 860 frames, against 5)
        levels = np.zeros(model.n_shape_units) if shape_levels is None else shape_levels
        self.model = _HeldShape(model, levels)
        self.teacher = teacher if teacher is not None else DlibTeacher()
        self.max_fit_error = max_fit_error

    def __call__(self, frame_bgr: np.ndarray, box) -> list[np.ndarray]:
        if hasattr(self.teacher, "near"):
            gray = frame_bgr if frame_bgr.ndim == 2 else cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
            corners = (box.x, box.y, box.x + box.w, box.y + box.h)
            pts = self.teacher.landmarks([gray], [self.teacher.near(gray, corners) or corners])[0]
        else:
            pts = self.teacher(frame_bgr)
        if pts is None:
            return []
        h, w = frame_bgr.shape[:2]
        try:
            fit = held_fit(self.model, pts, (w, h), self.max_fit_error)
        except GlaamError:  # too few of the points usable
            return []
        return [] if fit is None else [fit.params]


def teacher_options() -> str:
    """The default :class:`DlibTeacher`'s options (its constructor's defaults, the predictor's file
    name), as text: labels made with other options are other labels (a cached person model's key)."""
    params = inspect.signature(DlibTeacher.__init__).parameters.values()
    options = {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}
    options["predictor_path"] = getattr(default_predictor_path(), "name", None)
    return repr(sorted(options.items()))


def eye_roll(points: np.ndarray) -> float:
    """The roll of iBUG-68 ``points`` ``(68, 2)``: the angle of the line from the subject's right
    outer eye corner to the left one, degrees, positive when it turns counter-clockwise on the
    screen (image y down), as ``cv2.getRotationMatrix2D`` takes angles."""
    dx, dy = points[EYE_CORNERS[1]] - points[EYE_CORNERS[0]]
    return -math.degrees(math.atan2(dy, dx))


def around(box, shape, margin: float) -> tuple[int, int, int, int]:
    """``(a, b, c, d)``: the crop ``[b:d, a:c]`` of a frame of ``shape`` ``(H, W[, C])`` that holds
    ``box`` ``(x0, y0, x1, y1)`` (whole pixels) and ``margin`` box widths each side, within the frame."""
    x0, y0, x1, y1 = box
    h, w = shape[:2]
    pad = int(math.ceil(margin * max(x1 - x0, y1 - y0)))
    return max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)


def face_crop(gray: np.ndarray, box, contrast: float, margin: float = 0.5):
    """``(crop, (x, y) of its corner, box in the crop)`` of a face whose box holds less than
    ``contrast`` (the standard deviation of its gray values), else ``None``: ``gray`` around
    ``box`` with ``margin`` box widths each side, its values mapped by ``v -> k (v - m) + 128``
    (``m`` the box's mean, saturating: the predictor reads differences of pixels only, and
    centred at mid-gray the fewest saturate) so that the box holds ``contrast``.

    Convention: ``gray`` ``uint8`` ``(H, W)``; ``box`` ``(x0, y0, x1, y1)`` whole pixels
    (``x1 - x0`` the width); the crop ``uint8``, the box in its pixels.
    """
    x0, y0, x1, y1 = box
    h, w = gray.shape[:2]
    face = gray[max(0, y0):max(min(h, y1), 1), max(0, x0):max(min(w, x1), 1)]
    mean, std = (float(v[0, 0]) for v in cv2.meanStdDev(face))
    if std >= contrast:
        return None
    k = contrast / max(std, 1.0)
    a, b, c, d = around(box, gray.shape, margin)
    crop = cv2.convertScaleAbs(gray[b:d, a:c], alpha=k, beta=128.0 - k * mean)
    return crop, (a, b), (x0 - a, y0 - b, x1 - a, y1 - b)


def mirror_crop(gray: np.ndarray, box, margin: float = 0.5):
    """``(crop, box in it, (u, v))``: ``gray`` around ``box`` (``margin`` box widths each side)
    flipped left to right, the box's mirror image in that crop, and the map back: a point
    ``(x, y)`` of the crop is ``(u - x, v + y)`` in ``gray``.

    The predictor's feature pixels lie within the mean shape's extent (the box, and a tenth of it
    below), so the margin leaves each one on the same pixel as in the whole frame.

    Convention: ``gray`` ``uint8`` ``(H, W)``; ``box`` ``(x0, y0, x1, y1)`` whole pixels, as
    :meth:`DlibTeacher._predict` passes them to the predictor.
    """
    x0, y0, x1, y1 = box
    a, b, c, d = around(box, gray.shape, margin)
    crop = cv2.flip(gray[b:d, a:c], 1)
    last = c - a - 1  # the crop's last column: x -> last - x flips it
    return crop, (last - (x1 - a), y0 - b, last - (x0 - a), y1 - b), (float(a + last), float(b))


@dataclass(frozen=True)
class MirrorView:
    """A face's mirror image as the predictor reads it (:func:`mirror_crop`), kept to predict later
    (:meth:`DlibTeacher.mirrored`): ``crop`` ``uint8`` flipped left to right, ``box`` the face's
    box in it (whole pixels), ``flip`` ``(u, v)`` (a point ``(x, y)`` of the crop is ``(u - x,
    v + y)`` in the image it was cut from), ``offset`` that image's corner in the frame's gray
    image (a contrast crop's), ``to_frame`` ``(2, 3)`` an affine map applied last (an upright
    crop's back to the frame; ``None``: none).
    """

    crop: np.ndarray
    box: tuple[int, int, int, int]
    flip: tuple[float, float]
    offset: tuple[float, float] = (0.0, 0.0)
    to_frame: np.ndarray | None = None

    def then(self, affine: np.ndarray) -> "MirrorView":
        """This view with ``affine`` ``(2, 3)`` applied after its own maps."""
        m = np.asarray(affine, float)
        if self.to_frame is not None:
            m = np.hstack([m[:, :2] @ self.to_frame[:, :2], (m[:, :2] @ self.to_frame[:, 2] + m[:, 2])[:, None]])
        return dataclasses.replace(self, to_frame=m)

    def back(self, points: np.ndarray, offset: bool = True) -> np.ndarray:
        """The predictor's ``points`` ``(68, 2)`` on :attr:`crop` as the face's own iBUG-68 points in
        the frame (``offset=False``: in the image the crop was cut from, before any map)."""
        out = points[IBUG_MIRROR]
        out[:, 0] = self.flip[0] - out[:, 0]
        out[:, 1] += self.flip[1]
        if not offset:
            return out
        out += self.offset
        return out if self.to_frame is None else out @ self.to_frame[:, :2].T + self.to_frame[:, 2]


class _OneByOne:
    """Any :data:`Teacher` in :class:`DlibTeacher`'s two steps: ``detect`` keeps the frame and
    ``landmarks`` calls the teacher on each (``None`` where it finds no face)."""

    def __init__(self, teacher: Teacher):
        self._teacher = teacher

    def detect(self, frame):
        return frame, None

    def landmarks(self, frames, _boxes):
        return [self._teacher(f) for f in frames]


#: frames :func:`label_video` gathers before the teacher predicts their landmarks together: the
#: cascade's cost per NumPy call spread over 32 predictions (each face and its mirror image), in
#: batches few enough that a short clip's last ones are still shared between the two threads
LABEL_BATCH = 16
#: batches whose landmarks may wait to be predicted while the teacher detects the next faces: the
#: two steps' times vary from batch to batch, and neither waits for the other on each
LABEL_AHEAD = 2
#: :func:`label_video` leaves the mirror images for the frames picked (:func:`mirror_labels`) only
#: where it labels more than this many times :attr:`TeacherSettings.frames`: a mirror image left
#: is predicted after the labelling, in turn, where the others are predicted in the landmark
#: thread beside the detector, so leaving them saves time only where most are never predicted
#: (the labelling of 75-97 frames took 2-9% longer so, of 150-200 frames 9-15% less)
DEFER_MIRRORS = 2
#: the mirror images :func:`label_video` keeps for later, at most this many bytes in all: a face
#: whose crop (twice its box each way, at the frame's resolution) is more than its share, this
#: over the frames it labels, is mirrored at once (at 200 frames, a box wider than 410 pixels)
MIRROR_BYTES = 128 << 20
#: how far apart two detections of a face may lie for the frames between them to take boxes
#: between theirs (:func:`boxes_agree`): a tenth of a box width more than dlib's boxes of one face
#: move between crops of it (0.07-0.09), and a tenth more than a step of its pyramid (6/5)
BETWEEN_OFFSET = 0.2
BETWEEN_RATIO = 1.32
#: ... and no shot cut between them: the tracker's threshold on the thumbnails' change
SHOT_CUT = TrackerSettings().shot_cut


def face_frame_points(points: np.ndarray) -> np.ndarray:
    """Landmarks in the face's own frame: eye-corner midpoint at 0, eye line along +x, IOD 1.

    Convention: ``points`` ``(n, 68, 2)`` frame pixels (x right, y down);
    returns ``(n, 68, 2)`` dimensionless, y down.

    >>> p = np.zeros((1, 68, 2)); p[0, 36] = [10, 20]; p[0, 45] = [10, 40]; p[0, 30] = [0, 30]
    >>> face_frame_points(p)[0, 30].round(6).tolist()
    [0.0, 0.5]
    """
    p = np.asarray(points, float)
    a, b = p[:, EYE_CORNERS[0]], p[:, EYE_CORNERS[1]]
    mid, e = (a + b) / 2, b - a
    iod = np.linalg.norm(e, axis=1)
    c, s = e[:, 0] / iod, e[:, 1] / iod
    q = p - mid[:, None]
    x = (c[:, None] * q[..., 0] + s[:, None] * q[..., 1]) / iod[:, None]
    y = (-s[:, None] * q[..., 0] + c[:, None] * q[..., 1]) / iod[:, None]
    return np.stack([x, y], axis=-1)


def select_spread(features: np.ndarray, order: np.ndarray, count: int, time_fraction: float = 1 / 3) -> list[int]:
    """Up to ``count`` rows of ``features``: a share evenly spaced in ``order``, the rest farthest-point.

    ``order`` ``(n,)`` the rows' frame indexes (increasing); ``features``
    ``(n, d)`` any units (Euclidean distances).  Returns row indexes, sorted.

    >>> f = np.array([[0.0], [0.1], [0.2], [5.0], [0.15]])
    >>> select_spread(f, np.arange(5), 2, time_fraction=0.5)
    [0, 3]
    """
    n = len(features)
    if count >= n:
        return list(range(n))
    chosen = sorted({int(round(v)) for v in np.linspace(0, n - 1, max(1, int(count * time_fraction)))})
    dist = np.min(np.linalg.norm(features[:, None] - features[chosen][None], axis=2), axis=1)
    while len(chosen) < count:
        i = int(np.argmax(dist))
        if dist[i] <= 0:
            break
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(features - features[i], axis=1))
    return sorted(chosen)


class _HeldShape:
    """``model`` with its shape units fixed at ``levels``: the standard shape moved by them.

    :func:`glaam.adapt.fit.fit_landmarks` on it with no shape units to fit
    fits pose and action units under the person's shape.
    """

    def __init__(self, model: CandideModel, levels: np.ndarray):
        self._model, self._levels = model, np.asarray(levels, float)
        self.standard_shape = model.standard_shape + model.shape_basis @ self._levels

    def __getattr__(self, name):
        return getattr(self._model, name)

    def shape(self, sigma, shape_levels=None):
        extra = 0.0 if shape_levels is None else np.asarray(shape_levels, float)
        return self._model.shape(sigma, self._levels + extra)


def detection_stride(interval: float, fps: float, stride: int) -> int:
    """Labelled frames from one of the detector's boxes to the next: as many as ``interval`` seconds
    of video hold at ``fps`` with ``stride`` frames between labelled ones, at least 1.

    >>> detection_stride(0.15, 25.0, 1), detection_stride(0.15, 30.0, 1), detection_stride(0.15, 25.0, 2)
    (3, 4, 1)
    """
    return max(1, int(interval * fps / stride + 1e-9))


def boxes_between(before, after, count: int) -> list[tuple[float, float, float, float]]:
    """``count`` boxes evenly spaced in time between two boxes of a face: centres on the line from
    one to the other, widths and heights in geometric steps (a face coming closer grows by a
    constant factor a frame).

    Convention: boxes ``(x0, y0, x1, y1)`` in one frame's pixels, ``x1 - x0`` the width.

    >>> [round(v, 6) for v in boxes_between((0, 0, 10, 10), (30, 0, 70, 40), 1)[0]]
    [17.5, 2.5, 37.5, 22.5]
    """
    (a0, b0, a1, b1), (c0, d0, c1, d1) = before, after
    out = []
    for i in range(1, count + 1):
        t = i / (count + 1)
        cx, cy = (1 - t) * (a0 + a1) / 2 + t * (c0 + c1) / 2, (1 - t) * (b0 + b1) / 2 + t * (d0 + d1) / 2
        w, h = (a1 - a0) ** (1 - t) * (c1 - c0) ** t, (b1 - b0) ** (1 - t) * (d1 - d0) ** t
        out.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
    return out


def boxes_agree(a, b, offset: float = BETWEEN_OFFSET, ratio: float = BETWEEN_RATIO) -> bool:
    """Whether two boxes of a face lie close enough for :func:`boxes_between` to stand for the
    detector between them: :meth:`FaceBox.matches <glaam.detect.finder.FaceBox.matches>` with
    ``offset`` and ``ratio`` (centres within ``offset`` of the wider one's width, widths within
    ``ratio``), and neither box empty.

    Convention: boxes ``(x0, y0, x1, y1)`` in one frame's pixels.
    """
    fa, fb = (FaceBox(x0, y0, x1 - x0, y1 - y0, "dlib") for x0, y0, x1, y1 in (a, b))
    return min(fa.w, fb.w) > 0 and fa.matches(fb, offset, ratio)


def _between(steps, before, after, waiting, cut: bool):
    """The faces of the ``waiting`` frames ``[(index, frame)]``, labelled between the detections
    ``before`` and ``after`` (``(image, box)`` or ``None``): boxes between theirs where the two
    agree (:func:`boxes_agree`) and no frame from ``before``'s to ``after``'s is a shot ``cut``
    from the one before it, else each frame's own detection (frames without a face left out).
    Returns ``[(index, frame, (image, box))]``."""
    if not waiting:
        return []
    if before is not None and after is not None and not cut and boxes_agree(before[1], after[1]):
        return [(i, f, (steps.image(f), box))
                for (i, f), box in zip(waiting, boxes_between(before[1], after[1], len(waiting)))]
    found = [(i, f, steps.detect(f)) for i, f in waiting]
    return [face for face in found if face[2] is not None]


def label_video(video, teacher: Teacher, settings: TeacherSettings, model: CandideModel):
    """Run ``teacher`` on every ``stride``-th frame of ``video`` (a path, or an open
    :class:`~glaam.io.video.VideoSource`, read from its start and left open).

    A two-step teacher with an ``image`` step (:class:`DlibTeacher`) detects
    the face on one labelled frame in :func:`detection_stride` (frames
    :attr:`TeacherSettings.detect_interval` seconds apart); the frames
    between two detections that agree (:func:`boxes_agree`) take boxes
    between theirs (:func:`boxes_between`), and are detected one by one where
    the two do not, where one found no face, or where a shot cut lies between
    them (the tracker's test: :func:`~glaam.tracking.tracker.thumbnail_change`
    above :attr:`~glaam.tracking.tracker.TrackerSettings.shot_cut`).  The detector took half of a
    labelled frame's time, and the predictor needs its box only roughly: the
    tracks of person models so labelled score as those with a box on every
    frame (docs/expressions.md, "Boxes between detections").

    Returns ``(frames read, labelled count, {index: Label})``: each found
    face's frame around the face (:func:`label_crop`: what training reads of it)
    shrunk by ``factor`` (1, 2, 4 or 8: the working window shrinks large faces
    anyway, and the labels are kept in memory) with its landmarks in that
    image's pixels.  Unless
    :attr:`TeacherSettings.mirror_all`, a teacher with a mirror step
    (:class:`DlibTeacher`) labelling more than :data:`DEFER_MIRRORS` times
    :attr:`TeacherSettings.frames` frames leaves each face's mirror image in
    its :attr:`Label.mirror` and its points in :attr:`Label.points` the
    face's own: :func:`mirror_labels` finishes the frames picked.
    """

    eyes = model.standard_shape[[53, 20], :2]  # CANDIDE-3 outer eye corners (model units)
    iod_model = float(np.linalg.norm(eyes[0] - eyes[1]))
    found, labelled = {}, 0
    with contextlib.nullcontext(video) if isinstance(video, VideoSource) else open_video(video) as v:
        total = v.n_frames or settings.candidates
        if settings.max_frames is not None:
            total = min(total, settings.max_frames)
        stride = max(1, math.ceil(total / max(settings.candidates, 1)))
        two_steps = hasattr(teacher, "detect") and hasattr(teacher, "landmarks")
        steps = teacher if two_steps else _OneByOne(teacher)

        # the mirror images left for the frames picked where that saves predictions: each one left
        # is predicted after the labelling, alone, where the others share the landmark thread
        # with the detector's (docs/expressions.md, "Mirrored labels")
        to_label = math.ceil(total / stride)
        defer = (not settings.mirror_all and getattr(steps, "mirror", False) and hasattr(steps, "mirrored")
                 and to_label > DEFER_MIRRORS * settings.frames)
        view_bytes = MIRROR_BYTES / to_label  # each face's share of the mirror images kept

        def predict(batch):
            """The landmarks of ``batch`` ``[(index, frame, detected)]`` into ``found``."""
            grays, boxes = [d[0] for _, _, d in batch], [d[1] for _, _, d in batch]
            if defer:
                points, views = steps.landmarks_deferred(grays, boxes)
                large = [i for i, view in enumerate(views) if view is not None and view.crop.nbytes > view_bytes]
                if large:  # mirrored now: their crops would take more than their share
                    points[large] = (points[large] + steps.mirrored([views[i] for i in large])) / 2
                    for i in large:
                        views[i] = None
            else:
                points, views = steps.landmarks(grays, boxes), [None] * len(batch)
            for (index, frame, _), pts, view in zip(batch, points, views):
                if pts is None:
                    continue
                pts = np.asarray(pts, float)
                if pts.shape != (68, 2) or not np.isfinite(pts[list(EYE_CORNERS)]).all():
                    continue
                n = reduction_for(np.linalg.norm(pts[EYE_CORNERS[1]] - pts[EYE_CORNERS[0]]) / iod_model)
                x0, y0, x1, y1 = label_crop(pts, frame.shape, n)
                # an array of its own where the crop is part of the frame: the frame is not kept
                image = np.ascontiguousarray(shrink(frame[y0:y1, x0:x1], n))
                found[index] = Label(image, shrunk(pts, n, (x0, y0)), n, view, (x0, y0))

        # decoded in a thread of their own (OpenCV releases the GIL), up to a batch ahead of the
        # teacher, so that it decodes while a batch is predicted here; a two-step teacher's
        # batches predicted in another while it detects the next ones (dlib's detector releases
        # the GIL too), up to LABEL_AHEAD batches behind, and a batch that finds them all
        # waiting, or the last, predicted here; any other teacher in turn; all of it in this
        # thread where glaam runs in one (glaam batch's workers: the same labels)
        batch, pending = [], collections.deque()
        every = detection_stride(settings.detect_interval, v.fps, stride) if hasattr(steps, "image") else 1
        alone = one_thread()
        with (InTurn if alone else partial(ReadAhead, depth=LABEL_BATCH))(
                v, settings.max_frames, every=stride) as frames, \
                ThreadPoolExecutor(1, thread_name_prefix="glaam-landmarks") if two_steps and not alone \
                else contextlib.nullcontext() as pool:

            def add(faces):
                """``faces`` ``[(index, frame, detected)]`` into the batch, predicted once it is full."""
                nonlocal batch
                for face in faces:
                    batch.append(face)
                    if len(batch) == LABEL_BATCH:
                        while pending and pending[0].done():
                            pending.popleft().result()
                        if pool and len(pending) < LABEL_AHEAD:
                            pending.append(pool.submit(predict, batch))
                        else:
                            predict(batch)
                        batch = []

            # the last detection, the frames labelled since it, whether one of those or this
            # frame is a shot cut from the labelled frame before it
            last, waiting, cut, thumb = None, [], False, None
            for n, (index, _, frame, _) in enumerate(frames):
                labelled += 1
                if every > 1:
                    thumb, previous = shot_cut_thumbnail(frame), thumb
                    change = thumbnail_change(thumb, previous)
                    cut = cut or (change is not None and change > SHOT_CUT)
                if n % every:
                    waiting.append((index, frame))
                    continue
                detected = steps.detect(frame)
                add(_between(steps, last, detected, waiting, cut))
                add([(index, frame, detected)] if detected is not None else [])
                last, waiting, cut = detected, [], False
            add(_between(steps, last, None, waiting, cut))
            if batch:
                predict(batch)
            while pending:
                pending.popleft().result()
        read = v.frames_read if settings.max_frames is None else min(v.frames_read, settings.max_frames)
    return read, labelled, found


class Label(NamedTuple):
    """A frame :func:`label_video` found a face on: ``image`` the frame's pixels from ``origin``
    around the face (:func:`label_crop`) shrunk by ``factor`` (block means,
    :func:`glaam.warp.window.shrink`), ``points`` its iBUG-68 landmarks ``(68, 2)`` in ``image``'s
    pixels, and ``mirror`` the face's :class:`MirrorView` where its mirror image is still to be
    predicted (:func:`mirror_labels`), else ``None``."""

    image: np.ndarray
    points: np.ndarray
    factor: int
    mirror: MirrorView | None = None
    origin: tuple[int, int] = (0, 0)  # (x, y) of the image's corner in the frame, frame pixels

    @property
    def frame_points(self) -> np.ndarray:
        """:attr:`points` in the frame's pixels (the inverse of :func:`shrunk`), ``(68, 2)``."""
        return (self.points + 0.5) * self.factor - 0.5 + np.asarray(self.origin, float)


#: The face around its labels that a label keeps of its frame (:func:`label_crop`): this many times
#: the points' extent each way from their centre.  Training reads the square of
#: :data:`glaam.warp.window.CROP_HALF` (1.3) model units around the model's origin; the points
#: span about 1.5 units and their centre lies about 0.3 below the origin, so that square reaches
#: about 1.1 extents from their centre: 1.5 leaves room for a turned or rolled face
LABEL_CROP = 1.5


def label_crop(points: np.ndarray, shape, factor: int) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the part of a frame of ``shape`` a label keeps, :data:`LABEL_CROP`
    times the points' extent each way from their centre, its corner on the frame's grid of
    ``factor``-pixel blocks (so that the shrunk crop holds the shrunk frame's pixels there).

    Convention: ``points`` iBUG-68 ``(68, 2)`` frame pixels (NaN rows ignored); ``shape``
    ``(H, W[, C])``; the crop ``[y0:y1, x0:x1]``.
    """
    ok = points[np.isfinite(points).all(axis=1)]
    (cx, cy), half = (ok.min(axis=0) + ok.max(axis=0)) / 2, LABEL_CROP * float(np.ptp(ok, axis=0).max())
    h, w = shape[:2]
    x0, y0 = (max(0, math.floor((c - half) / factor) * factor) for c in (cx, cy))
    x1, y1 = min(w, math.ceil(cx + half)), min(h, math.ceil(cy + half))
    return x0, y0, max(x1, x0 + factor), max(y1, y0 + factor)


def shrunk(points: np.ndarray, factor: int, origin=(0, 0)) -> np.ndarray:
    """Frame-pixel ``points`` ``(..., 2)`` in the pixels of the frame cut at ``origin`` and shrunk
    ``factor`` times (block means: pixel centres at integers)."""
    return (points - np.asarray(origin, float) + 0.5) / factor - 0.5


def mirror_labels(teacher, labels: dict, indexes) -> None:
    """Finish the labels ``labels[i]`` (:class:`Label`, from :func:`label_video`) for ``i`` in
    ``indexes`` that still hold a mirror image: each face's points become the mean of its own and
    its mirror image's (:meth:`DlibTeacher.mirrored`, predicted together), as
    :meth:`DlibTeacher.landmarks` gives them; in place."""
    todo = [i for i in indexes if labels[i].mirror is not None]
    if not todo:
        return
    for i, pts in zip(todo, teacher.mirrored([labels[i].mirror for i in todo])):
        label = labels[i]
        points = (label.points + shrunk(pts, label.factor, label.origin)) / 2
        labels[i] = Label(label.image, points, label.factor, origin=label.origin)


def fit_frames(model: CandideModel, labels: dict, indexes, settings: TeacherSettings):
    """The person's shape and the fits of ``labels[i]`` under it: ``(shape, {i: params}, {i: error})``.

    Convention: ``labels`` index -> ``(image, (68, 2) landmarks, factor)`` as
    from :func:`label_video`; shape ``(n_shape_units,)`` levels; params
    ``(6 + k,)`` in the labelled image's pixels; errors in inter-ocular
    distances.
    """

    indexes = list(indexes)
    # the teacher's points carry a pixel of noise: a cost falling by less than a millionth moves
    # the parameters by about 1e-3 (against 1e-8's), and the fits end a quarter sooner
    free = FitOptions(yaw_starts=(0.0,), tolerance=FIT_TOLERANCE)
    step = max(1, len(indexes) // max(settings.shape_frames, 1))
    chosen = indexes[::step][:settings.shape_frames]
    shapes = [r.shape_levels for r in _fits(model, labels, chosen, free) if _kept(r, settings.max_fit_error)]
    if not shapes:
        raise GlaamError("no frame's landmarks could be fitted to find the person's shape")
    shape = median(np.array(shapes), axis=0)
    params, errors = {}, {}
    for i, r in zip(indexes, _fits(_HeldShape(model, shape), labels, indexes, HELD_FIT)):
        if _kept(r, settings.max_fit_error):
            params[i], errors[i] = r.params, r.inner_error
    return shape, params, errors


def _fits(model, labels: dict, indexes, options: FitOptions):
    """The landmark fits of ``labels[i]`` for ``i`` in ``indexes``, solved side by side."""
    if not indexes:
        return []
    sizes = [(labels[i][0].shape[1], labels[i][0].shape[0]) for i in indexes]
    return fit_landmarks_many(model, np.stack([labels[i][1] for i in indexes]), sizes, options=options)


def held_fit(held: "_HeldShape", points: np.ndarray, image_size, max_fit_error: float):
    """The landmark fit of a teacher's ``points`` with the shape of ``held`` held (pose and action
    units alone, :func:`~glaam.adapt.fit.fit_landmarks`), or ``None`` where it fails or its inner
    points miss the teacher's by more than ``max_fit_error`` eye distances.

    Convention: ``points`` iBUG-68 ``(68, 2)`` pixels of an image of ``image_size`` ``(w, h)``
    (NaN rows: points the teacher leaves out); the result's ``params`` ``(6 + k,)`` in the same
    pixels.  Raises :class:`~glaam.errors.GlaamError` when fewer than 8 of the points are usable.
    """
    return _kept(fit_landmarks(held, points, image_size=image_size, options=HELD_FIT), max_fit_error)


def _kept(r, max_fit_error: float):
    """The fit ``r`` where it succeeded within ``max_fit_error`` eye distances, else ``None``."""
    return r if r.success and r.inner_error <= max_fit_error else None


def teach_person_model(model: CandideModel, generic: ActiveModel, backend: WarpBackend, video,
                       settings: TeacherSettings | None = None, teacher: Teacher | None = None,
                       progress: Callable[[str], None] | None = None,
                       source: VideoSource | None = None) -> tuple[ActiveModel, TeacherReport]:
    """A person model of ``video`` trained on frames ``teacher`` labelled (see the module docstring).

    ``generic``: gives the texture mode and the perturbation protocol (it
    tracks nothing).  ``teacher``: default :class:`DlibTeacher`.  An integer
    :attr:`TeacherSettings.components` is capped at a third of the frames kept.
    ``backend``: the training backend (:func:`glaam.warp.make_backend`).
    ``source``: ``video`` already open, labelled from without opening it
    again (an HEVC file's decoder takes seconds to start).

    Returns the model and a :class:`TeacherReport`.  Raises
    :class:`~glaam.errors.TooFewFitsError` when fewer than :attr:`TeacherSettings.min_frames`
    frames have a face the teacher found and a good fit.
    """

    settings = settings or TeacherSettings()
    protocol = generic.protocol
    if settings.action_unit_scale is not None:
        protocol = dataclasses.replace(protocol, action_unit_scale=settings.action_unit_scale)
    if settings.perturbation_step is not None:
        protocol = dataclasses.replace(protocol, step=settings.perturbation_step)
    t0 = time.perf_counter()
    report = TeacherReport()
    if teacher is None:
        teacher = DlibTeacher()
    report.timings["load"] = time.perf_counter() - t0
    t = time.perf_counter()
    report.frames, report.labelled, labels = label_video(video if source is None else source, teacher,
                                                         settings, model)
    report.found = len(labels)
    report.timings["label"] = time.perf_counter() - t
    if progress:
        progress(f"teacher: found a face in {report.found} of {report.labelled} frames labelled")
    if report.found < settings.min_frames:
        raise TooFewFitsError(f"{video}: the landmark teacher found a face in only {report.found} of "
                         f"{report.labelled} frames labelled (need {settings.min_frames})")
    t = time.perf_counter()
    order = np.array(sorted(labels))
    points = np.stack([labels[i][1] for i in order])
    feats = face_frame_points(points)[:, 17:].reshape(len(order), -1)  # brows, nose, eyes, mouth
    feats = feats[:, np.isfinite(feats).all(axis=0)]  # points a teacher leaves out
    report.selected = [int(order[j]) for j in select_spread(feats, order, settings.frames)]
    mirrors = time.perf_counter()
    mirror_labels(teacher, labels, report.selected)
    mirrors = time.perf_counter() - mirrors
    report.timings["label"] += mirrors  # the labelling's last predictions
    t += mirrors
    shape, params, errors = fit_frames(model, labels, report.selected, settings)
    report.kept = sorted(params)
    report.shape_levels = shape.tolist()
    report.timings["fit"] = time.perf_counter() - t
    if len(params) < settings.min_frames:
        raise TooFewFitsError(f"{video}: only {len(params)} frames with a good landmark fit "
                         f"(need {settings.min_frames})")
    report.fit_error_median = float(median(list(errors.values())))
    t = time.perf_counter()
    name = str(getattr(video, "name", None) or video).rsplit("/", 1)[-1]
    images = {i: labels[i][0] for i in params}
    components = settings.components
    if not isinstance(components, float):
        # as many eigentextures as faces reproduce every training face: their residuals, and the
        # action units' gradients with them, would be projected out
        components = min(int(components), len(params) // 3)
    active = train_active_model(model, frame_sources(images, params, shape, name=name), generic.mode, backend,
                                components, protocol=protocol, mirror=False, ridge=settings.ridge)[0]
    report.timings["train"] = time.perf_counter() - t
    if settings.refine:
        t = time.perf_counter()
        fits, _ = track_fits(video, active, model, backend, max_frames=settings.max_frames)
        chosen, _ = select_frames(fits, settings.refine_keep)
        more = {fits[j].index: fits[j].params for j in chosen if fits[j].index not in params}
        report.refined = sorted(more)
        images.update(read_frames(video, more))
        params.update(more)
        active = train_active_model(model, frame_sources(images, params, shape, name=name), generic.mode,
                                    backend, components, protocol=protocol, mirror=False, ridge=settings.ridge)[0]
        report.timings["refine"] = time.perf_counter() - t
    report.seconds = time.perf_counter() - t0
    active.training = dict(active.training) | label_record(np.array([params[i] for i in sorted(params)])) | {
        "teacher": report.to_json() | {"video": str(video), "generic": dict(generic.training)}}
    return active, report


#: action-unit vectors of the training labels a person model keeps as re-initialisation starts
#: (:func:`label_record`): the tracker searches from each at the last good pose after losing the
#: face, and 8 cover a clip's expressions (farthest-point spread) at the cost of 8 searches
EXAMPLES = 8


def label_record(params: np.ndarray) -> dict:
    """What a person model keeps of its training labels for the tracker
    (:func:`glaam.tracking.tracker.action_unit_bounds`): each action unit's
    range, and :data:`EXAMPLES` action-unit vectors spread over them.

    Convention: ``params`` ``(n, 6 + k)`` the labels' parameters; returns
    JSON-ready lists of AU levels (``action_unit_range`` ``[low, high]``,
    each ``(k,)``; ``action_unit_examples`` ``(<= EXAMPLES, k)``).

    >>> record = label_record(np.array([[0.0] * 6 + [0.1, -1.0], [0.0] * 6 + [0.9, 0.5]]))
    >>> record["action_unit_range"], len(record["action_unit_examples"])
    ([[0.1, -1.0], [0.9, 0.5]], 2)
    """
    aus = np.asarray(params, float)[:, 6:]
    chosen = select_spread(aus, np.arange(len(aus)), EXAMPLES, time_fraction=0.0)
    return label_range(params) | {"action_unit_examples": aus[chosen].round(4).tolist()}
