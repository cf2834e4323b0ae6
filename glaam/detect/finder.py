"""Face detection proper: every face in a frame, and the check that a region still holds one.

The skin-colour stage (:mod:`glaam.detect.face`) finds skin-coloured
regions; this module decides whether there is a *face*.  Two detectors,
behind one interface:

- **dlib's HOG detector** (the ``detector`` extra, ``dlib-bin``; built in,
  no model file): frontal to half-profile faces, few false detections.  Its
  window is 80 pixels.
- **OpenCV's Haar cascades** (shipped with ``opencv-python``): the frontal
  cascade (``alt2``) and the profile cascade, on the frame and on its mirror
  image (the cascade knows one side only).  The window is 24 pixels; used
  when dlib is not installed.

:meth:`FaceFinder.find` runs the detector on the frame shrunk so that its
longer side is at most ``work_side`` (480 pixels for dlib, 320 for the
three Haar cascades, which cost more per pixel), which finds faces from
``window * long_side / work_side`` pixels up.  Smaller faces (down to
``min_face``) are looked for around the skin-colour candidates (the paper's
colour model, as a prior): each candidate's surroundings are checked at the
scale that makes the candidate a window wide, which costs a small crop
each.  A frame smaller than ``work_side`` where neither finds a face is
searched once more enlarged (at most to ``work_side``), for faces down to
``min_face`` that show no skin colour.  A face found at a pass's least
window is boxed at that window, however much narrower it is, so such a box
is measured again in a crop that enlarges it.  :meth:`FaceFinder.confirm`
is that crop check for a given box, and is how the tracker re-confirms the
face it follows.

Convention:
    Frames are OpenCV BGR ``uint8`` ``(H, W, 3)`` or gray ``(H, W)``.  Boxes
    :class:`FaceBox` ``(x, y, w, h)`` in frame pixels, origin top-left,
    upright (the detectors find faces rolled up to about 30 degrees in an
    upright box).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from glaam.detect.face import skin_candidates
from glaam.errors import GlaamError, OutputError
from glaam.io.atomic import atomic_path
from glaam.io.paths import user_dir

try:  # the optional `detector` extra
    import dlib
except ImportError:  # pragma: no cover - depends on the environment
    dlib = None

#: A crop check (:meth:`FaceFinder.confirm`) scales the box to this many
#: detector windows (``confirm_windows`` of each detector): dlib's 80-pixel
#: window is checked at 1.1 windows (its cost grows with the crop's area:
#: ~1 ms at 110 pixels), the Haar cascade's 24-pixel one at 2 windows, since
#: it needs several neighbouring detections (scales, shifts) to fire.
#: ... and the crop extends this many box widths around the box's centre.
CONFIRM_CROP = 1.35
#: A box near a pass's least window is measured again in a crop scaled to this many windows:
#: the face inside, at most a pyramid step narrower than its box, is then found a level or
#: more above the least.
REMEASURE_WINDOWS = 1.5
#: Skin-colour candidates checked for faces too small for the whole-frame pass.
MAX_SKIN_CHECKS = 3
HAAR_FRONTAL = "haarcascade_frontalface_alt2.xml"
HAAR_PROFILE = "haarcascade_profileface.xml"
#: Haar neighbours needed for a detection: OpenCV's default (3) admits a
#: false detection in a few percent of cluttered frames; 5 halves them and
#: keeps frontal and half-profile faces (the cascade fires 10-30 times on one).
HAAR_NEIGHBOURS = 5


#: :attr:`FaceBox.view` values: the face seen from the front (or a detector that cannot tell),
#: turned to the viewer's left (its nose on the left: negative yaw), or to the viewer's right
VIEW_FRONT, VIEW_LEFT, VIEW_RIGHT = 0, 1, 2
#: dlib's frontal detector is five HOG filters (``run()``'s index): front, turned left, turned
#: right, and the front rotated either way
_DLIB_VIEWS = {1: VIEW_LEFT, 2: VIEW_RIGHT}


@dataclass(frozen=True)
class FaceBox:
    """An upright face box in frame pixels; ``method`` the detector that found it; ``view`` which
    way it saw the face turned (:data:`VIEW_FRONT`, :data:`VIEW_LEFT`, :data:`VIEW_RIGHT`: dlib's
    sub-detectors tell; the Haar cascades and skin colour give :data:`VIEW_FRONT`)."""

    x: float
    y: float
    w: float
    h: float
    method: str
    view: int = VIEW_FRONT

    @property
    def center(self) -> tuple[float, float]:
        return (self.x + self.w / 2, self.y + self.h / 2)

    def matches(self, other: "FaceBox", max_offset: float = 0.5, max_ratio: float = 1.8) -> bool:
        """The same face: centres within ``max_offset`` of the larger width, widths within ``max_ratio``."""
        (ax, ay), (bx, by) = self.center, other.center
        size = max(self.w, other.w)
        ratio = max(self.w, other.w) / max(min(self.w, other.w), 1e-9)
        return math.hypot(ax - bx, ay - by) <= max_offset * size and ratio <= max_ratio


def prominent(boxes: list[FaceBox], frame_shape) -> list[FaceBox]:
    """``boxes`` most prominent first: the largest, then the nearest the frame's centre.

    Widths within 20 % of each other count as the same size (a detector's
    box width varies by about that over the frames of one face), so two
    faces of a size are ordered by their distance to the centre.

    Convention: ``frame_shape`` ``(H, W[, C])``.
    """
    if not boxes:
        return []
    h, w = frame_shape[:2]
    widest = max(b.w for b in boxes)

    def key(b: FaceBox):
        if b.w < 0.8 * widest:
            return (1, -b.w)
        cx, cy = b.center
        return (0, math.hypot(cx - (w - 1) / 2, cy - (h - 1) / 2))

    return sorted(boxes, key=key)


def _gray(frame: np.ndarray) -> np.ndarray:
    """Convention: a BGR(A) or gray ``uint8`` frame -> gray ``uint8`` ``(H, W)``."""
    img = np.asarray(frame)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))):
        raise GlaamError(f"face finder: expected a uint8 gray or BGR frame, got {img.dtype} {img.shape}")
    return img if img.ndim == 2 else cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)


class _OneAtATime:
    """A dlib detector whose calls take :data:`_DLIB_DETECTING` first: dlib's HOG detector
    corrupts memory when two threads run it at once (the teacher detects in one thread while it
    labels upright faces in another)."""

    def __init__(self, detector):
        self._detector = detector

    def __call__(self, image, upsample: int = 0):
        with _DLIB_DETECTING:
            return self._detector(image, upsample)

    def run(self, *args):
        """dlib's ``run``: ``(rects, scores, detector indexes)``."""
        with _DLIB_DETECTING:
            return self._detector.run(*args)

    @property
    def num_detectors(self) -> int:
        return self._detector.num_detectors


