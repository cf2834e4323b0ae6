"""Synthetic test sequences: a face photo re-rendered under known motion.

Why: a tracker can only be measured against truth, and real video has none.
Painting the adapted photo onto the CANDIDE-3 model and rendering it at
known parameters gives frames whose every parameter is known exactly.

Convention:
    Frames are ``uint8`` with the face image's channels, in its channel order
    (RGB for colour images; ``skimage:NAME`` images and files read by
    :func:`load_face_image` are RGB).  The video file stores them as BGR,
    as OpenCV does.  ``p`` per frame as :mod:`glaam.candide.pose`; the
    truth landmarks are ``pose_points(model.shape(p[6:], shape_levels), p)``
    ``[:, :2]`` with the adaptation's shape levels.  Files in the output
    folder (all written to a temporary name, then renamed):

    ``video.avi``            HuffYUV (lossless), else FFV1, PNG or MJPG q100.
    ``truth.csv``            ``frame,rx,ry,rz,tx,ty,scale,au_<key>...``
    ``truth_landmarks.csv``  ``frame,x_0..x_{n-1},y_0..y_{n-1}``
    ``sequence.json``        settings, codec and shape units, for
                             :func:`load_sequence`.
"""

from __future__ import annotations

import functools
import json
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from glaam.candide.adaptation import Adaptation
from glaam.candide.model import CandideModel
from glaam.candide.pose import POSE_KEYS, pose_points
from glaam.errors import BackendUnavailableError, GlaamError
from glaam.gl import get_context
from glaam.io.atomic import atomic_path, atomic_write_text
from glaam.io.cvpath import cv_path
from glaam.io.images import load_image
from glaam.io.paths import package_file
from glaam.io.video import check_written_video, opencv_quiet
from glaam.render import composite, make_renderer, match_channels
from glaam.synth import motion as motion_mod

#: The project's own adaptation of CANDIDE-3 to the astronaut (the default face).
DEFAULT_ADAPTATION = package_file("assets", "astronaut.adaptation.json")

FORMAT = "glaam-synth"
VERSION = 1
#: Face width as a fraction of the frame width (0.28 * 640 = 180 px).
FACE_WIDTH = 0.28
VIDEO, TRUTH, LANDMARKS, META = "video.avi", "truth.csv", "truth_landmarks.csv", "sequence.json"
#: Codecs tried in order; the first whose frames read back bit-exact wins.
#: HuffYUV before FFV1: both lossless, but at 640x480 HuffYUV encodes in
#: ~7 ms and decodes in ~6 ms a frame against FFV1's ~45 and ~30 ms (files
#: ~1.6x larger), and every tracker run decodes the whole video.
CODECS = ("HFYU", "FFV1", "png ", "MJPG")


def load_face_image(spec: str) -> np.ndarray:
    """An RGB ``uint8`` image from a file, or ``skimage:NAME`` (:func:`glaam.io.images.load_image`)."""
    return cv2.cvtColor(load_image(spec), cv2.COLOR_BGR2RGB)


def adaptation_image_spec(adaptation: Adaptation) -> str:
    """The adaptation's image as a :func:`load_face_image` spec."""
    if adaptation.image.startswith("skimage:"):
        return adaptation.image
    return str(adaptation.image_path())


