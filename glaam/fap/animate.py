"""The decoder side of MPEG-4 Face Animation: CANDIDE-3 driven by a FAP stream.

``glaam track`` encodes a face as FAPs (:mod:`glaam.fap.encode`); this module plays
them back on the model, so a user sees the tracked expression replayed, and
optionally beside the source video (``glaam animate``).

Convention (deformation, one frame):
    ``shape = neutral + sum_f v_f * FAPU(f) * d_f``, over the FAPs ``f``
    present in the frame's ``{fap: value}``, where ``d_f`` is the dense
    ``(n, 3)`` displacement of the wfm animation unit named ``FAP f ...``
    (found by :func:`glaam.fap.fap_animation_units` from the unit keys
    ``fap<N>_...``) and ``FAPU(f)`` its FAP unit from
    :func:`glaam.fap.fap_units` of the neutral shape (default the standard
    CANDIDE-3 shape).  This is :func:`glaam.fap.fap_deformation`, folded
    into one ``(3n, 68)`` matrix so a frame costs one small matmul.

Convention (FAPs without a CANDIDE unit):
    Ignored: FAP 1 and 2 (viseme and expression, high-level), the eyeball
    FAPs 23-30 (their wfm units carry no FAPU, so a value has no defined
    length), tongue 43-47, ears 65-68, and any FAP the wfm file lacks.
    Head pitch/yaw/roll (48/49/50, 1e-5 rad) are the pose, not a shape.

Convention (pose):
    A fixed frontal placement: the neutral face's bounding box centred in
    the frame, its height :data:`FACE_HEIGHT` of the frame height (or 90 %
    of the width for narrow frames), rotated by the head FAPs as
    ``(rx, ry, rz) = (pitch, yaw, roll)`` about the model origin
    (:func:`glaam.fap.head_angles`, :mod:`glaam.candide.pose`), the same
    senses in which the tracker wrote them.

Convention (a stream of frames, :func:`held_values`):
    A FAP absent from a frame keeps its last value (0 before the first);
    so a frame with an all-zero mask, which ``glaam track`` writes when it
    lost the face, holds the last face -- what MPEG-4 players do.

Convention (images): BGR ``uint8`` ``(H, W, 3)``; ``size = (W, H)``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from glaam.candide.adaptation import load_adaptation
from glaam.candide.model import CandideModel
from glaam.candide.pose import pose_points
from glaam.errors import GlaamError
from glaam.fap.encode import FAPU_NAMES, N_FAPS, fap_animation_units, fap_units, head_angles, read_fap
from glaam.io.atomic import atomic_path
from glaam.io.cvpath import cv_path
from glaam.io.video import check_written_video, open_video, opencv_quiet
from glaam.render import composite
from glaam.render.cpu import Renderer as CpuRenderer
from glaam.render.cpu import rasterise
from glaam.render.gl import Renderer as GlRenderer
from glaam.synth.sequence import DEFAULT_ADAPTATION, load_face_image, texture_vertices

#: Neutral face height as a fraction of the frame height.
FACE_HEIGHT = 0.6
TEXTURES = ("auto", "astronaut", "skin")

# CANDIDE-3 vertex groups (report, Appendix B), each contour in drawing order; left (+x) first.
_INNER_LIP = (88, 81, 87, 82, 89, 84, 40, 83)  # left corner, upper contour, right corner, lower contour
_OUTER_LIP = (31, 79, 33, 7, 66, 80, 64, 86, 8, 85)
_EYE_CONTOURS = ((20, 97, 21, 105, 23, 107, 22, 99), (53, 98, 54, 106, 56, 108, 55, 100))
_IRISES = ((67, 68, 71, 72), (69, 70, 73, 74))
_BROWS = ((15, 16, 17, 18), (48, 49, 50, 51))
_SKIN, _LIP, _IRIS_C, _WHITE, _BROW = (150, 180, 225), (95, 85, 180), (70, 55, 40), (230, 232, 238), (60, 75, 100)
_MOUTH = (35, 25, 60)       # BGR inside an opened mouth
_WIRE = (235, 235, 235)     # BGR wireframe lines, blended at _WIRE_ALPHA
_WIRE_ALPHA = 0.3


# -- FAPs to shapes -------------------------------------------------------------


def fap_matrix(model: CandideModel, units: dict) -> tuple[np.ndarray, tuple[int, ...]]:
    """``(D, faps)``: ``D`` ``(3n, 68)`` model units per FAP value (column
    ``f - 1`` for FAP ``f``), and the FAPs with a nonzero column."""
    n = model.n_vertices
    D = np.zeros((n, 3, N_FAPS))
    for fap, unit in fap_animation_units(model).items():
        if 1 <= fap <= N_FAPS and unit.fapu in FAPU_NAMES:
            D[..., fap - 1] = units[unit.fapu] * unit.dense(n)
    D = D.reshape(3 * n, N_FAPS)
    return D, tuple(int(f) + 1 for f in np.flatnonzero(np.abs(D).max(axis=0) > 0))


def fap_vector(values: dict) -> np.ndarray:
    """``(68,)`` float FAP values from ``{fap: value}`` (absent ones 0).

    Tuples (FAPs 1 and 2) and numbers outside 1..68 are skipped; a
    non-finite value raises :class:`GlaamError`.
    """
    v = np.zeros(N_FAPS)
    for fap, x in values.items():
        if isinstance(x, tuple) or not 1 <= int(fap) <= N_FAPS:
            continue
        x = float(x)
        if not np.isfinite(x):
            raise GlaamError(f"FAP {fap}: value {x} is not a finite number")
        v[int(fap) - 1] = x
    return v


def held_values(frames):
    """Yield ``{fap: value}`` per frame, absent FAPs holding their last value.

    ``frames``: ``(frame_number, values)`` pairs as :func:`glaam.fap.read_fap`
    returns, or plain dicts.
    """
    state: dict = {}
    for item in frames:
        values = item[1] if isinstance(item, tuple) else item
        state.update(values)
        yield dict(state)


def frontal_pose(neutral: np.ndarray, size) -> np.ndarray:
    """``[0, 0, 0, tx, ty, scale]``: the neutral shape centred, :data:`FACE_HEIGHT` tall."""
    W, H = size
    lo, hi = neutral[:, :2].min(axis=0), neutral[:, :2].max(axis=0)
    w, h = hi - lo
    scale = min(FACE_HEIGHT * H / h, 0.9 * W / w)
    mid = (lo + hi) / 2
    return np.array([0.0, 0.0, 0.0, (W - 1) / 2 - scale * mid[0], (H - 1) / 2 + scale * mid[1], scale])


# -- textures -------------------------------------------------------------------


def _vertex_normals(shape: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, each face's oriented away from the centroid
    (CANDIDE's winding is inconsistent)."""
    t = shape[faces]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    out = np.einsum("ij,ij->i", fn, t.mean(axis=1) - shape.mean(axis=0)) < 0
    fn[out] *= -1
    vn = np.zeros_like(shape)
    np.add.at(vn, faces.ravel(), np.repeat(fn, 3, axis=0))
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