_DLIB_DETECTING = threading.Lock()


@functools.lru_cache(maxsize=None)
def hog_detector():
    """dlib's HOG frontal face detector, made once per process and shared (the face
    finder's and the landmark teacher's), its calls one at a time (:class:`_OneAtATime`).

    dlib builds it from a compressed description in 0.3-0.9 s; saved once in
    the user data folder's ``cache/`` (:func:`glaam.io.paths.user_dir`, one
    file per dlib version, 155 kB), it loads in 2 ms with the same
    detections.  A cache that cannot be written or read is skipped.
    """
    if dlib is None:
        raise GlaamError("the dlib face detector needs dlib: pip install 'glaam[detector]'")
    path = user_dir() / "cache" / f"dlib-{dlib.__version__}-frontal_face_detector.svm"
    if path.is_file():
        try:
            detector = dlib.fhog_object_detector(str(path))
            if detector.num_detectors > 0:
                return _OneAtATime(detector)
        except (RuntimeError, UnicodeError):  # a damaged file, or a name dlib cannot take: made again
            pass
    detector = dlib.get_frontal_face_detector()
    try:
        with atomic_path(path) as tmp:
            detector.save(str(tmp))
    except (OutputError, RuntimeError, UnicodeError):
        pass
    return _OneAtATime(detector)


