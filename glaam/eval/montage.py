"""A test video with hard cuts, face-free stretches and two faces, its references, and its score.

The shared clips show one face throughout, with no cuts.  A montage joins
pieces of them with hard cuts, puts two clips side by side, and inserts
stretches without a face: pans over scikit-image's pictures that hold none
(``chelsea`` the cat, ``coffee``, ``rocket``), and black, flat gray,
blurred and noise frames.  Every clip frame is scaled into the montage's
canvas, and its reference keypoints (MediaPipe FaceMesh,
``../shared/data/video/reference``) are moved with it, so each montage
frame knows every face on it.

:func:`score` counts, over a track of the montage:

- **false locks**: frames with landmarks farther than ``max_distance``
  inter-ocular distances (mean over the keypoints) from every reference
  face, or on a face-free frame; as a fraction of the frames with landmarks;
- **missed**: frames with a face and no landmarks, as a fraction of those;
- **re-acquisition**: per cut into a stretch with a face, the frames from
  the cut to the first frame with landmarks on a face.

Frames of a clip whose reference found no face are left out of all three.

Convention: frames are OpenCV BGR ``uint8`` ``(H, W, 3)``, the canvas
``size = (W, H)``; points are frame pixels ``(x, y)``, origin top-left;
references ``(F, K, 2)`` per frame (``F`` faces, ``K`` keypoints in
``keypoints.csv`` order); landmarks ``(n, V, 2)`` CANDIDE-3 vertices, NaN
where a frame has none.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import skimage.data

from glaam.errors import GlaamError
from glaam.eval.reference import IOD_KEYPOINTS, Keypoint, load_reference
from glaam.io.atomic import atomic_path
from glaam.io.video import open_video

#: The pictures the pans go over (scikit-image's, none holds a face).
FACE_FREE_PICTURES = ("chelsea", "coffee", "rocket")


@dataclass(frozen=True)
class Clip:
    """``frames`` frames of ``video`` from ``start``, with its reference CSV."""

    video: str | os.PathLike
    reference: str | os.PathLike
    frames: int
    start: int = 0


@dataclass(frozen=True)
class SideBySide:
    """Two clips, each scaled into one half of the canvas (as many frames as the shorter)."""

    left: Clip
    right: Clip


@dataclass(frozen=True)
class Pan:
    """A horizontal pan over one of :data:`FACE_FREE_PICTURES`, scaled to 1.5 canvas heights."""

    picture: str
    frames: int


@dataclass(frozen=True)
class Still:
    """Face-free frames: ``"black"``, ``"gray"`` (flat mid-gray), ``"blur"`` (the ``coffee`` pan
    blurred by a Gaussian of a tenth of the canvas height) or ``"noise"`` (uniform, fixed seed)."""

    kind: str
    frames: int


Segment = Clip | SideBySide | Pan | Still


@dataclass
class MontageTruth:
    """What a montage holds, per frame: ``faces[t]`` ``(F, K, 2)`` (``F = 0``: none);
    ``known[t]`` False where a clip's reference found no face (left out of the score);
    ``segment[t]`` the index of the segment; ``starts`` each segment's first frame."""

    faces: list[np.ndarray] = field(default_factory=list)
    known: list[bool] = field(default_factory=list)
    segment: list[int] = field(default_factory=list)
    starts: list[int] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return len(self.faces)


def _fit(image_size, box) -> np.ndarray:
    """The ``(2, 3)`` affine that scales an image of ``image_size = (w, h)`` into ``box = (x, y, w, h)``, centred."""
    w, h = image_size
    bx, by, bw, bh = box
    s = min(bw / w, bh / h)
    ox, oy = bx + (bw - s * w) / 2, by + (bh - s * h) / 2
    # pixel centres at integers: x' + 0.5 = s (x + 0.5) + ox
    return np.array([[s, 0.0, ox + 0.5 * s - 0.5], [0.0, s, oy + 0.5 * s - 0.5]])


def _clip_frames(clip: Clip, keypoints: list[Keypoint]) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """``(frame, reference points (K, 2) or None)`` for each of the clip's frames."""
    ref = load_reference(clip.reference, keypoints)
    rows = {int(f): i for i, f in enumerate(ref.frames)}
    taken = 0
    with open_video(clip.video) as source:
        for index, _, frame in source:
            if index < clip.start:
                continue
            if taken == clip.frames:
                return
            i = rows.get(index)
            pts = ref.points[i] if i is not None and ref.found[i] and np.isfinite(ref.points[i]).all() else None
            yield frame, pts
            taken += 1
    if taken < clip.frames:
        raise GlaamError(f"{clip.video}: {taken} frames from {clip.start}, the montage asks for {clip.frames}")


