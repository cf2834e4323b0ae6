"""Find a face in a frame and turn it into an initial CANDIDE-3 pose.

The paper's "colour-based face detector".  The tracker starts from the face
finder (:mod:`glaam.detect.finder`), which uses the skin candidates
(:func:`skin_candidates`) as a prior for faces too small for its
whole-frame pass; :func:`detect_face` is the colour detector alone, with
the cascade's check.  Strategy:

1. Skin blobs: the frame is shrunk by an integer factor (longer side ~160
   pixels, finer when ``min_size`` asks for it, at most 320), and
   :meth:`SkinModel.likelihood_map` gives ``P(skin)``.  It is thresholded
   at several levels (0.75, 0.5, 0.25 and Otsu's on the log-odds: a face's
   absolute skin probability varies a lot with camera and light, while it
   stays above its surroundings), opened and closed, and the largest outer
   contours are candidates.  An elongated blob (face with neck or hair) is
   cut to a face-like length along its principal axis, keeping the piece
   with the most skin.  Each candidate is scored by a logistic model of
   face-likeness features (skin contrast against a surrounding ring,
   elliptic fill, aspect, size, holes, a dark eye band in its upper half,
   mean skin probability), fitted on 300-W (:data:`SCORE_WEIGHTS`).
2. Haar check (when OpenCV has ``CascadeClassifier`` and the frontal-face
   cascade): the three best skin candidates are checked by the cascade in
   a small window around each; the first confirmed gives the cascade's
   box (more precise) with the skin blob's roll.  Failing that, the
   cascade runs on the whole (shrunk) frame; gray frames go straight there.
3. Otherwise the best skin candidate, if its score reaches
   :data:`MIN_SKIN_SCORE`; else None.

Scores: a confirmed skin blob 0.5 + half its skin score; the whole-frame
cascade 0.5; an unconfirmed skin blob its skin score, halved when a cascade
was there to confirm it and did not.  OpenCV 5 dropped ``CascadeClassifier``
from its main module (and the ``haarcascades`` data from its wheels): there
:func:`haar_available` is False, the skin stage works alone and gray
frames give None.  ``$GLAAM_HAAR_CASCADE`` names another cascade file.

Convention:
    ``image_bgr``: ``uint8`` BGR ``(H, W, 3)`` or gray ``(H, W)``.  Boxes
    are image pixels (origin top-left, x right, y down, pixel centres at
    integers, as in :mod:`glaam.candide.pose`).  :class:`FaceDetection`
    ``center`` ``(cx, cy)`` and ``size`` ``(w, h)``: for ``"skin"`` the
    blob's box in the face's own frame, rotated by ``roll`` about the
    centre; for ``"haar"`` the cascade's upright box.  ``box`` is
    ``(cx - w/2, cy - h/2, w, h)``.  ``roll``: radians in the ``rz``
    convention (positive: counter-clockwise as the viewer sees it), the
    skin blob's principal-axis angle as measured (0 for the whole-frame
    cascade); :func:`initial_params` shrinks it (``roll_gain``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from glaam.candide.pose import N_POSE
from glaam.detect.skin import SkinModel, default_skin_model
from glaam.errors import GlaamError
from glaam.warp.window import shrink

#: Skin stage working resolution: longer side, and the fewest pixels a
#: ``min_size`` face may shrink to.
WORK_SIDE = 160
MIN_BLOB_PX = 12
#: ... but never finer than this longer side (speed on large photos).
MAX_WORK_SIDE = 320
#: Probability thresholds tried besides Otsu's.
THRESHOLDS = (0.75, 0.5, 0.25)
#: A skin candidate below this score needs the cascade's confirmation.
MIN_SKIN_SCORE = 0.2
#: Face aspect (height / width of the skin blob) kept when cutting a blob.
MAX_ASPECT = 1.4
#: Plausible blobs: roll (radians) and width (fraction of the frame's shorter side).
MAX_ROLL = 0.6
MAX_WIDTH = 0.7
#: Largest blobs examined per threshold.
MAX_BLOBS = 4
HAAR_FILE = "haarcascade_frontalface_default.xml"
#: The cascade's check of a skin blob runs on a window around it shrunk so
#: that the blob is this many pixels wide.
VERIFY_PX = 32
#: The cascade's whole-frame pass: longer side of the shrunk frame (the
#: cascade's 24-pixel window then finds faces from 15 % of that side).
HAAR_SIDE = 160


@dataclass(frozen=True)
class FaceDetection:
    """A detected face.  See the module docstring for the frame.

    ``score``: 0..1, higher is surer (see the module docstring).
    ``method``: where the box comes from, ``"skin"`` or ``"haar"``.
    ``verified``: a skin blob that the cascade confirmed.
    """

    center: tuple[float, float]
    size: tuple[float, float]
    roll: float
    score: float
    method: str
    verified: bool = False

    @property
    def box(self) -> tuple[float, float, float, float]:
        (cx, cy), (w, h) = self.center, self.size
        return (cx - w / 2, cy - h / 2, w, h)


# ---------------------------------------------------------------- skin blobs


@dataclass
class _Blob:
    cx: float
    cy: float
    w: float
    h: float
    roll: float
    score: float


def _ellipse(m) -> tuple[float, float, float, float, float] | None:
    """Centre, full minor and major axes (4 sigma) and roll of region moments."""
    if m["m00"] <= 0:
        return None
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    a, b, c = m["mu20"] / m["m00"], m["mu11"] / m["m00"], m["mu02"] / m["m00"]
    root = np.sqrt(((a - c) / 2) ** 2 + b * b)
    lam_major, lam_minor = (a + c) / 2 + root, (a + c) / 2 - root
    if lam_minor <= 0:
        return None
    # major axis direction (ex, ey), flipped so that the face's up points up the image
    ex, ey = (b, lam_major - a) if abs(b) > 1e-12 else ((1.0, 0.0) if a >= c else (0.0, 1.0))
    if ey > 0:
        ex, ey = -ex, -ey
    roll = float(np.arctan2(-ex, -ey))
    return cx, cy, 4 * np.sqrt(lam_minor), 4 * np.sqrt(lam_major), roll


def _cut(region: np.ndarray, prob: np.ndarray, cx, cy, w, h, roll):
    """Keep a face-length piece (``MAX_ASPECT * w``) of an elongated region.

    The piece is slid along the principal axis in steps of an eighth of
    its length; the one with the highest summed skin probability wins.
    Returns the region mask of the piece.
    """
    ys, xs = np.nonzero(region)
    t = (xs - cx) * -np.sin(roll) + (ys - cy) * -np.cos(roll)  # along the face's up
    keep = MAX_ASPECT * w
    step = keep / 8
    k = ((t - t.min()) / step).astype(np.intp)
    cum = np.concatenate([[0.0], np.cumsum(np.bincount(k, prob[ys, xs]))])
    n_bins = len(cum) - 1
    if n_bins <= 8:
        return region
    sums = cum[8:] - cum[:-8]  # windows of 8 bins
    lo = int(np.argmax(sums))
    sel = (k >= lo) & (k < lo + 8)
    out = np.zeros_like(region)
    out[ys[sel], xs[sel]] = 1
    return out


def _row_dip(gray: np.ndarray, cx, cy, w, h, roll) -> float:
    """Dark band (eyes, brows) in the upper half of a face box, relative to its luma.

    The box is resampled upright to 12 x 16 pixels; the feature is
    ``(median row - darkest upper-half row) / mean`` of the central columns'
    row means: large for a face, near 0 for a uniform skin patch (arm, wall).
    """
    c, s = np.cos(roll), np.sin(roll)
    # patch (u, v) -> image: centre + u * right + v * down of the face (rolled)
    sx, sy = w / 12.0, h / 16.0
    A = np.array([[c * sx, s * sy, 0.0], [-s * sx, c * sy, 0.0]])
    A[:, 2] = [cx, cy] - A[:, :2] @ [5.5, 7.5]
    patch = cv2.warpAffine(gray, A, (12, 16), flags=cv2.WARP_INVERSE_MAP | cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    rows = patch[:, 3:9].mean(axis=1)
    mean = float(rows.mean()) + 1.0
    srt = np.sort(rows)
    return float((0.5 * (srt[7] + srt[8]) - rows[2:9].min()) / mean)


def _features(prob, raw, region, x0, y0, gray, min_side):
    """Geometry ``(cx, cy, w, h, roll)`` (working pixels) and face-likeness
    features ``(8,)`` of one blob; ``region`` is its mask in its bounding
    box at ``(x0, y0)``, ``raw`` the threshold mask before morphology."""
    h, w = prob.shape
    bh, bw = region.shape
    sub = prob[y0:y0 + bh, x0:x0 + bw]
    e = _ellipse(cv2.moments(region, binaryImage=True))
    if e is None:
        return None
    ecx, ecy, ew, eh, roll = e
    if eh > MAX_ASPECT * ew * 1.05:
        region = _cut(region, sub, ecx, ecy, ew, eh, roll)
        e = _ellipse(cv2.moments(region, binaryImage=True))
        if e is None:
            return None
        ecx, ecy, ew, eh, roll = e
    inside = region > 0
    blob_area = float(np.count_nonzero(inside))
    cx, cy = ecx + x0, ecy + y0
    # skin contrast: the blob against a ring half a face wide around it
    r = 0.5 * ew
    rx0, ry0 = int(max(0, x0 - r)), int(max(0, y0 - r))
    rx1, ry1 = int(min(w, x0 + bw + r)), int(min(h, y0 + bh + r))
    n_ring = (rx1 - rx0) * (ry1 - ry0) - blob_area
    p_in = float(sub[inside].sum())
    ring_mean = (float(prob[ry0:ry1, rx0:rx1].sum()) - p_in) / n_ring if n_ring > 8 else p_in / blob_area
    mean_in = p_in / blob_area
    holes = 1.0 - np.count_nonzero(raw[y0:y0 + bh, x0:x0 + bw][inside]) / blob_area
    phi = np.array([
        1.0,
        (mean_in - ring_mean) / max(mean_in, 1e-6),      # contrast
        min(1.0, blob_area / (np.pi * ew * eh / 4)),     # elliptic fill
        abs(np.log(eh / ew / 1.3)),                      # aspect off a face's
        np.log(ew / min_side),                           # size
        holes,                                           # eyes, mouth inside
        _row_dip(gray, cx, cy, ew, eh, roll),            # eye band
        mean_in,
    ])
    return (cx, cy, ew, eh, roll), phi


#: Logistic weights of the :func:`_features` (bias first): P(face | blob).
#: Fitted by ``benchmarks/detect.py --fit-scorer`` on the skin candidates of
#: the 300-W train photos (1371 candidates, 432 of them faces; the best
#: candidate is a face on 59 % of the photos).
SCORE_WEIGHTS = np.array([-5.789, 2.079, 3.931, -1.612, 1.544, 1.458, 0.775, 4.654])


def _candidates(prob: np.ndarray, gray: np.ndarray, min_px: float, with_features: bool = False) -> list:
    """Face-like skin blobs of a probability map, best first, near-duplicates dropped.

    ``with_features``: ``(blob, features)`` pairs instead, unsorted, all kept.
    """
    h, w = prob.shape
    logit = np.log((prob + 1e-4) / (1.0 - prob + 1e-4))
    q = np.clip((logit + 9.0) * (255.0 / 17.0), 0, 255).astype(np.uint8)
    t_otsu, _ = cv2.threshold(q, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    p_otsu = 1.0 / (1.0 + np.exp(-(t_otsu * 17.0 / 255.0 - 9.0)))
    levels = sorted({float(np.clip(p_otsu, 0.02, 0.9)), *THRESHOLDS}, reverse=True)
    k3 = np.ones((3, 3), np.uint8)
    blobs: list = []
    min_side = min(h, w)
    for level in levels:
        raw = (prob > level).astype(np.uint8)
        mask = cv2.morphologyEx(raw, cv2.MORPH_OPEN, k3)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k3, iterations=2)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        areas = [cv2.contourArea(c) for c in contours]
        for j in np.argsort(areas)[::-1][:MAX_BLOBS]:
            c, area = contours[j], areas[j]
            if area < 0.6 * min_px * min_px:
                break
            if area > 0.7 * h * w:
                continue
            x0, y0, bw, bh = cv2.boundingRect(c)
            region = np.zeros((bh, bw), np.uint8)
            cv2.drawContours(region, [c], -1, 1, -1, offset=(-x0, -y0))
            f = _features(prob, raw, region, x0, y0, gray, min_side)
            if f is None:
                continue
            (cx, cy, ew, eh, roll), phi = f
            if ew < min_px * 0.8 or abs(roll) > MAX_ROLL or ew > MAX_WIDTH * min_side or eh > h:
                continue
            score = float(1.0 / (1.0 + np.exp(-SCORE_WEIGHTS @ phi)))
            b = _Blob(cx, cy, ew, eh, roll, score)
            blobs.append((b, phi) if with_features else b)
    if with_features:
        return blobs
    blobs.sort(key=lambda b: -b.score)
    # drop near-duplicates from the other thresholds
    out: list[_Blob] = []
    for b in blobs:
        if all(np.hypot(b.cx - o.cx, b.cy - o.cy) > 0.3 * o.w or abs(np.log(b.w / o.w)) > 0.3 for o in out):
            out.append(b)
    return out


# ---------------------------------------------------------------- Haar cascade


@lru_cache(maxsize=1)
def _cascade():
    """The frontal-face cascade, or None where this OpenCV cannot run one."""
    if not hasattr(cv2, "CascadeClassifier"):
        return None
    path = os.environ.get("GLAAM_HAAR_CASCADE")
    if not path:
        base = getattr(getattr(cv2, "data", None), "haarcascades", "")
        path = os.path.join(base, HAAR_FILE)
    if not os.path.isfile(path):
        return None
    c = cv2.CascadeClassifier(path)
    return None if c.empty() else c


def haar_available() -> bool:
    """Whether the Haar cascade stages can run (OpenCV 4 with its data)."""
    return _cascade() is not None


def _haar(gray: np.ndarray, min_px: int, max_px: int | None = None) -> np.ndarray:
    """Cascade boxes ``(n, 4)`` ``(x, y, w, h)`` in ``gray``'s pixels."""
    c = _cascade()
    kw = {"minSize": (min_px, min_px)}
    if max_px:
        kw["maxSize"] = (max_px, max_px)
    r = c.detectMultiScale(gray, scaleFactor=1.2, minNeighbors=3, **kw)
    return np.asarray(r, float).reshape(-1, 4)


