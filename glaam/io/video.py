"""Video input: a file OpenCV can decode, or a folder of images, streamed.

Convention:
    Iterating a :class:`VideoSource` yields ``(index, timestamp, frame)``:
    ``index`` 0-based frame number; ``timestamp`` seconds from the start,
    ``index / fps`` (a constant-rate timeline, also for variable-rate
    files); ``frame`` BGR ``uint8`` ``(H, W, 3)`` (gray sources converted to
    three channels, alpha dropped), OpenCV's order.  ``frame_size`` is
    ``(width, height)`` in pixels.  ``last_decode_ms`` is the time the frame
    just yielded took to read and decode, in milliseconds.

    ``fps``: the container's rate, or ``DEFAULT_FPS`` (25) when it reports
    none; image folders have no rate and use 25 unless ``fps`` is given
    (``--fps``).  ``n_frames``: for folders the exact image count; for files
    the container's frame count, which is an *estimate* (taken from the
    header or duration x rate; MPEG program streams and cut files may be off
    by a few frames), ``None`` when unknown.  ``n_frames_exact`` says which.

    Frames are decoded one at a time; nothing keeps more than the current
    frame, so any length of video streams in constant memory, unless
    :meth:`VideoSource.hold` asks to keep a short video's frames for the
    passes after the next (they are then read-only arrays).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import time
from pathlib import Path

# FFmpeg prints demuxer complaints ("moov atom not found") on stderr for every
# bad file; glaam reports its own one-line error instead.  Read by OpenCV when
# the FFmpeg backend is first used; a value set by the user wins.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glaam.errors import GlaamError, OutputError  # noqa: E402
from glaam.io.cvpath import cv_path  # noqa: E402
from glaam.io.suffixes import IMAGE_SUFFIXES  # noqa: E402

DEFAULT_FPS = 25.0


def first_frames(source, max_frames: int | None = None, every: int = 1):
    """``source``'s ``(index, timestamp, frame)`` items, the first ``max_frames`` only (``None``: all).

    ``every``: only the frames whose index is a multiple of it (a
    :class:`VideoSource` decodes the others without converting them).
    """
    items = source.frames(every) if isinstance(source, VideoSource) else \
        (item for item in source if item[0] % every == 0)
    for item in items:
        if max_frames is not None and item[0] >= max_frames:
            return
        yield item


def drawn_ahead(items, size: int):
    """``items`` in order, drawn ``size`` at a time before any of those is yielded.

    What a timing on one core needs around a decoder: the work of drawing an
    item (decoding a frame) all happens between batches, never while the
    consumer works on one.

    >>> list(drawn_ahead(iter(range(5)), 2))
    [0, 1, 2, 3, 4]
    """
    batch = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield from batch
            batch = []
    yield from batch


def natural_key(name: str):
    """Sort key that orders ``frame2`` before ``frame10``.

    >>> sorted(["f10.png", "f2.png", "f1.png"], key=natural_key)
    ['f1.png', 'f2.png', 'f10.png']
    """
    return [(0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.split(r"(\d+)", name) if t]


def _to_bgr(frame: np.ndarray) -> np.ndarray:
    if frame.dtype != np.uint8:  # 16-bit decoders: keep the top byte
        frame = (frame >> 8).astype(np.uint8) if frame.dtype == np.uint16 else frame.astype(np.uint8)
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 1:
        return cv2.cvtColor(frame[..., 0], cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    return frame


@contextlib.contextmanager
def opencv_quiet():
    """Mute OpenCV's own log inside the block: bad files print "[ERROR] ... Failed
    to initialize" and a full disk "[WARN] ... Failed to write frame" per frame;
    glaam reports its own one-line error instead."""
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    previous = log.getLogLevel() if log else None
    if log:
        log.setLogLevel(log.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        if log:
            log.setLogLevel(previous)


def _capture(path: Path) -> "cv2.VideoCapture":
    """``cv2.VideoCapture`` with OpenCV's own log muted while it opens."""
    with opencv_quiet():
        return cv2.VideoCapture(cv_path(path))


def check_written_video(path, frames: int, name=None) -> None:
    """Raise :class:`~glaam.errors.OutputError` unless the video just written to
    ``path`` opens and holds ``frames`` frames.

    OpenCV's writers report no error (a full disk only logs a warning), so a
    video is read back before it is given its final name; ``name`` is that
    final name, for the message (default ``path``).
    """
    cap = _capture(Path(path))
    try:
        opened = cap.isOpened()
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT) if opened else 0
        if opened and count <= 0:  # a container without a frame count: one frame must decode
            count = frames if cap.read()[0] else 0
    finally:
        cap.release()
    if not opened or int(round(count)) < frames:
        why = os.strerror(errno.ENOSPC) if _device_full(Path(path)) else "the writer failed"
        raise OutputError(f"cannot write {name or path}: the video came out unreadable or short "
                          f"({int(round(count)) if opened else 0} of {frames} frames; {why})")