def _place(canvas: np.ndarray, frame: np.ndarray, box, pts: np.ndarray | None) -> np.ndarray | None:
    """Draw ``frame`` scaled into ``box`` of ``canvas``; returns ``pts`` moved the same way.

    Convention: ``canvas`` and ``frame`` BGR ``uint8``; ``box`` ``(x, y, w, h)``
    canvas pixels; ``pts`` ``(K, 2)`` frame pixels -> ``(K, 2)`` canvas pixels.
    """
    m = _fit((frame.shape[1], frame.shape[0]), box)
    x, y, w, h = (int(v) for v in box)
    sub = cv2.warpAffine(frame, m - [[0, 0, x], [0, 0, y]], (w, h), flags=cv2.INTER_AREA,
                         borderMode=cv2.BORDER_CONSTANT)
    canvas[y:y + h, x:x + w] = sub
    return None if pts is None else pts @ m[:, :2].T + m[:, 2]


def _picture(name: str, height: int) -> np.ndarray:
    if name not in FACE_FREE_PICTURES:
        raise GlaamError(f"unknown montage picture {name!r}; choose one of {', '.join(FACE_FREE_PICTURES)}")
    img = getattr(skimage.data, name)()
    img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR if img.ndim == 3 else cv2.COLOR_GRAY2BGR)
    s = height / img.shape[0]
    return cv2.resize(img, (round(img.shape[1] * s), height), interpolation=cv2.INTER_AREA)


def _pan(picture: str, n: int, size) -> Iterator[np.ndarray]:
    w, h = size
    img = _picture(picture, int(1.5 * h))
    img = img if img.shape[1] >= w else cv2.resize(img, (w, img.shape[0]))
    for t in range(n):
        f = t / max(n - 1, 1)
        x = round(f * (img.shape[1] - w))
        y = round((1 - f) * (img.shape[0] - h))  # diagonal: the view keeps changing
        yield np.ascontiguousarray(img[y:y + h, x:x + w])


def _still(kind: str, n: int, size) -> Iterator[np.ndarray]:
    w, h = size
    if kind == "black":
        yield from (np.zeros((h, w, 3), np.uint8) for _ in range(n))
    elif kind == "gray":
        yield from (np.full((h, w, 3), 128, np.uint8) for _ in range(n))
    elif kind == "blur":
        sigma = 0.1 * h
        yield from (cv2.GaussianBlur(f, (0, 0), sigma) for f in _pan("coffee", n, size))
    elif kind == "noise":
        rng = np.random.default_rng(7)
        yield from (rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n))
    else:
        raise GlaamError(f"unknown still {kind!r}; choose black, gray, blur or noise")


