"""A skin-colour model in a chromaticity plane: the colour half of the face detector.

The model is a two-class Gaussian classifier on two chromaticity
coordinates: one Gaussian for skin pixels, one for background pixels, and
``P(skin | colour)`` from Bayes' rule with a prior.  Evaluating it is one
table look-up per pixel: the classifier is tabulated once, at load time,
over the 256 x 256 quantised chromaticity plane.

Chromaticity spaces (``space``):
    ``"crcb"``: OpenCV's ``YCrCb`` (BT.601, 8-bit, offset 128) chroma
    ``(Cr, Cb)``, the byte values.  Not intensity invariant (chroma scales
    with brightness), but measured the better separator on 300-W (below).
    ``"rg"``: normalised ``r = R / (R+G+B)``, ``g = G / (R+G+B)``,
    quantised to bytes as ``round(255 r)``, ``round(255 g)``; invariant to
    the intensity of white light.

Measured by ``benchmarks/train_skin.py`` (trained on the AFW and
HELEN-train photos of 300-W, tested on the held-out HELEN-test photos;
skin = cheeks and nose inside the jaw line without eyes and mouth,
background = outside an enlarged face box; gray photos, dark and clipped
pixels left out), pixel ROC AUC held-out / on 118 video frames of other
cameras (cap12, cap13, GRID; skin from the reference keypoints):

    ================================  ===============  ===============
    model                             CrCb             rg
    ================================  ===============  ===============
    skin / background Gaussian ratio  0.861 / 0.954    0.836 / 0.871
    skin Gaussian alone               0.830 / 0.907    0.816 / 0.765
    64 x 64 histogram ratio           0.852 / 0.982    0.841 / 0.967
    ================================  ===============  ===============

CrCb beats rg everywhere; the Gaussian ratio is best on held-out 300-W,
and ten numbers.  The histogram ratio separates the video pixels better,
but swapped into the detector it found no more faces (300-W test 56-57 %
either way, video 100 % / 91-100 %), so the default
(``assets/skin_model.json``) is the CrCb Gaussian ratio.

Convention:
    Images ``uint8`` BGR ``(H, W, 3)`` (OpenCV order), pixel ``(row, col)``.
    Chromaticity samples ``float64`` ``(n, 2)`` in byte units (0..255).
    :meth:`SkinModel.likelihood_map` returns ``float32`` ``(H, W)``
    ``P(skin | colour)`` in ``[0, 1]``; pixels darker than ``min_luma``
    (luma ``Y`` 0..255), or with a channel at 255 (clipped), are 0: their
    chromaticity is noise.  Masks ``bool``/``uint8`` ``(H, W)``, nonzero =
    member.  Landmarks ``(68, 2)`` 0-based image pixels ``(x, y)``
    (:mod:`glaam.adapt.landmarks`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from glaam.errors import GlaamError
from glaam.io.atomic import atomic_write_text
from glaam.io.paths import package_file

SPACES = ("crcb", "rg")
FORMAT = "glaam-skin-model"
VERSION = 1
#: The shipped default model, trained by ``benchmarks/train_skin.py``.
DEFAULT_MODEL_PATH = package_file("assets", "skin_model.json")


def chroma_bytes(image_bgr: np.ndarray, space: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two chromaticity byte planes and the luma of a BGR image.

    Returns ``(c0, c1, luma)``, each ``uint8`` ``(H, W)``: ``(Cr, Cb, Y)``
    for ``"crcb"``, ``(r, g, Y)`` for ``"rg"`` (``Y`` the BT.601 luma).
    """
    img = _check_bgr(image_bgr)
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    if space == "crcb":
        return ycc[..., 1], ycc[..., 2], ycc[..., 0]
    if space == "rg":
        f = img.astype(np.float32)
        inv = 255.0 / np.maximum(f.sum(axis=2), 1.0)
        r = np.rint(f[..., 2] * inv).astype(np.uint8)
        g = np.rint(f[..., 1] * inv).astype(np.uint8)
        return r, g, ycc[..., 0]
    raise GlaamError(f"unknown chromaticity space {space!r}; choose one of {', '.join(SPACES)}")


