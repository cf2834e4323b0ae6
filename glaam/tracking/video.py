"""The frame loop: a :class:`~glaam.tracking.tracker.Tracker` over a whole video.

Every caller that tracks a video (``glaam track``, the person-model bootstrap,
Table 1, the benchmarks, the examples) runs :func:`track_video`, and gets a
:class:`TrackResult`.  What to do with each frame besides keeping its result
(write it out, draw it, score it) is an ``on_frame`` callback.

Convention: frames are OpenCV BGR ``uint8`` ``(H, W, 3)``; parameters and
landmarks in frame pixels (:mod:`glaam.candide.pose`, origin top-left);
times in milliseconds unless named ``seconds``.
"""

from __future__ import annotations

import contextlib

import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glaam.errors import GlaamError
from glaam.io import signals
from glaam.io.reader import InTurn, ReadAhead
from glaam.io.threads import one_thread
from glaam.io.signals import signal_name
from glaam.io.video import VideoSource, drawn_ahead, first_frames, open_video
from glaam.tracking.result import FrameResult, TrackInfo
from glaam.tracking.tracker import Tracker

#: ``on_frame(frame_bgr, result)``: called after each frame is tracked, in order.
OnFrame = Callable[[np.ndarray, FrameResult], None]


@dataclass
class TrackResult:
    """A tracked video: every frame's :class:`FrameResult` (when kept) and the run's totals.

    Convention: the array properties have one row per frame tracked, in
    order: ``params`` ``(N, 6 + k)`` and ``landmarks`` ``(N, V, 2)`` in frame
    pixels, ``NaN`` where the frame has no face; ``success`` ``(N,)`` bool;
    ``confidence`` ``(N,)`` in [0, 1] (above 0.5 exactly where ``success``);
    ``errors`` ``(N,)`` ``|r|^2 / D``, ``NaN`` where no face; ``iterations``
    ``(N,)``; ``ms_frame`` ``(N,)`` the tracker's time per frame (decode
    excluded).  They need the frames kept (``keep_frames=True``).
    """

    info: TrackInfo
    frames: list[FrameResult] = field(default_factory=list)
    n_frames: int = 0  # frames tracked (kept or not)
    found: int = 0  # frames with a face
    iterations_total: int = 0
    seconds: float = 0.0  # wall time of the loop, decoding and callbacks included
    #: ``complete``, ``interrupted`` (a stop signal: ``signum``), or ``input ended early at
    #: frame N of M``, as ``timing.json`` records it
    status: str = "complete"
    signum: int | None = None
    out: Path | None = None  # the output folder, when the run wrote one

    @property
    def interrupted(self) -> bool:
        """Stopped by a stop signal (Ctrl-C, SIGTERM, SIGHUP); the frames done are complete."""
        return self.status == "interrupted"

    def _need_frames(self) -> list[FrameResult]:
        if len(self.frames) != self.n_frames:
            raise ValueError("this result did not keep its frames (keep_frames=False)")
        return self.frames

    def _column(self, value, dtype) -> np.ndarray:
        return np.array([value(r) for r in self._need_frames()], dtype)

    @property
    def index(self) -> np.ndarray:
        return self._column(lambda r: r.index, np.int64)

    @property
    def success(self) -> np.ndarray:
        return self._column(lambda r: r.success, bool)

    @property
    def confidence(self) -> np.ndarray:
        return self._column(lambda r: r.confidence, float)

    @property
    def errors(self) -> np.ndarray:
        return self._column(lambda r: r.error if r.success else np.nan, float)

    @property
    def iterations(self) -> np.ndarray:
        return self._column(lambda r: r.iterations, np.int64)

    @property
    def ms_frame(self) -> np.ndarray:
        return self._column(lambda r: r.ms_frame, float)

    @property
    def params(self) -> np.ndarray:
        n = 6 + len(self.info.action_units)
        return np.array([r.params if r.params is not None else np.full(n, np.nan)
                         for r in self._need_frames()], float).reshape(-1, n)

    @property
    def landmarks(self) -> np.ndarray:
        frames = self._need_frames()
        nv = next((len(r.landmarks) for r in frames if r.landmarks is not None), 0)
        return np.array([r.landmarks if r.landmarks is not None else np.full((nv, 2), np.nan)
                         for r in frames], float).reshape(len(frames), nv, 2)

    @property
    def mean_iterations(self) -> float:
        return self.iterations_total / max(self.n_frames, 1)

    def __str__(self) -> str:
        rate = self.n_frames / max(self.seconds, 1e-9)
        return (f"{self.n_frames} frames, face found in {self.found} "
                f"({100 * self.found / max(self.n_frames, 1):.1f}%), {rate:.1f} fps overall, "
                f"mode {self.info.mode}, backend {self.info.backend}; status: {self.status}"
                + (f" by {signal_name(self.signum)}" if self.signum is not None else ""))