def default_background(size, seed: int = 0, channels: int = 3) -> np.ndarray:
    """A textured, deterministic backdrop: smoothed noise at four scales.

    Not flat, so that a tracker cannot separate face from background by
    contrast alone; mostly luminance texture (grey levels mostly 50-190) with
    a weak tint, so it never looks like saturated skin.  ``(H, W, 3)`` or
    ``(H, W)`` ``uint8``, the same for the same ``(size, seed)``.
    """
    W, H = size
    rng = np.random.default_rng([seed, 4])

    def octaves(c):
        acc = np.zeros((H, W, c), np.float32)
        for cells, weight in zip((4, 8, 16, 32), (1.0, 0.5, 0.25, 0.125)):
            grid = rng.standard_normal((max(cells * H // W, 1) + 2, cells + 2, c)).astype(np.float32)
            acc += weight * cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC).reshape(H, W, c)
        return acc

    out = 120 + 32 * octaves(1)
    if channels == 3:
        out = out + np.float32([-8, 0, 10]) + 10 * octaves(3)
    out = np.clip(out, 0, 255).round().astype(np.uint8)
    return out[..., 0] if channels == 1 else out


def texture_vertices(model: CandideModel, adaptation: Adaptation) -> np.ndarray:
    """``(n, 2)``: the adapted model's vertices in the adaptation's photo."""
    p = adaptation.params(model)
    return pose_points(model.shape(p[6:], adaptation.shape_levels(model)), p)[:, :2]


def resolve_backend(backend: str) -> str:
    """``"auto"`` becomes ``"gl"`` when a GL context can be made, else ``"cpu"``."""
    if backend != "auto":
        return backend

    try:
        get_context()
    except BackendUnavailableError:
        return "cpu"
    return "gl"


def synthesize(model: CandideModel, face_image: np.ndarray, adaptation: Adaptation, n_frames: int = 300,
               size=(640, 480), seed: int = 0, noise: float = 0.0, lighting: bool = False,
               backend: str = "auto", motion: np.ndarray | None = None,
               background: np.ndarray | None = None) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """An iterator of ``(frame, p)``, one per frame; arguments are checked at once.

    ``motion``: ``(n_frames, 6 + k)`` parameters to render instead of
    :func:`glaam.synth.motion.default_motion` (seeded by ``seed``, face
    :data:`FACE_WIDTH` of the frame width).  ``noise``: Gaussian pixel noise,
    standard deviation in grey levels (seeded).  ``lighting``: the gain and
    offset ramp of :func:`glaam.synth.motion.lighting`, applied to the face
    only.  ``background``: defaults to :func:`default_background`.
    ``backend``: ``"gl"``, ``"cpu"`` or ``"auto"`` (GL when a context can be
    made).  Backends differ by well under one grey level on average.
    """
    if n_frames < 1:
        raise GlaamError(f"number of frames must be at least 1, got {n_frames}")
    if noise < 0 or not np.isfinite(noise):
        raise GlaamError(f"noise must be a non-negative number of grey levels, got {noise}")
    W, H = size
    if adaptation.image_size is not None and tuple(adaptation.image_size) != face_image.shape[1::-1]:
        w, h = adaptation.image_size
        raise GlaamError(f"the adaptation was fitted to a {w}x{h} image, the face image is "
                         f"{face_image.shape[1]}x{face_image.shape[0]}")
    shape_levels = adaptation.shape_levels(model)
    if motion is None:
        width = np.ptp(model.person_shape(shape_levels)[:, 0])
        motion = motion_mod.default_motion(n_frames, size, FACE_WIDTH * W / width,
                                           model.action_unit_keys, seed)
    motion = np.asarray(motion, float)
    if motion.shape != (n_frames, 6 + model.n_action_units):
        raise GlaamError(f"motion must be ({n_frames}, {6 + model.n_action_units}), got {motion.shape}")
    if background is None:
        background = default_background(size, seed, 1 if face_image.ndim == 2 else 3)
    if background.shape[:2] != (H, W):
        raise GlaamError(f"background is {background.shape[1]}x{background.shape[0]}, frames are {W}x{H}")
    # Checked eagerly above; rendered lazily below, so a bad argument fails
    # before the caller creates any output.
    return _frames(make_renderer(resolve_backend(backend), model, face_image,
                                 texture_vertices(model, adaptation), size),
                   motion, shape_levels, background, noise, lighting, seed)


def _frames(renderer, motion, shape_levels, background, noise, lighting, seed):
    gain, offset = motion_mod.lighting(len(motion)) if lighting else (None, None)
    rng = np.random.default_rng([seed, 3])
    try:
        for i, p in enumerate(motion):
            face, mask = renderer.draw(p, shape_levels)
            face = match_channels(face, background)
            # OpenCV's saturating, rounding arithmetic: 5-10x faster than NumPy's
            if lighting:
                face = cv2.addWeighted(face, float(gain[i]), face, 0.0, float(offset[i]))
            frame = composite(face, mask, background)
            if noise > 0:
                noisy = rng.standard_normal(frame.shape, dtype=np.float32)
                noisy *= noise
                frame = cv2.add(frame, noisy, dtype=cv2.CV_8U)
            yield frame, p.copy()
    finally:
        getattr(renderer, "release", lambda: None)()


# ---------------------------------------------------------------- video files

def _write_frames(path: Path, frames, fourcc: str, fps: float, size) -> None:
    writer = cv2.VideoWriter(cv_path(path), cv2.VideoWriter_fourcc(*fourcc), fps, tuple(size))
    if not writer.isOpened():
        raise GlaamError(f"OpenCV cannot write {fourcc!r} video to {path}")
    if fourcc == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
    try:
        for frame in frames:
            with opencv_quiet():
                writer.write(to_bgr(frame))
    finally:
        with opencv_quiet():
            writer.release()


def to_bgr(frame: np.ndarray) -> np.ndarray:
    """A frame as OpenCV's 3-channel BGR (gray is replicated)."""
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)


@functools.lru_cache(maxsize=1)
def choose_codec() -> tuple[str, bool]:
    """``(fourcc, lossless)``: the first of :data:`CODECS` this OpenCV writes
    and reads back bit-exact (probed once per process on a random clip)."""
    rng = np.random.default_rng(0)
    clip = [rng.integers(0, 256, (24, 32, 3), np.uint8) for _ in range(3)]
    with tempfile.TemporaryDirectory() as tmp:
        for fourcc in CODECS:
            path = Path(tmp) / f"probe_{fourcc.strip()}.avi"
            try:
                _write_frames(path, clip, fourcc, 25.0, (32, 24))
            except GlaamError:
                continue
            back = list(read_video(path, rgb=True))
            if len(back) == len(clip) and all(np.array_equal(a, b) for a, b in zip(clip, back)):
                return fourcc, True
    return "MJPG", False


def read_video(path, rgb: bool = True) -> Iterator[np.ndarray]:
    """Frames of a video file (RGB by default, else OpenCV's BGR)."""
    cap = cv2.VideoCapture(cv_path(path))
    if not cap.isOpened():
        raise GlaamError(f"cannot open video {path}")
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB) if rgb else frame
    finally:
        cap.release()