def skin_texture(model: CandideModel, width: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic face: ``(BGR image, (n, 2) texture vertices)``.

    The standard shape seen from the front: Gouraud-shaded skin (light from
    the upper left front) with brows, eyes, irises and lips painted at the
    model's feature vertices.  Needs nothing but the wfm file.
    """
    s = model.standard_shape
    faces = np.asarray(model.wireframe.faces, np.int64)
    px = (width - 8) / np.ptp(s[:, 0])
    height = int(np.ceil(np.ptp(s[:, 1]) * px)) + 8
    tv = np.column_stack([4 + (s[:, 0] - s[:, 0].min()) * px, 4 + (s[:, 1].max() - s[:, 1]) * px])
    image = np.empty((height, width, 3), np.uint8)
    image[:] = _SKIN

    def poly(idx, colour, img=image):
        cv2.fillPoly(img, [np.round(tv[list(idx)] * 16).astype(np.int32)], colour, cv2.LINE_AA, 4)

    for brow in _BROWS:
        poly(brow, _BROW)
    for eye, iris in zip(_EYE_CONTOURS, _IRISES):
        inside = np.zeros((height, width), np.uint8)
        poly(eye, 255, inside)
        eyeball = np.empty_like(image)
        eyeball[:] = _WHITE
        centre = tv[list(iris)].mean(axis=0)
        radius = 0.55 * np.ptp(tv[list(iris), 1])
        cv2.circle(eyeball, tuple(np.round(centre * 16).astype(int)), int(round(radius * 16)), _IRIS_C,
                   cv2.FILLED, cv2.LINE_AA, 4)
        cv2.circle(eyeball, tuple(np.round(centre * 16).astype(int)), int(round(radius * 8)), (20, 15, 10),
                   cv2.FILLED, cv2.LINE_AA, 4)
        image = np.where(inside[..., None] > 127, eyeball, image)
    poly(_OUTER_LIP, _LIP)
    line = np.round(tv[list(_INNER_LIP[:5])] * 16).astype(np.int32)
    cv2.polylines(image, [line], False, (60, 50, 120), 2, cv2.LINE_AA, 4)
    pix, tri, bary = rasterise(tv, s[:, 2], faces, (width, height))
    light = np.array([-0.3, 0.4, 1.0]) / np.linalg.norm([-0.3, 0.4, 1.0])
    vshade = 0.5 + 0.5 * np.clip(_vertex_normals(s, faces) @ light, 0, 1)
    shade = np.full(height * width, 0.7)
    shade[pix] = np.einsum("mk,mk->m", bary, vshade[faces[tri]])
    out = image.astype(np.float64) * shade.reshape(height, width, 1)
    return np.clip(out, 0, 255).round().astype(np.uint8), tv


def astronaut_texture(model: CandideModel) -> tuple[np.ndarray, np.ndarray]:
    """The astronaut photo (``skimage.data.astronaut()``, BGR) and its adapted
    model's vertices in it (``glaam/assets/astronaut.adaptation.json``)."""
    if not DEFAULT_ADAPTATION.is_file():
        raise GlaamError(f"astronaut texture: {DEFAULT_ADAPTATION} is missing")
    adaptation = load_adaptation(DEFAULT_ADAPTATION)
    image = cv2.cvtColor(load_face_image("skimage:astronaut"), cv2.COLOR_RGB2BGR)
    return image, texture_vertices(model, adaptation)


def load_texture(kind: str, model: CandideModel) -> tuple[str, np.ndarray, np.ndarray]:
    """``(kind used, BGR image, texture vertices)``; ``"auto"`` is the astronaut
    when scikit-image and the asset are there, else the synthetic skin."""
    if kind not in TEXTURES:
        raise GlaamError(f"unknown texture {kind!r}; choose from {', '.join(TEXTURES)}")
    if kind in ("auto", "astronaut"):
        try:
            return ("astronaut", *astronaut_texture(model))
        except GlaamError:
            if kind == "astronaut":
                raise
    return ("skin", *skin_texture(model))


# -- rendering ------------------------------------------------------------------


class _ShapeInput:
    """Renderer mixin: the second argument of ``draw``/``render`` is the
    ``(n, 3)`` model-unit shape itself, not shape-unit levels."""

    def vertices(self, p, shape=None):
        shape = np.asarray(shape, float)
        if shape.shape != (self.model.n_vertices, 3) or not np.isfinite(shape).all():
            raise GlaamError(f"shape must be finite ({self.model.n_vertices}, 3), got {shape.shape}")
        return pose_points(shape, p)


def shape_renderer(backend: str, model, texture_image, texture_vertices_px, size):
    """A :mod:`glaam.render` renderer of ``backend`` drawing arbitrary shapes."""
    renderers = {"cpu": CpuRenderer, "gl": GlRenderer}
    if backend not in renderers:
        raise GlaamError(f"unknown render backend {backend!r}; choose from cpu, gl")
    Renderer = renderers[backend]
    cls = type(f"Shape{Renderer.__name__}", (_ShapeInput, Renderer), {})
    return cls(model, texture_image, texture_vertices_px, size)


def _background(size) -> np.ndarray:
    """A dark blue-grey vertical gradient, ``(H, W, 3)`` BGR."""
    W, H = size
    ramp = np.linspace(1.0, 0.45, H)[:, None, None]
    return np.broadcast_to(np.uint8(np.float64([70, 58, 50]) * ramp), (H, W, 3)).copy()


class FapAnimator:
    """Renders CANDIDE-3 driven by FAPs (see the module docstring).

    ``size`` ``(W, H)`` of the frames; ``backend`` ``"cpu"`` or ``"gl"``;
    ``texture`` one of :data:`TEXTURES`; ``neutral`` ``(n, 3)`` the face the
    FAPs are relative to (and their FAPUs), default the standard shape;
    ``wireframe`` draws the edges lightly over the face.  Use ``with`` or
    :meth:`close` to free GL objects.
    """

    def __init__(self, model: CandideModel, size=(480, 480), backend: str = "cpu", texture: str = "auto",
                 neutral=None, wireframe: bool = True):

        self.model = model
        self.neutral = model.standard_shape if neutral is None else np.asarray(neutral, float)
        self.units = fap_units(model, self.neutral)
        self.matrix, self.faps = fap_matrix(model, self.units)
        self.size = (int(size[0]), int(size[1]))
        self.base_pose = frontal_pose(self.neutral, self.size)
        self.texture, image, tv = load_texture(texture, model)
        self.renderer = shape_renderer(backend, model, image, tv, self.size)
        self.backend = backend
        self.background = _background(self.size)
        self.edges = model.edges if wireframe else None

    def frame_shape(self, faps: dict) -> np.ndarray:
        """``(n, 3)`` model units: the neutral shape deformed by ``faps``."""
        return self.neutral + (self.matrix @ fap_vector(faps)).reshape(-1, 3)

    def pose(self, faps: dict) -> np.ndarray:
        """``[rx, ry, rz, tx, ty, scale]`` (+ zero AU levels) for ``faps``."""
        p = np.zeros(6 + self.model.n_action_units)
        p[:6] = self.base_pose
        p[:3] = head_angles({f: v for f, v in faps.items() if not isinstance(v, tuple)})
        if not np.isfinite(p).all():
            raise GlaamError("head rotation FAPs 48-50 must be finite numbers")
        return p

    def points(self, faps: dict) -> np.ndarray:
        """``(n, 3)`` frame pixels ``(u, v, depth)`` of the animated model."""
        return pose_points(self.frame_shape(faps), self.pose(faps))

    def render(self, faps: dict, label: str | None = None) -> np.ndarray:
        """The frame for ``faps``: BGR ``(H, W, 3)``, optional ``label`` top left."""
        shape, p = self.frame_shape(faps), self.pose(faps)
        fixed = np.round(np.clip(pose_points(shape, p)[:, :2], -1e5, 1e5) * 16).astype(np.int32)  # 4 bits
        bg = self.background.copy()
        cv2.fillPoly(bg, [fixed[list(_INNER_LIP)]], _MOUTH, cv2.LINE_AA, 4)  # CANDIDE's mouth is a hole
        face, mask = self.renderer.draw(p, shape)
        img = composite(face, mask, bg)
        if self.edges is not None:
            lines = img.copy()
            cv2.polylines(lines, fixed[self.edges], False, _WIRE, 1, cv2.LINE_AA, 4)
            img = cv2.addWeighted(lines, _WIRE_ALPHA, img, 1 - _WIRE_ALPHA, 0)
        if label:
            put_label(img, label)
        return img

    def close(self) -> None:
        getattr(self.renderer, "release", lambda: None)()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def put_label(img: np.ndarray, text: str) -> None:
    """Small white text on a black box in the top left corner (in place)."""
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    (tw, th), base = cv2.getTextSize(text, font, size, 1)
    cv2.rectangle(img, (2, 2), (8 + tw, 8 + th + base), (0, 0, 0), cv2.FILLED)
    cv2.putText(img, text, (5, 5 + th), font, size, (235, 235, 235), 1, cv2.LINE_AA)


# -- whole files ------------------------------------------------------------------

#: Output container suffix -> fourcc (OpenCV's FFmpeg writer).
FOURCC = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".mkv": "mp4v", ".avi": "MJPG"}