class _in_batches(InTurn):
    """The source's first frames decoded and prepared ``size`` at a time in this thread, then yielded.

    Nothing decodes while a yielded frame is tracked (:func:`~glaam.io.video.drawn_ahead`):
    on one core a reader thread beside the tracker takes turns with it, and
    its decoding would fall inside the tracker's timings.  ``decode_ms``
    includes ``prepare``, as :class:`~glaam.io.reader.ReadAhead`'s does.
    """

    def __init__(self, source, max_frames, prepare, size: int):
        super().__init__(source, max_frames, prepare)
        self._size = size

    def _decoded(self):
        for index, timestamp, frame in first_frames(self._source, self._max_frames):
            ms = self._source.last_decode_ms
            t0 = time.perf_counter()
            prepared = self._prepare(frame)
            yield index, timestamp, prepared, ms + (time.perf_counter() - t0) * 1e3

    def __iter__(self):
        return drawn_ahead(self._decoded(), self._size)


def ended_early(frames: int, declared: int | None, exact: bool) -> bool:
    """Whether a video that gave ``frames`` frames ended before its ``declared`` count.

    An exact count (an image folder) must be met; a video file's count is
    an estimate (MPEG program streams may be off by a few frames), so it
    may fall short by 2 frames or 1 %, whichever is more.

    >>> ended_early(1330, 1337, exact=False), ended_early(248, 1337, exact=False)
    (False, True)
    """
    if not declared:
        return False
    slack = 0 if exact else max(2, round(0.01 * declared))
    return frames < declared - slack


def track_info(tracker: Tracker, source: VideoSource) -> TrackInfo:
    """What the run of ``tracker`` over ``source`` is, as the outputs record it."""
    return TrackInfo(video=str(source.path), fps=source.fps, frame_size=source.frame_size,
                     mode=tracker.active.mode, backend=tracker.backend.name,
                     action_units=tuple(tracker.active.action_units))