# ----------------------------------------------------------------- truth files

def truth_header(model: CandideModel) -> list[str]:
    return ["frame", *POSE_KEYS, *(f"au_{k}" for k in model.action_unit_keys)]


def landmark_header(n_vertices: int) -> list[str]:
    return ["frame", *(f"x_{i}" for i in range(n_vertices)), *(f"y_{i}" for i in range(n_vertices))]


def _row(i: int, values) -> str:
    return ",".join([str(i), *map(repr, np.asarray(values, float).tolist())]) + "\n"


def write_sequence(out_dir, frames: Iterator[tuple[np.ndarray, np.ndarray]], model: CandideModel,
                   shape_levels=None, size=(640, 480), fps: float = motion_mod.FPS,
                   meta: dict | None = None) -> dict:
    """Write the frames of :func:`synthesize` and their truth into ``out_dir``.

    Every file goes to a temporary name first and is renamed only when all
    frames are written, so an interrupted run leaves no partial outputs.
    Returns the ``sequence.json`` contents.
    """
    out_dir = Path(out_dir)
    if size[0] % 2 or size[1] % 2:
        raise GlaamError(f"video size must be even in both directions (OpenCV's writers "
                         f"truncate odd sizes), got {size[0]}x{size[1]}")
    fourcc, lossless = choose_codec()
    shape_levels = np.zeros(model.n_shape_units) if shape_levels is None else np.asarray(shape_levels, float)
    n = 0
    with atomic_path(out_dir / VIDEO) as tv, atomic_path(out_dir / TRUTH) as tt, \
            atomic_path(out_dir / LANDMARKS) as tl, \
            open(tt, "w", encoding="utf-8") as ft, open(tl, "w", encoding="utf-8") as fl:
        ft.write(",".join(truth_header(model)) + "\n")
        fl.write(",".join(landmark_header(model.n_vertices)) + "\n")

        def frames_and_truth():
            nonlocal n
            for frame, p in frames:
                uv = pose_points(model.shape(p[6:], shape_levels), p)[:, :2]
                ft.write(_row(n, p))
                fl.write(_row(n, np.concatenate([uv[:, 0], uv[:, 1]])))
                n += 1
                yield frame

        _write_frames(tv, frames_and_truth(), fourcc, fps, size)
        check_written_video(tv, n, out_dir / VIDEO)  # OpenCV reports no write errors (a full disk)
    info = {"format": FORMAT, "version": VERSION, "frames": n, "fps": fps, "size": list(size),
            "codec": fourcc.strip(), "lossless": lossless,
            "action_units": list(model.action_unit_keys),
            "shape_units": {k: float(v) for k, v in zip(model.shape_unit_keys, shape_levels) if v != 0.0},
            **(meta or {})}
    atomic_write_text(out_dir / META, json.dumps(info, indent=2) + "\n")
    return info