def _verify(gray: np.ndarray, b: _Blob) -> np.ndarray | None:
    """The cascade box ``(x, y, w, h)`` (``gray``'s pixels) confirming a blob, or None."""
    half = 0.8 * max(b.w, b.h)
    x0, y0 = int(max(0, b.cx - half)), int(max(0, b.cy - half))
    x1, y1 = int(min(gray.shape[1], b.cx + half)), int(min(gray.shape[0], b.cy + half))
    roi = gray[y0:y1, x0:x1]
    f = VERIFY_PX / b.w  # the blob becomes VERIFY_PX wide: the 24-pixel cascade window fits
    small = cv2.resize(roi, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    boxes = _haar(small, 24, int(1.8 * VERIFY_PX))
    if not len(boxes):
        return None
    boxes = boxes / f + [x0, y0, 0, 0]
    centres = boxes[:, :2] + boxes[:, 2:] / 2
    d = np.hypot(centres[:, 0] - b.cx, centres[:, 1] - b.cy)
    ok = (d < 0.6 * b.w) & (boxes[:, 2] > 0.5 * b.w) & (boxes[:, 2] < 2.2 * b.w)
    if not ok.any():
        return None
    return boxes[np.flatnonzero(ok)[np.argmin(d[ok])]]


# ---------------------------------------------------------------- detection


def _is_gray(img: np.ndarray) -> bool:
    """No chroma to speak of (a gray frame stored as BGR, or 2-D)."""
    if img.ndim == 2:
        return True
    s = img[::2, ::2].astype(np.int16)
    return float(np.abs(s[..., 2] - s[..., 1]).mean() + np.abs(s[..., 1] - s[..., 0]).mean()) < 2.0


def _shrink(img: np.ndarray, n: int) -> np.ndarray:
    """Block means by the integer ``n``, as the working window takes them (:func:`glaam.warp.window.shrink`:
    the frame cropped to whole blocks); a frame thinner than ``n`` pixels is area-resized to one
    block row or column.

    Pixel ``(x', y')`` of the result is centred on ``n x' + (n - 1) / 2`` of
    the frame: the mapping :func:`_to_frame` undoes.
    """
    h, w = img.shape[:2]
    if min(h, w) < n:
        return cv2.resize(img, (max(1, w // n), max(1, h // n)), interpolation=cv2.INTER_AREA)
    return shrink(img, n)


def _shrink_factor(long: int, min_size: int) -> int:
    """The skin stage's integer shrink of a frame whose longer side is ``long`` (see the module docstring)."""
    return max(1, int(1.0 / max(WORK_SIDE / long, MIN_BLOB_PX / max(min_size, 1))), -(-long // MAX_WORK_SIDE))


def _to_frame(n, cx, cy, w, h, roll, score, method, verified=False) -> FaceDetection:
    """A detection in frame pixels from one in an image shrunk ``n`` times (``n`` may be fractional)."""
    return FaceDetection((float((cx + 0.5) * n - 0.5), float((cy + 0.5) * n - 0.5)), (float(n * w), float(n * h)),
                         float(roll), float(score), method, verified)


def detect_face(image_bgr: np.ndarray, skin_model: SkinModel | None = None, min_size: int = 40,
                use_haar: bool = True) -> FaceDetection | None:
    """The most face-like region of a frame, or None.

    ``min_size``: the smallest face width (pixels) the skin stage looks
    for, as long as the working image stays within ``MAX_WORK_SIDE``
    pixels (on a large photo the floor is ``MIN_BLOB_PX`` working pixels);
    the cascade's whole-frame pass only finds faces from 15 % of the
    longer side (speed).  ``use_haar=False`` keeps to the skin stage.
    ``skin_model``: default :func:`~glaam.detect.skin.default_skin_model`
    (a person's own model, fitted on frames tracked well, does better).
    Cost at 640 x 480 with one OpenCV thread (``benchmarks/detect.py
    --threads 1``, on this project's 2-core x86 machine): ~5-7 ms for the
    skin stage alone, ~9-11 ms with the cascade's check (p90 12-14 ms);
    the whole-frame cascade pass, when no blob is confirmed, adds ~5-10 ms.
    """
    img = np.asarray(image_bgr)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))):
        raise GlaamError(f"detect_face: expected a uint8 gray or BGR image, got {img.dtype} {img.shape}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    n = _shrink_factor(max(img.shape[:2]), min_size)
    small = _shrink(img, n)
    gray_small = small if small.ndim == 2 else cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    haar = use_haar and haar_available()

    blobs: list[_Blob] = []
    if not _is_gray(small):
        prob = (skin_model or default_skin_model()).likelihood_map(small)
        blobs = _candidates(prob, gray_small, min_size / n)

    if haar:
        for b in blobs[:3]:
            box = _verify(gray_small, b)
            if box is not None:
                x, y, w, h = box
                return _to_frame(n, x + w / 2 - 0.5, y + h / 2 - 0.5, w, h, b.roll, 0.5 + 0.5 * b.score,
                                 "haar", True)
        # whole frame, from the shrunk gray image shrunk again to HAAR_SIDE
        hs, ws = gray_small.shape
        m = max(1.0, max(hs, ws) / HAAR_SIDE)
        g = gray_small if m == 1.0 else cv2.resize(gray_small, (round(ws / m), round(hs / m)),
                                                   interpolation=cv2.INTER_AREA)
        boxes = _haar(g, 24)
        if len(boxes):
            x, y, w, h = boxes[np.argmax(boxes[:, 2])]
            return _to_frame(n * ws / g.shape[1], x + w / 2 - 0.5, y + h / 2 - 0.5, w, h, 0.0, 0.5, "haar")
    if blobs and blobs[0].score >= MIN_SKIN_SCORE:
        b = blobs[0]
        return _to_frame(n, b.cx, b.cy, b.w, b.h, b.roll, 0.5 * b.score if haar else b.score, "skin")
    return None


def skin_candidates(image_bgr: np.ndarray, skin_model: SkinModel | None = None,
                    min_size: int = 40) -> list[FaceDetection]:
    """The skin stage's candidates alone, best first (no cascade; a gray frame gives ``[]``).

    Convention: as :func:`detect_face`; the detections have ``method`` ``"skin"``.
    """
    img = np.asarray(image_bgr)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        return []
    img = img[..., :3]
    n = _shrink_factor(max(img.shape[:2]), min_size)
    small = _shrink(img, n)
    if _is_gray(small):
        return []
    gray_small = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    prob = (skin_model or default_skin_model()).likelihood_map(small)
    return [_to_frame(n, b.cx, b.cy, b.w, b.h, b.roll, b.score, "skin")
            for b in _candidates(prob, gray_small, min_size / n)]


# ---------------------------------------------------------------- to CANDIDE


#: Box -> pose constants per method: ``scale = k * w`` (``w`` the box
#: width), the model origin at ``center + scale * (dx, dy)`` in the face's
#: own rolled frame (model units, y up), and ``rz = roll_gain * roll``.
#: ``k, dx, dy`` were measured by ``benchmarks/detect.py --calibrate`` on
#: the 300-W train photos (AFW + HELEN-train): medians over detections
#: inside an annotated face, the truth CANDIDE-3 fitted to the 68
#: landmarks (:func:`glaam.adapt.fit.fit_landmarks`):
#:   haar (OpenCV 4.14 cascade, 197 faces): k 0.640 (IQR 0.598..0.687),
#:     dy 0.039 (IQR 0.015..0.059);
#:   skin (skin stage alone, 154 faces): k 0.715 (IQR 0.657..0.783),
#:     dy 0.139 (IQR -0.007..0.274).
#:   dlib (:class:`glaam.detect.finder.FaceFinder` with dlib's HOG detector,
#:     500 300-W photos, 412 faces): k 0.724 (IQR 0.679..0.784), dy 0.128
#:     (IQR 0.092..0.173); the finder's Haar boxes (frontal alt2 and profile
#:     cascades) measured k 0.620, dy 0.022 there, within the haar entry's IQR.
#: ``dx`` measured 0.009 / 0.030 (dlib -0.005); set to 0 (the face is symmetric).
#: ``roll_gain``: least squares of the fitted ``rz`` on the blob's axis
#: angle gives 0.19-0.26 on 300-W (in-the-wild skin blobs -- hair, hands,
#: partial faces -- make the axis noisy, and |rz| is mostly < 10 deg there)
#: but ~1 on video frames rolled by +-30 deg, where the axis is accurate.
#: 0.8 costs 300-W < 1 deg of median roll error against its best gain and
#: gives ~3-4 deg on the rolled video (0: 8-15 deg).
CALIBRATION = {
    "skin": {"k": 0.715, "dx": 0.0, "dy": 0.139, "roll_gain": 0.8},
    "haar": {"k": 0.640, "dx": 0.0, "dy": 0.039, "roll_gain": 0.8},
    "dlib": {"k": 0.724, "dx": 0.0, "dy": 0.128, "roll_gain": 0.8},
}


def initial_params(model, detection: FaceDetection) -> np.ndarray:
    """CANDIDE-3 parameters ``(6 + k,)`` that put the model over a detected face.

    Only ``rz, tx, ty, scale`` come from the detection (constants in
    :data:`CALIBRATION`); ``rx = ry = 0`` and the action units are 0
    (neutral face).  ``model``: a
    :class:`~glaam.candide.model.CandideModel` (for the number of action
    units) or that number.
    """
    k = model if isinstance(model, (int, np.integer)) else model.n_action_units
    c = CALIBRATION[detection.method]
    scale = c["k"] * detection.size[0]
    rz = c["roll_gain"] * detection.roll
    cr, sr = np.cos(rz), np.sin(rz)
    dx, dy = c["dx"], c["dy"]
    # model (dx, dy) -> image: u = dx cos - dy sin, v = -(dx sin + dy cos)
    tx = detection.center[0] + scale * (cr * dx - sr * dy)
    ty = detection.center[1] - scale * (sr * dx + cr * dy)
    p = np.zeros(N_POSE + k)
    p[2:6] = rz, tx, ty, scale
    return p