def _device_full(path: Path) -> bool:
    """Whether the file system holding ``path`` has less than 1 MiB left."""
    try:
        st = os.statvfs(path.parent)
    except (OSError, AttributeError):
        return False
    return st.f_bavail * st.f_frsize < 1 << 20


def _looks_like_text(path: Path) -> bool:
    """True for plain text: FFmpeg's tty demuxer would "play" it as a video."""
    with open(path, "rb") as f:
        head = f.read(1024)
    if not head:
        return False
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:  # not just a cut multi-byte character
            return False
        text = head[: exc.start].decode("utf-8")
    return all(c.isprintable() or c in "\t\n\r" for c in text)


class VideoSource:
    """A video file or an image folder, iterated frame by frame (see module docstring)."""

    def __init__(self, path, fps: float | None = None):
        self.path = Path(path)
        self.last_decode_ms = 0.0
        #: frames decoded so far by the current (or last) pass, those skipped by ``every`` included
        self.frames_read = 0
        self._cap = None
        self._closed = False
        self._first = None  # (frame, ms) read while validating, yielded first
        self._hold_bytes: int | None = None  # keep the next pass's frames, up to this many bytes
        self._held: list | None = None  # every frame of the video, read by the later passes
        if self.path.is_dir():
            self._init_folder(fps)
        else:
            self._init_file(fps)

    # -- opening ---------------------------------------------------------
    def _init_folder(self, fps):
        self.is_folder = True
        self._images = sorted(
            (p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
            key=lambda p: natural_key(p.name),
        )
        if not self._images:
            raise GlaamError(f"{self.path}: folder has no images ({', '.join(s[1:] for s in IMAGE_SUFFIXES)})")
        t0 = time.perf_counter()
        first = self._read_image(self._images[0])
        self._first = (first, (time.perf_counter() - t0) * 1e3)
        self.frame_size = (first.shape[1], first.shape[0])
        self.fps = float(fps) if fps else DEFAULT_FPS
        self.n_frames = len(self._images)
        self.n_frames_exact = True
        self._check_sizes()

    def _check_sizes(self) -> None:
        """Refuse a folder of mixed image sizes before any frame is tracked.

        Reads only the image headers, with Pillow when it is installed (it
        comes with the ``demo`` extra); an image whose header Pillow cannot
        read is decoded.  Without Pillow the sizes are checked frame by
        frame as the images are read.
        """
        try:
            from PIL import Image, UnidentifiedImageError
        except ImportError:
            return
        w, h = self.frame_size
        for p in self._images[1:]:
            try:
                with Image.open(p) as im:
                    size = im.size
                    if im.format == "JPEG" and im.getexif().get(0x0112, 1) in (5, 6, 7, 8):
                        size = size[::-1]  # OpenCV applies the EXIF rotation
            except (UnidentifiedImageError, OSError, ValueError):
                image = self._read_image(p)
                size = (image.shape[1], image.shape[0])
            if size != (w, h):
                raise GlaamError(f"{p}: image is {size[0]}x{size[1]}, the folder's first is {w}x{h}")

    def _init_file(self, fps):
        self.is_folder = False
        if not self.path.exists():
            raise GlaamError(f"video not found: {self.path}")
        if not self.path.is_file():
            raise GlaamError(f"{self.path}: not a file or folder")
        if self.path.stat().st_size == 0:
            raise GlaamError(f"{self.path}: empty file, not a video")
        if _looks_like_text(self.path):
            raise GlaamError(f"{self.path}: a text file, not a video")
        cap = _capture(self.path)
        if not cap.isOpened():
            cap.release()
            raise GlaamError(f"{self.path}: cannot open as a video (not a video, corrupt, or an unsupported codec)")
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        t0 = time.perf_counter()
        ok, frame = cap.read()
        ms = (time.perf_counter() - t0) * 1e3
        if not ok or frame is None or frame.size == 0:
            cap.release()
            if count <= 0:
                raise GlaamError(f"{self.path}: video has no frames")
            raise GlaamError(f"{self.path}: cannot decode the first frame (corrupt video?)")
        frame = _to_bgr(frame)
        self._cap, self._first = cap, (frame, ms)
        self._start = frame  # to check that a later pass, seeking back, starts where this one did
        self.frame_size = (frame.shape[1], frame.shape[0])
        rate = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps else (float(rate) if rate and np.isfinite(rate) and rate > 0 else DEFAULT_FPS)
        self.n_frames = int(round(count)) if count and count > 0 else None
        self.n_frames_exact = False

    def _read_image(self, p: Path) -> np.ndarray:
        image = cv2.imread(cv_path(p), cv2.IMREAD_COLOR)
        if image is None:
            raise GlaamError(f"{p}: cannot decode image")
        return _to_bgr(image)

    # -- iteration -------------------------------------------------------
    def __iter__(self):
        return self.frames()

    def frames(self, every: int = 1):
        """``(index, timestamp, frame)`` of every frame whose index is a multiple of ``every``.

        The frames between are decoded but not converted (a video's decoder
        must go through them; an image folder's files are not read), but in
        a pass that holds its frames (:meth:`hold`).
        """
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.frames_read = 0
        if self._held is not None:
            return self._iter_held(every)
        if self._hold_bytes is not None:
            return self._holding(every)
        return self._iter_folder(every) if self.is_folder else self._iter_file(every)

    def hold(self, max_bytes: int) -> None:
        """Keep the frames of the next pass in memory where they come to at most ``max_bytes``:
        the passes after it read them from there, decoding nothing (``last_decode_ms`` 0).

        A pass that holds its frames reads every one of them, those it does not
        yield included, and keeps them once it reached the video's end; one
        left before the end, or past ``max_bytes``, keeps none.  The frames it
        yields within ``max_bytes`` are read-only: every later pass yields the
        same arrays.
        """
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self._hold_bytes = max_bytes

    @property
    def held(self) -> bool:
        """Whether the passes read the video's frames from memory (:meth:`hold`)."""
        return self._held is not None

    def _holding(self, every: int):
        """A pass over every frame that keeps them (:meth:`hold`), yielding every ``every``-th."""
        kept, size, limit = [], 0, self._hold_bytes
        self._hold_bytes = None  # this pass alone
        for index, timestamp, frame in (self._iter_folder(1) if self.is_folder else self._iter_file(1)):
            if kept is not None:
                size += frame.nbytes
                if size > limit:
                    kept = None
                else:
                    frame.flags.writeable = False
                    kept.append(frame)
            if index % every == 0:
                yield index, timestamp, frame
        if kept is not None:  # the whole video: the decoder is no longer needed
            self._held = kept
            if self._cap is not None:
                self._cap.release()
                self._cap = None

    def _iter_held(self, every: int):
        """A pass over the held frames, decoding nothing."""
        for index in range(0, len(self._held), every):
            self.frames_read = index + 1
            self.last_decode_ms = 0.0
            yield index, index / self.fps, self._held[index]
        self.frames_read = len(self._held)

    def _take_first(self):
        first, self._first = self._first, None
        return first

    def _iter_folder(self, every: int):
        first = self._take_first()
        for index, p in enumerate(self._images):
            self.frames_read = index + 1
            if index % every:
                continue
            if index == 0 and first is not None:
                frame, ms = first
            else:
                t0 = time.perf_counter()
                frame = self._read_image(p)
                ms = (time.perf_counter() - t0) * 1e3
                if (frame.shape[1], frame.shape[0]) != self.frame_size:
                    w, h = self.frame_size
                    raise GlaamError(
                        f"{p}: image is {frame.shape[1]}x{frame.shape[0]}, the folder's first is {w}x{h}"
                    )
            self.last_decode_ms = ms
            yield index, index / self.fps, frame

    def _rewound(self, cap):
        """``cap`` seeked back to the first frame, and that frame with its decode time; or
        ``(None, None)`` where the seek does not land on the frame the first pass began with."""
        t0 = time.perf_counter()
        if cap is not None and cap.set(cv2.CAP_PROP_POS_FRAMES, 0):
            ok, frame = cap.read()
            if ok and frame is not None:
                frame = _to_bgr(frame)
                if frame.shape == self._start.shape and np.array_equal(frame, self._start):
                    return cap, (frame, (time.perf_counter() - t0) * 1e3)
        if cap is not None:
            cap.release()
        return None, None

    def _iter_file(self, every: int):
        cap, self._cap = self._cap, None
        first = self._take_first()
        if first is None:
            # a second pass: the open decoder seeked back to the start (starting a decoder
            # again can take seconds: an HEVC file's first frame), else the file opened again
            cap, first = self._rewound(cap)
            if cap is None:
                cap = _capture(self.path)
                if not cap.isOpened():
                    raise GlaamError(f"{self.path}: cannot reopen video")
        try:
            index = 0
            while True:
                if first is not None:
                    frame, ms = first
                    first = None
                elif index % every:
                    if not cap.grab():  # decoded, not converted
                        break
                    index += 1
                    self.frames_read = index
                    continue
                else:
                    t0 = time.perf_counter()
                    ok, frame = cap.read()
                    ms = (time.perf_counter() - t0) * 1e3
                    if not ok or frame is None:
                        break
                    frame = _to_bgr(frame)
                self.last_decode_ms = ms
                self.frames_read = index + 1
                yield index, index / self.fps, frame
                index += 1
        finally:
            if self._closed:
                cap.release()
            else:
                self._cap = cap  # kept for the next pass, until the source closes

    # -- lifetime --------------------------------------------------------
    def close(self) -> None:
        self._closed = True
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._first = self._held = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        w, h = self.frame_size
        n = self.n_frames if self.n_frames_exact else f"~{self.n_frames}"
        return f"VideoSource({str(self.path)!r}, {w}x{h}, {self.fps:g} fps, {n} frames)"


def open_video(path, fps: float | None = None) -> VideoSource:
    """Open a video file or an image folder; bad input raises :class:`GlaamError`.

    ``fps`` overrides the frame rate (needed for folders, which have none;
    for files it replaces the container's rate, e.g. when that is wrong).
    """
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise GlaamError(f"frame rate must be positive, got {fps}")
    return VideoSource(path, fps)