@dataclass
class SyntheticSequence:
    """Truth of a sequence written by :func:`write_sequence`.

    ``params`` ``(n, 6 + k)`` as :mod:`glaam.candide.pose`; ``landmarks``
    ``(n, n_vertices, 2)`` frame pixels; ``keys`` the truth.csv column names
    after ``frame``; ``meta`` the sequence.json contents.
    """

    directory: Path
    frames: np.ndarray
    params: np.ndarray
    keys: list[str]
    landmarks: np.ndarray
    meta: dict

    @property
    def video_path(self) -> Path:
        return self.directory / VIDEO

    def read_frames(self, rgb: bool = True) -> Iterator[np.ndarray]:
        return read_video(self.video_path, rgb=rgb)


def _read_csv(path: Path, header: list[str] | None = None) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, encoding="utf-8") as f:
            columns = f.readline().strip().split(",")
            data = np.loadtxt(f, delimiter=",", ndmin=2)
    except OSError as exc:
        raise GlaamError(f"cannot read {path}: {exc.strerror}") from None
    except ValueError as exc:
        raise GlaamError(f"{path}: malformed CSV ({exc})") from None
    if columns[0] != "frame" or (header is not None and columns != header) or \
            (len(data) and data.shape[1] != len(columns)):
        raise GlaamError(f"{path}: unexpected columns {columns[:4]}...")
    return columns, data.reshape(-1, len(columns))


def load_sequence(directory) -> SyntheticSequence:
    """Read the truth of a synthetic sequence folder (the video is left on disk)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise GlaamError(f"not a synthetic sequence folder: {directory}")
    try:
        meta = json.loads((directory / META).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        meta = {}
    columns, truth = _read_csv(directory / TRUTH)
    lm_cols, lm = _read_csv(directory / LANDMARKS)
    n_vertices = (len(lm_cols) - 1) // 2
    if len(lm) != len(truth) or not np.array_equal(lm[:, 0], truth[:, 0]):
        raise GlaamError(f"{directory}: {TRUTH} and {LANDMARKS} disagree on the frames")
    landmarks = np.stack([lm[:, 1:1 + n_vertices], lm[:, 1 + n_vertices:]], axis=-1)
    return SyntheticSequence(directory, truth[:, 0].astype(int), truth[:, 1:], columns[1:], landmarks, meta)