def side_by_side(video_frame: np.ndarray | None, panel: np.ndarray, width: int) -> np.ndarray:
    """``[video | panel]``: the video frame resized to ``width`` x the panel's
    height (black when ``None``), then the panel, one BGR image."""
    H = panel.shape[0]
    if video_frame is None:
        left = np.zeros((H, width, 3), np.uint8)
    else:
        shrink = video_frame.shape[0] > H
        left = cv2.resize(video_frame, (width, H), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return np.hstack([left, panel])


def beside_width(frame_size, height: int) -> int:
    """The video panel's width at ``height``, keeping the aspect ratio, even."""
    w, h = frame_size
    return max(2, 2 * int(round(w * height / h / 2)))


def _paired(video, n: int):
    """``n`` video frames by index, then ``None`` (black) once the video ends."""
    it = iter(video) if video is not None else iter(())
    for _ in range(n):
        item = next(it, None)
        yield None if item is None else item[2]


def write_animation(fap_path, out, model: CandideModel, size=(480, 480), fps: float | None = None,
                    backend: str = "cpu", texture: str = "auto", beside=None, progress=None) -> dict:
    """Render a FAP file to the video ``out``; returns a summary dict.

    One output frame per FAP frame (values held as :func:`held_values`);
    ``beside``: a video shown to the left, paired by frame index, scaled to
    the panel height; frames past its end are black, frames past the FAP
    file's end are dropped.  ``fps`` defaults to the FAP header's rate.
    ``out`` is written under a temporary name and renamed when complete.
    ``progress``: an optional wrapper for the frame iterator (e.g. ``tqdm``).
    """
    out = Path(out)
    fourcc = FOURCC.get(out.suffix.lower())
    if fourcc is None:
        raise GlaamError(f"--out {out}: unsupported video type; use one of {', '.join(FOURCC)}")
    header, frames = read_fap(fap_path)
    if not frames:
        raise GlaamError(f"{fap_path}: the FAP file has no frames")
    rate = float(fps) if fps else header.fps if header.fps > 0 and np.isfinite(header.fps) else 25.0
    video = open_video(beside) if beside is not None else None
    try:
        W, H = size
        vw = beside_width(video.frame_size, H) if video is not None else 0
        with FapAnimator(model, size, backend, texture) as anim, atomic_path(out) as tmp:
            writer = cv2.VideoWriter(cv_path(tmp), cv2.VideoWriter_fourcc(*fourcc), rate, (vw + W, H))
            if not writer.isOpened():
                raise GlaamError(f"{out}: OpenCV cannot write {fourcc!r} video")
            used = 0
            try:
                rows = zip(frames, held_values(frames), _paired(video, len(frames)))
                for (number, raw), values, vframe in (progress(rows) if progress else rows):
                    img = anim.render(values, f"FAP frame {number}" + ("" if raw else " (held)"))
                    if video is not None:
                        used += vframe is not None
                        img = side_by_side(vframe, img, vw)
                    with opencv_quiet():
                        writer.write(img)
            finally:
                with opencv_quiet():
                    writer.release()
            check_written_video(tmp, len(frames), out)  # OpenCV reports no write errors (a full disk)
    finally:
        if video is not None:
            video.close()
    return {"frames": len(frames), "header_frames": header.n_frames, "size": (vw + W, H), "fps": rate,
            "backend": backend, "texture": anim.texture, "video_frames": used if video is not None else None}