#: dlib's HOG detector window, pixels: the least face it finds in an image
DLIB_WINDOW = 80


class _Dlib:
    window = DLIB_WINDOW
    confirm_windows = 1.1
    pyramid_step = 1.2  # dlib's image pyramid: 6/5
    #: the whole-frame pass's longer side: ~8 ms at 360 x 288 on one core of
    #: the development machine, growing with the area
    work_side = 480
    name = "dlib"

    def __init__(self):
        self._hog = hog_detector()

    def __call__(self, gray: np.ndarray) -> np.ndarray:
        """Convention: ``gray`` ``uint8`` ``(H, W)``; boxes ``(n, 5)`` ``(x, y, w, h, view)`` in its pixels."""
        rects, _, index = self._hog.run(gray, 0, 0)
        return np.array([[r.left(), r.top(), r.width(), r.height(), _DLIB_VIEWS.get(int(i), VIEW_FRONT)]
                         for r, i in zip(rects, index)], float).reshape(-1, 5)


class _Haar:
    window = 24
    confirm_windows = 2.0
    pyramid_step = 1.15  # detectMultiScale's scaleFactor below
    #: three cascades cost ~5x dlib's time per pixel (measured on the shared
    #: clips' frames); the 24-pixel window still finds faces from 7.5 % of the
    #: longer side at 320
    work_side = 320
    name = "haar"

    def __init__(self):
        base = getattr(getattr(cv2, "data", None), "haarcascades", "")
        self._cascades = []
        for name in (HAAR_FRONTAL, HAAR_PROFILE):
            path = os.path.join(base, name)
            c = cv2.CascadeClassifier(path) if hasattr(cv2, "CascadeClassifier") and os.path.isfile(path) else None
            self._cascades.append(None if c is None or c.empty() else c)

    @property
    def available(self) -> bool:
        return self._cascades[0] is not None

    def __call__(self, gray: np.ndarray) -> np.ndarray:
        """Convention: ``gray`` ``uint8`` ``(H, W)``; boxes ``(n, 5)`` ``(x, y, w, h, view)`` in its
        pixels, merged (view :data:`VIEW_FRONT`)."""
        frontal, profile = self._cascades
        kw = {"scaleFactor": self.pyramid_step, "minNeighbors": HAAR_NEIGHBOURS, "minSize": (self.window, self.window)}
        boxes = [np.asarray(frontal.detectMultiScale(gray, **kw), float).reshape(-1, 4)]
        if profile is not None:
            boxes.append(np.asarray(profile.detectMultiScale(gray, **kw), float).reshape(-1, 4))
            mirrored = np.asarray(profile.detectMultiScale(cv2.flip(gray, 1), **kw), float).reshape(-1, 4)
            mirrored[:, 0] = gray.shape[1] - mirrored[:, 0] - mirrored[:, 2]
            boxes.append(mirrored)
        merged = _merge(np.concatenate(boxes))
        return np.c_[merged, np.full(len(merged), float(VIEW_FRONT))]


def _merge(boxes: np.ndarray) -> np.ndarray:
    """One box per face from several cascades' boxes: the largest of each overlapping group.

    Convention: ``boxes`` ``(n, 4)`` ``(x, y, w, h)`` pixels -> ``(m, 4)``, widest first.
    """
    order = np.argsort(-boxes[:, 2])
    kept: list[np.ndarray] = []
    for b in boxes[order]:
        c = b[:2] + b[2:] / 2
        if all(np.hypot(*(c - (k[:2] + k[2:] / 2))) > 0.5 * k[2] for k in kept):
            kept.append(b)
    return np.array(kept, float).reshape(-1, 4)