def montage_frames(segments: list[Segment], keypoints: list[Keypoint], size=(640, 360),
                   truth: MontageTruth | None = None) -> Iterator[np.ndarray]:
    """The montage's frames, one by one; ``truth`` (when given) is filled as they are made.

    Parameters
    ----------
    segments
        The pieces, in order; each starts with a hard cut.
    keypoints
        The reference keypoints (``keypoints.csv``), for the references' columns.
    size
        The canvas ``(W, H)``.
    truth
        A :class:`MontageTruth` to append each frame's faces to.

    Yields
    ------
    numpy.ndarray
        BGR ``uint8`` ``(H, W, 3)`` frames.
    """
    w, h = size
    truth = truth if truth is not None else MontageTruth()
    empty = np.zeros((0, len(keypoints), 2))
    for k, seg in enumerate(segments):
        truth.starts.append(truth.n_frames)
        if isinstance(seg, (Clip, SideBySide)):
            clips = [seg] if isinstance(seg, Clip) else [seg.left, seg.right]
            boxes = [(0, 0, w, h)] if isinstance(seg, Clip) else [(0, 0, w // 2, h), (w // 2, 0, w - w // 2, h)]
            for items in zip(*(_clip_frames(c, keypoints) for c in clips)):
                canvas = np.zeros((h, w, 3), np.uint8)
                moved = [_place(canvas, f, b, p) for (f, p), b in zip(items, boxes)]
                truth.faces.append(np.array([p for p in moved if p is not None]).reshape(-1, len(keypoints), 2))
                truth.known.append(all(p is not None for p in moved))
                truth.segment.append(k)
                yield canvas
            continue
        frames = _pan(seg.picture, seg.frames, size) if isinstance(seg, Pan) else _still(seg.kind, seg.frames, size)
        for f in frames:
            truth.faces.append(empty)
            truth.known.append(True)
            truth.segment.append(k)
            yield f


def write_montage(segments: list[Segment], keypoints: list[Keypoint], path, size=(640, 360),
                  fps: float = 25.0) -> MontageTruth:
    """Write the montage to ``path`` (mp4v, written under a temporary name) and return its truth."""
    truth = MontageTruth()
    with atomic_path(path) as tmp:
        writer = cv2.VideoWriter(os.fspath(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, tuple(size))
        if not writer.isOpened():
            raise GlaamError(f"{path}: cannot open an mp4v video writer")
        try:
            for frame in montage_frames(segments, keypoints, size, truth):
                writer.write(frame)
        finally:
            writer.release()
    return truth


def _distance(landmarks: np.ndarray, faces: np.ndarray, vertices: np.ndarray, iod: np.ndarray) -> float:
    """The smallest over ``faces`` of the mean keypoint distance from ``landmarks``, in that face's IOD.

    Convention: ``landmarks`` ``(V, 2)``, ``faces`` ``(F, K, 2)`` frame pixels;
    ``vertices`` ``(K,)`` the keypoints' vertex indices; ``iod`` ``(F,)`` pixels.
    """
    if not len(faces):
        return float("inf")
    d = np.linalg.norm(landmarks[vertices][None] - faces, axis=-1).mean(axis=1)
    return float(np.min(d / iod))


def score(truth: MontageTruth, landmarks: np.ndarray, keypoints: list[Keypoint],
          max_distance: float = 0.25) -> dict:
    """False locks, missed frames and re-acquisition delays of a track (see the module docstring).

    Convention: ``landmarks`` ``(n, V, 2)`` frame pixels, one row per montage frame.

    Parameters
    ----------
    truth
        The montage's :class:`MontageTruth`.
    landmarks
        ``(n, V, 2)`` the track's vertices per frame, NaN where it reported no face.
    keypoints
        The keypoints of the references, with their CANDIDE-3 vertices.
    max_distance
        Landmarks farther than this from every face (inter-ocular distances) are a false lock.

    Returns
    -------
    dict
        ``frames, with_landmarks, false_locks, false_lock_frac, face_frames, missed,
        missed_frac, reacquire`` (frames per cut into a stretch with a face; ``None``
        when never) and ``max_reacquire``.
    """
    lm = np.asarray(landmarks, float)
    if len(lm) != truth.n_frames:
        raise GlaamError(f"the track has {len(lm)} frames, the montage {truth.n_frames}")
    names = [k.name for k in keypoints]
    vertices = np.array([k.vertex for k in keypoints])
    il, ir = (names.index(n) for n in IOD_KEYPOINTS)
    has = np.isfinite(lm).all(axis=(1, 2))
    on_face = np.zeros(len(lm), bool)
    false = np.zeros(len(lm), bool)
    for t in range(len(lm)):
        if not truth.known[t] or not has[t]:
            continue
        faces = truth.faces[t]
        iod = np.linalg.norm(faces[:, il] - faces[:, ir], axis=-1) if len(faces) else np.zeros(0)
        d = _distance(lm[t], faces, vertices, iod)
        on_face[t] = d <= max_distance
        false[t] = not on_face[t]
    known = np.array(truth.known, bool)
    with_face = known & np.array([len(f) > 0 for f in truth.faces])
    counted = has & known
    reacquire = []
    segment = np.array(truth.segment)
    for k, start in enumerate(truth.starts):
        idx = np.flatnonzero(segment == k)
        if not len(idx) or not with_face[idx].any() or start == 0:
            continue
        hit = np.flatnonzero(on_face[idx])
        reacquire.append(int(hit[0]) if len(hit) else None)
    delays = [d for d in reacquire if d is not None]
    return {
        "frames": int(len(lm)),
        "with_landmarks": int(counted.sum()),
        "false_locks": int(false.sum()),
        "false_lock_frac": float(false.sum() / max(counted.sum(), 1)),
        "face_frames": int(with_face.sum()),
        "missed": int((with_face & ~has).sum()),
        "missed_frac": float((with_face & ~has).sum() / max(with_face.sum(), 1)),
        "reacquire": reacquire,
        "max_reacquire": (max(delays) if len(delays) == len(reacquire) else None) if reacquire else 0,
    }


def _clip(video_dir: Path, name: str, frames: int, start: int = 0) -> Clip:
    """A shared clip by its reference name (``cap12_edit``, ``grid_bbaf2n``, ``expressive_skyreels_2``)."""
    group, _, stem = name.partition("_")
    if group in ("grid", "expressive"):
        matches = sorted((video_dir / group).glob(f"{stem}.*"))
        video = matches[0] if matches else video_dir / group / f"{stem}.mp4"
    else:
        video = video_dir / f"{name}.mp4"
    return Clip(video, video_dir / "reference" / f"{name}.csv", frames, start)


def standard_segments(video_dir) -> list[Segment]:
    """The benchmark's montage of the shared clips (``video_dir``: ``../shared/data/video``), ~43 s at 25 fps.

    Every kind of cut and stretch appears at least twice: clip to clip, clip to
    face-free and back, one face to two and two to one.
    """
    d = Path(video_dir)
    return [
        _clip(d, "cap12_edit", 150), Pan("chelsea", 50), _clip(d, "grid_bbaf2n", 75), Still("black", 25),
        _clip(d, "cap13_edit2", 150, start=100), Still("gray", 25),
        SideBySide(_clip(d, "grid_brbk7n", 75), _clip(d, "grid_lbax4n", 75)), Pan("coffee", 50),
        _clip(d, "expressive_skyreels_2", 100), Still("blur", 40), _clip(d, "cap12_edit", 100, start=600),
        Still("noise", 25), Pan("rocket", 50), _clip(d, "grid_swiz3n", 75),
        SideBySide(_clip(d, "cap13_edit2", 75, start=400), _clip(d, "grid_sbwe5n", 75)),
        _clip(d, "grid_pwij3p", 60),
    ]