class _NoBar(contextlib.nullcontext):
    """The progress bar's interface, doing nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix(self, **values) -> None:
        pass


def track_video(tracker: Tracker, video: str | os.PathLike | VideoSource, *, max_frames: int | None = None,
                fps: float | None = None, on_frame: OnFrame | None = None, keep_frames: bool = True,
                read_ahead: bool = True, decode_batch: int | None = None, progress: bool = False,
                desc: str | None = None) -> TrackResult:
    """Track every frame of ``video`` (a path, or an open :class:`~glaam.io.video.VideoSource`).

    Parameters
    ----------
    tracker
        The tracker, from its current state (call ``tracker.reset()`` to start afresh).
    video
        A video file or image folder (opened here, with ``fps`` for a folder's
        rate, and closed at the end), or a source the caller opened and closes.
    max_frames
        Stop after this many frames (``None``: the whole video).
    on_frame
        ``on_frame(frame_bgr, result)`` after each frame.
    keep_frames
        Keep every :class:`FrameResult` in the result (``False``: totals only,
        constant memory for any length of video).
    read_ahead
        Decode in a thread beside the tracker (:class:`~glaam.io.reader.ReadAhead`),
        which also does the tracker's per-frame work that needs the frame
        only (:meth:`~glaam.tracking.tracker.Tracker.preparer`: the shot-cut
        thumbnail and its change from the frame before; its time counts as
        decoding); ``False``, a source that holds its frames in memory
        (:meth:`~glaam.io.video.VideoSource.hold`: nothing to decode), or a
        process whose glaam work runs in one thread (``$GLAAM_THREADS`` 1:
        :func:`glaam.io.threads.one_thread`) reads each frame in turn
        (:class:`~glaam.io.reader.InTurn`).  Either way a gray model's windows convert their
        crops (a crop is less than the frame, and the reader of a large
        video's frames is the slower of the two threads).  The results are
        the same.
    decode_batch
        Decode and prepare (:meth:`~glaam.tracking.tracker.Tracker.preparer`,
        a gray model's frames converted whole)
        this many frames at a time in this thread, then track them, in place
        of ``read_ahead``: no decoding runs while a frame is tracked, so each
        frame's ``ms_frame`` is the tracker's alone on one core too, where a
        reader thread takes turns with the tracker (what a timing pinned to
        one core needs: ``glaam bench``).  Memory: that many frames.  The
        results are the same.
    progress, desc
        A progress bar on stderr, labelled ``desc``.

    Returns
    -------
    TrackResult
        A stop signal (Ctrl-C, SIGTERM, SIGHUP; :mod:`glaam.io.signals`) ends
        the loop after the frame it arrives in, with the status
        ``interrupted``; a video that ends before its declared frame count
        is tracked as far as it goes, with the status ``input ended early
        at frame N of M``.  The frames done are in the result and have been
        passed to ``on_frame``.
    """
    if max_frames is not None and max_frames < 1:
        raise GlaamError("--max-frames must be >= 1")
    if decode_batch is not None and decode_batch < 1:
        raise ValueError(f"decode_batch must be >= 1, got {decode_batch}")
    source = video if isinstance(video, VideoSource) else open_video(video, fps=fps)
    owned = source is not video
    result = TrackResult(track_info(tracker, source))
    total = source.n_frames if max_frames is None else min(max_frames, source.n_frames or max_frames)
    t0 = time.perf_counter()
    if decode_batch is not None:
        frames = _in_batches(source, max_frames, tracker.preparer(), decode_batch)
    elif read_ahead and not source.held and not one_thread():
        frames = ReadAhead(source, max_frames, prepare=tracker.preparer(convert=False))
    else:
        frames = InTurn(source, max_frames, lambda f: tracker.prepare(f, convert=False))
    if progress and sys.stderr.isatty():
        from tqdm import tqdm  # only here: its import is 30 ms of a command's start

        bar = tqdm(total=total, unit="frame", desc=desc or Path(str(source.path)).name, file=sys.stderr)
    else:
        bar = _NoBar()
    try:
        with signals.deferred(drop_late=True) as stop, frames, bar:
            try:
                for index, timestamp, frame, decode_ms in frames:
                    t_frame = time.perf_counter()
                    r = tracker.process(frame, index, timestamp)
                    r.ms_frame = (time.perf_counter() - t_frame) * 1e3
                    r.ms_decode = decode_ms
                    if on_frame is not None:
                        on_frame(frame.bgr, r)
                    if keep_frames:
                        result.frames.append(r)
                    result.n_frames += 1
                    result.found += r.success
                    result.iterations_total += r.iterations
                    bar.update()
                    if index % 10 == 0:
                        bar.set_postfix(found=f"{result.found}/{result.n_frames}", it=r.iterations)
                    if stop:  # a stop signal: this frame is done, the caller closes its outputs with it
                        break
            except KeyboardInterrupt as exc:  # raised, not deferred: no handler here (not the main thread)
                result.signum = getattr(exc, "signum", signal.SIGINT)
            result.signum = stop.take() or result.signum
    finally:
        if owned:
            source.close()
    reached_max = max_frames is not None and result.n_frames >= max_frames
    if result.signum is not None:
        result.status = "interrupted"
    elif not reached_max and source.n_frames and ended_early(result.n_frames, total, source.n_frames_exact):
        result.status = f"input ended early at frame {result.n_frames} of {source.n_frames}"
    result.seconds = time.perf_counter() - t0
    return result