def _check_bgr(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise GlaamError(f"expected a uint8 BGR image (H, W, 3), got {img.dtype} {img.shape}")
    return img[..., :3] if img.shape[2] == 4 else img


def _usable(image_bgr: np.ndarray, luma: np.ndarray, min_luma: float) -> np.ndarray:
    """Pixels whose chromaticity means something: bright enough, not clipped (bool ``(H, W)``)."""
    b, g, r = cv2.split(np.ascontiguousarray(image_bgr[..., :3]))
    top = cv2.max(cv2.max(b, g), r)
    bad = cv2.bitwise_or(cv2.compare(luma, float(min_luma), cv2.CMP_LT), cv2.compare(top, 255, cv2.CMP_EQ))
    return bad == 0


@dataclass(frozen=True)
class Gaussian2:
    """A 2-D Gaussian: ``mean`` ``(2,)``, ``cov`` ``(2, 2)``, byte units."""

    mean: np.ndarray
    cov: np.ndarray

    @classmethod
    def of(cls, samples: np.ndarray) -> "Gaussian2":
        s = np.asarray(samples, np.float64)
        return cls(s.mean(axis=0), np.cov(s.T) + 1e-3 * np.eye(2))

    def squared_distance(self, x: np.ndarray) -> np.ndarray:
        """The squared Mahalanobis distance of ``x`` ``(..., 2)`` from the mean, ``(...)``."""
        d = np.asarray(x, np.float64) - self.mean
        inv = np.linalg.inv(self.cov)
        dx, dy = d[..., 0], d[..., 1]
        # term by term: einsum's "...i,ij,...j" takes 5 ms over the 65536 entries of a skin
        # model's table, which every process that finds faces builds
        return inv[0, 0] * dx * dx + (inv[0, 1] + inv[1, 0]) * dx * dy + inv[1, 1] * dy * dy

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """``log N(x)`` for ``x`` ``(..., 2)``."""
        return -0.5 * self.squared_distance(x) - 0.5 * np.log(np.linalg.det(self.cov)) - np.log(2 * np.pi)

    def to_json(self) -> dict:
        return {"mean": [round(float(v), 6) for v in self.mean],
                "cov": [[round(float(v), 6) for v in row] for row in self.cov]}


@dataclass(frozen=True, eq=False)
class SkinModel:
    """``P(skin | chromaticity)`` from a skin and (optionally) a background Gaussian.

    Without a background Gaussian the map is the skin Gaussian's own
    ``exp(-d^2 / 2)`` (``d`` the Mahalanobis distance), not a posterior.
    ``prior``: ``P(skin)`` before looking at the colour.  ``info``: free-form
    provenance written to and read from the JSON file.
    """

    space: str
    skin: Gaussian2
    background: Gaussian2 | None = None
    prior: float = 0.5
    min_luma: float = 25.0
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.space not in SPACES:
            raise GlaamError(f"unknown chromaticity space {self.space!r}; choose one of {', '.join(SPACES)}")
        if not 0.0 < self.prior < 1.0:
            raise GlaamError(f"skin prior must lie in (0, 1), got {self.prior}")
        for name, g in (("skin", self.skin), ("background", self.background)):
            if g is None:
                continue
            if np.shape(g.mean) != (2,) or np.shape(g.cov) != (2, 2):
                raise GlaamError(f"{name} Gaussian needs a (2,) mean and a (2, 2) covariance")
            c = np.asarray(g.cov, float)
            if not (np.isfinite(c).all() and np.isfinite(g.mean).all() and np.allclose(c, c.T)
                    and np.linalg.eigvalsh(c).min() > 0):
                raise GlaamError(f"{name} covariance is not finite, symmetric and positive definite: {c.tolist()}")
        object.__setattr__(self, "_lut", self._tabulate())

    # ------------------------------------------------------------ evaluation

    def _tabulate(self) -> np.ndarray:
        """``(256, 256)`` float32 table over the quantised chromaticity plane."""
        grid = np.stack(np.meshgrid(np.arange(256.0), np.arange(256.0), indexing="ij"), axis=-1)
        if self.background is None:
            return np.exp(-0.5 * self.skin.squared_distance(grid)).astype(np.float32)
        llr = self.skin.log_density(grid) - self.background.log_density(grid)
        logit = np.clip(llr + np.log(self.prior / (1.0 - self.prior)), -50, 50)
        return (1.0 / (1.0 + np.exp(-logit))).astype(np.float32)

    def probability(self, chroma: np.ndarray) -> np.ndarray:
        """The model at chromaticity samples ``(..., 2)`` (byte units), float32."""
        q = np.clip(np.rint(np.asarray(chroma, float)), 0, 255).astype(np.intp)
        return self._lut[q[..., 0], q[..., 1]]

    def likelihood_map(self, image_bgr: np.ndarray) -> np.ndarray:
        """``P(skin | colour)`` per pixel: ``float32`` ``(H, W)`` in ``[0, 1]``.

        Dark (luma below ``min_luma``) and clipped pixels are 0.  Cost: one
        colour conversion and a table look-up (~0.4 ms at 213 x 160).
        """
        img = _check_bgr(image_bgr)
        c0, c1, y = chroma_bytes(img, self.space)
        idx = cv2.add(cv2.multiply(c0, 256, dtype=cv2.CV_32S), c1, dtype=cv2.CV_32S)
        out = self._lut.ravel().take(idx)
        out[~_usable(img, y, self.min_luma)] = 0.0
        return out

    # ------------------------------------------------------------ learning

    @classmethod
    def fit(cls, images, face_masks, background_masks=None, *, space: str = "crcb",
            max_samples: int = 4000, min_luma: float = 25.0, prior: float = 0.5,
            seed: int = 0, info: dict | None = None) -> "SkinModel":
        """Learn the model from images and masks of their skin pixels.

        ``images``: BGR ``uint8`` arrays; ``face_masks``: one ``(H, W)``
        mask of skin pixels per image; ``background_masks``: one mask of
        non-skin pixels per image (``None``: everything outside the face
        mask dilated by a tenth of the image size; ``False``: fit the skin
        Gaussian only).  At most ``max_samples`` pixels per image and class
        are drawn at random (``seed``), so large photos do not dominate.
        Dark and clipped pixels are left out (see ``min_luma``).
        """
        images = list(images)
        face_masks = list(face_masks)
        if len(images) != len(face_masks) or not images:
            raise GlaamError(f"SkinModel.fit: need one face mask per image, got {len(images)} images "
                             f"and {len(face_masks)} masks")
        use_bg = background_masks is not False
        bg_masks = [None] * len(images) if background_masks in (None, False) else list(background_masks)
        if len(bg_masks) != len(images):
            raise GlaamError("SkinModel.fit: need one background mask per image")
        rng = np.random.default_rng(seed)
        skin, back = [], []
        for img, fm, bm in zip(images, face_masks, bg_masks):
            s, b = sample_pixels(img, fm, bm if use_bg else None, space, max_samples, min_luma, rng,
                                 want_background=use_bg)
            skin.append(s)
            back.append(b)
        skin = np.concatenate(skin)
        if len(skin) < 10:
            raise GlaamError(f"SkinModel.fit: only {len(skin)} usable skin pixels in the masks")
        bg = None
        if use_bg:
            back = np.concatenate(back)
            if len(back) < 10:
                raise GlaamError(f"SkinModel.fit: only {len(back)} usable background pixels")
            bg = Gaussian2.of(back)
        meta = dict(info or {})
        meta.setdefault("n_skin_samples", int(len(skin)))
        meta.setdefault("n_background_samples", int(len(back)) if use_bg else 0)
        return cls(space, Gaussian2.of(skin), bg, prior, min_luma, meta)

    # ------------------------------------------------------------ files

    def to_json(self) -> dict:
        return {
            "format": FORMAT, "version": VERSION, "space": self.space,
            "skin": self.skin.to_json(),
            "background": self.background.to_json() if self.background is not None else None,
            "prior": self.prior, "min_luma": self.min_luma, "info": self.info,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as JSON (atomically)."""
        atomic_write_text(path, json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def from_json(cls, d, source: str = "<json>") -> "SkinModel":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise GlaamError(f"{source}: not a glaam skin model (needs \"format\": \"{FORMAT}\")")
        if d.get("version") != VERSION:
            raise GlaamError(f"{source}: skin model version {d.get('version')!r}, this glaam reads {VERSION}")

        def gauss(key, required):
            g = d.get(key)
            if g is None and not required:
                return None
            try:
                mean = np.asarray(g["mean"], dtype=np.float64)
                cov = np.asarray(g["cov"], dtype=np.float64)
            except (TypeError, KeyError, ValueError):
                raise GlaamError(f"{source}: '{key}' needs a numeric 'mean' [2] and 'cov' [[2], [2]]") from None
            if mean.shape != (2,) or cov.shape != (2, 2):
                raise GlaamError(f"{source}: '{key}' mean/cov have shapes {mean.shape}/{cov.shape}, "
                                 "expected (2,)/(2, 2)")
            return Gaussian2(mean, cov)

        try:
            prior = float(d.get("prior", 0.5))
            min_luma = float(d.get("min_luma", 25.0))
        except (TypeError, ValueError):
            raise GlaamError(f"{source}: 'prior' and 'min_luma' must be numbers") from None
        try:
            return cls(str(d.get("space")), gauss("skin", True), gauss("background", False), prior, min_luma,
                       dict(d.get("info") or {}))
        except GlaamError as exc:
            raise GlaamError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "SkinModel":
        """Read a model file (default: the shipped ``assets/skin_model.json``)."""
        path = Path(path) if path is not None else DEFAULT_MODEL_PATH
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise GlaamError(f"cannot read skin model {path}: {exc.strerror or exc}") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise GlaamError(f"{path}: skin model is not valid JSON ({exc})") from None
        return cls.from_json(d, str(path))


_DEFAULT: SkinModel | None = None


def default_skin_model() -> SkinModel:
    """The shipped model, loaded once per process."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = SkinModel.load(DEFAULT_MODEL_PATH)
    return _DEFAULT


# ---------------------------------------------------------------- training data


def sample_pixels(image_bgr, skin_mask, background_mask, space: str, max_samples: int, min_luma: float,
                  rng: np.random.Generator, want_background: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Random usable chromaticity samples ``(n, 2)`` of the skin and background masks.

    ``background_mask`` ``None``: outside the skin mask dilated by a tenth
    of the image's longer side.
    """
    img = _check_bgr(image_bgr)
    c0, c1, y = chroma_bytes(img, space)
    ok = _usable(img, y, min_luma)
    sm = np.asarray(skin_mask).astype(bool)
    if sm.shape != ok.shape:
        raise GlaamError(f"skin mask shape {sm.shape} does not match the image {ok.shape}")
    if want_background and background_mask is None:
        k = max(3, max(ok.shape) // 10) | 1
        background_mask = cv2.dilate(sm.astype(np.uint8), np.ones((k, k), np.uint8)) == 0
    out = []
    for m in (sm, background_mask if want_background else None):
        if m is None:
            out.append(np.zeros((0, 2)))
            continue
        m = np.asarray(m).astype(bool)
        if m.shape != ok.shape:
            raise GlaamError(f"background mask shape {m.shape} does not match the image {ok.shape}")
        idx = np.flatnonzero(m & ok)
        if len(idx) > max_samples:
            idx = rng.choice(idx, max_samples, replace=False)
        out.append(np.column_stack([c0.ravel()[idx], c1.ravel()[idx]]).astype(np.float64))
    return out[0], out[1]


#: iBUG-68 regions for the skin mask (0-based): jaw contour without its
#: ends, the nose; eyes and mouth are cut out.
_SKIN_HULL = tuple(range(1, 16)) + tuple(range(27, 36))
_HOLES = (tuple(range(36, 42)), tuple(range(42, 48)), tuple(range(48, 60)))


def landmark_masks(shape_hw, faces68, shrink: float = 0.9, hole_grow: float = 1.4,
                   box_grow: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Skin and background masks of an image from its faces' iBUG-68 landmarks.

    Skin: the convex hull of the lower jaw contour (iBUG 1-15) and the nose
    (27-35), shrunk by ``shrink`` towards its centre (keeps the hull inside
    the face edge), minus the eye and mouth hulls grown by ``hole_grow``.
    Background: outside every face's landmark box enlarged by ``box_grow``
    face sizes to each side and 1.2 above (hair), 1.3 below (neck).
    Returns two ``bool`` ``(H, W)`` masks.
    """
    h, w = int(shape_hw[0]), int(shape_hw[1])
    skin = np.zeros((h, w), np.uint8)
    bg = np.ones((h, w), np.uint8)
    for pts in faces68:
        pts = np.asarray(pts, np.float64)
        hull_pts = pts[list(_SKIN_HULL)]
        c = hull_pts.mean(axis=0)
        hull = cv2.convexHull(np.float32((hull_pts - c) * shrink + c))
        m = np.zeros((h, w), np.uint8)
        cv2.fillConvexPoly(m, np.int32(np.rint(hull.reshape(-1, 2))), 1)
        for hole in _HOLES:
            hp = pts[list(hole)]
            hc = hp.mean(axis=0)
            hh = cv2.convexHull(np.float32((hp - hc) * hole_grow + hc))
            cv2.fillConvexPoly(m, np.int32(np.rint(hh.reshape(-1, 2))), 0)
        skin |= m
        (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
        cx, cy, s = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0)
        cv2.rectangle(bg, (int(cx - s * box_grow), int(cy - 1.2 * s * box_grow)),
                      (int(cx + s * box_grow), int(cy + 1.3 * s * box_grow)), 0, -1)
    return skin.astype(bool), bg.astype(bool)