class FaceFinder:
    """Finds faces in frames and confirms them in crops (see the module docstring).

    Parameters
    ----------
    method
        ``"dlib"``, ``"haar"`` or ``None`` (dlib when it is installed, else Haar).
    min_face, max_face
        Face widths looked for, frame pixels (``max_face`` ``None``: up to the frame's longer
        side, a face filling a phone's close-up).
    work_side
        Longer side of the frame in the whole-frame pass (``None``: the detector's own).
    """

    def __init__(self, method: str | None = None, min_face: float = 40.0, max_face: float | None = None,
                 work_side: int | None = None):
        if method is None:
            method = "dlib" if dlib is not None else "haar"
        if method == "dlib":
            if dlib is None:
                raise GlaamError("the dlib face detector needs dlib: pip install 'glaam[detector]'")
            self._detect = _Dlib()
        elif method == "haar":
            self._detect = _Haar()
            if not self._detect.available:
                raise GlaamError("no face detector: install dlib (pip install 'glaam[detector]') or an "
                                 "OpenCV with its Haar cascades (opencv-python-headless < 5)")
        else:
            raise GlaamError(f"unknown face detector {method!r}; choose dlib or haar")
        self.method = method
        self.min_face = float(min_face)
        self.max_face = None if max_face is None else float(max_face)
        self.work_side = int(work_side or self._detect.work_side)

    @property
    def window(self) -> int:
        """The detector's window, pixels: the least face it finds in the image it is given."""
        return self._detect.window

    @property
    def pyramid_step(self) -> float:
        """The ratio of one scale of the detector's image pyramid to the next: its boxes' sizes step by it."""
        return self._detect.pyramid_step

    def _run(self, gray: np.ndarray, factor: float) -> np.ndarray:
        """Detector boxes in ``gray``'s pixels, run on it resized by ``factor``.

        Convention: ``gray`` ``uint8`` ``(H, W)``; boxes ``(n, 5)`` ``(x, y, w, h, view)`` in its pixels.
        """
        gray = self._scaled(gray, factor)
        w = self._detect.window
        if min(gray.shape[:2]) < w:
            return np.zeros((0, 5))
        boxes = self._detect(gray)
        boxes[:, :4] /= factor
        return boxes

    @staticmethod
    def _scaled(gray: np.ndarray, factor: float) -> np.ndarray:
        """The image :meth:`_run` gives the detector: ``gray`` resized by ``factor`` (area averaging
        down, bilinear up)."""
        if factor == 1.0:
            return gray
        size = (max(1, round(gray.shape[1] * factor)), max(1, round(gray.shape[0] * factor)))
        return cv2.resize(gray, size, interpolation=cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR)

    def find(self, frame: np.ndarray) -> list[FaceBox]:
        """Every face found in ``frame``, most prominent first (:func:`prominent`).

        Convention: ``frame`` BGR or gray ``uint8``; boxes in its pixels.
        """
        gray = _gray(frame)
        h, w = gray.shape
        factor = min(1.0, self.work_side / max(h, w))
        boxes = [self._box(b) for b in self._run(gray, factor)]
        smallest = self._detect.window / factor  # the whole-frame pass finds faces from this width up
        passes = [smallest] * len(boxes)  # the least face each box's pass could find
        if smallest > self.min_face and np.asarray(frame).ndim == 3:
            for cand in skin_candidates(frame, min_size=int(self.min_face))[:MAX_SKIN_CHECKS]:
                cw = max(cand.size)
                if cw >= smallest or any(b.matches(FaceBox(*cand.box, "skin")) for b in boxes):
                    continue
                found = self._crop(gray, cand.center, cw)
                boxes += found
                passes += [cw / self._detect.confirm_windows] * len(found)
        if not boxes and smallest > self.min_face and max(h, w) < self.work_side:
            # a frame under the working size, without skin colour around its face (gray video,
            # odd light): enlarged up to that size, which costs no more than a larger frame's pass
            factor = min(self.work_side / max(h, w), self._detect.window / self.min_face)
            boxes = [self._box(b) for b in self._run(gray, factor)]
            passes = [self._detect.window / factor] * len(boxes)
        # a face up to a pyramid step under a pass's least window is found at that window, its box
        # too wide (a 62-pixel face boxed 73 wide): measured again in a crop that enlarges it well past
        boxes = [self._remeasured(gray, b) if b.w < least * self._detect.pyramid_step else b
                 for b, least in zip(boxes, passes)]
        largest = max(h, w) if self.max_face is None else self.max_face
        boxes = [b for b in boxes if self.min_face * 0.8 <= b.w <= largest * 1.25]
        return prominent(_unique(boxes), gray.shape)

    def _remeasured(self, gray: np.ndarray, box: FaceBox) -> FaceBox:
        """``box`` as the detector finds it in a crop that makes it :data:`REMEASURE_WINDOWS` windows wide."""
        found = [b for b in self._crop(gray, box.center, box.w, REMEASURE_WINDOWS) if b.matches(box)]
        return max(found, key=lambda b: b.w) if found else box

    def confirm(self, frame: np.ndarray, box: FaceBox) -> FaceBox | None:
        """The detector's box of the face in ``box`` (checked in a crop around it), or None.

        Convention: ``frame`` BGR or gray ``uint8``; ``box`` in its pixels.
        """
        found = [b for b in self._crop(frame, box.center, box.w) if b.matches(box)]
        return max(found, key=lambda b: b.w) if found else None

    def _crop(self, frame: np.ndarray, center, width: float, windows: float | None = None) -> list[FaceBox]:
        """Faces found in the crop of :meth:`_crop_region` (only the crop is converted to gray).

        Convention: ``frame`` BGR or gray ``uint8``; boxes in its pixels.
        """
        region = self._crop_region(frame.shape, center, width, windows)
        if region is None:
            return []
        x0, y0, x1, y1, factor = region
        found = self._run(np.ascontiguousarray(_gray(frame[y0:y1, x0:x1])), factor)
        return [self._box(b + [x0, y0, 0, 0, 0]) for b in found]

    def _crop_region(self, shape, center, width: float, windows: float | None = None):
        """``(x0, y0, x1, y1, factor)``: the crop ``[y0:y1, x0:x1]`` of ``CONFIRM_CROP`` widths around
        ``center`` in a frame of ``shape``, and the factor that makes ``width`` ``windows`` detector
        windows (default the detector's ``confirm_windows``); ``None`` when under 4 pixels of it
        lie on the frame.
        """
        half = 0.5 * CONFIRM_CROP * width
        h, w = shape[:2]
        x0, y0 = int(max(0, center[0] - half)), int(max(0, center[1] - half))
        x1, y1 = int(min(w, center[0] + half + 1)), int(min(h, center[1] + half + 1))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        return x0, y0, x1, y1, (windows or self._detect.confirm_windows) * self._detect.window / max(width, 1.0)

    def _box(self, b) -> FaceBox:
        """Convention: ``b`` ``(x, y, w, h, view)``."""
        return FaceBox(float(b[0]), float(b[1]), float(b[2]), float(b[3]), self.method, int(b[4]))


def _unique(boxes: list[FaceBox]) -> list[FaceBox]:
    out: list[FaceBox] = []
    for b in sorted(boxes, key=lambda b: -b.w):
        if not any(b.matches(k) for k in out):
            out.append(b)
    return out


_DEFAULT: FaceFinder | None = None


def default_finder() -> FaceFinder:
    """The process's :class:`FaceFinder` with the best detector installed (made once)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = FaceFinder()
    return _DEFAULT
