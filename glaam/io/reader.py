"""Decoding beside tracking: a video's frames read ahead in a thread of their own.

OpenCV releases the GIL while it decodes, so on two cores the decoder runs
while the tracker works on the frame before: a run approaches the rate of
the slower of the two instead of their sum.  The reader stays a few frames
ahead (``depth``) and no further, so memory stays flat.

Convention: iterating a :class:`ReadAhead` yields ``(index, timestamp,
frame, decode_ms)``: the source's items (:mod:`glaam.io.video`) with the time
that frame took to read and decode, in milliseconds.  With ``prepare``,
``frame`` is ``prepare(frame)``, run in the reader thread too (the consumer's
per-frame work that needs the frame only), and ``decode_ms`` includes it.  An error in the reader
is raised in the consumer where the frame it failed on would have come, after
the frames before it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

from glaam.io.video import first_frames

_END = object()


class ReadAhead:
    """The first ``max_frames`` frames of ``source`` (``None``: all), decoded ``depth`` ahead in a thread.

    ``every``: only every ``every``-th of them (indexes multiples of it), as
    :func:`~glaam.io.video.first_frames` gives them.

    ``prepare(frame)``, when given, also runs in the thread, and its result is
    yielded in the frame's place; an error in it arrives as a decoding error does.

    Use as a context manager (or call :meth:`close`): leaving it early stops
    and joins the thread; the source itself stays open (its owner closes it).

    For example::

        with open_video("clip.mp4") as video, ReadAhead(video) as frames:
            for index, timestamp, frame, decode_ms in frames:
                ...
    """

    def __init__(self, source, max_frames: int | None = None, depth: int = 4,
                 prepare: Callable | None = None, every: int = 1):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._source = source
        self._max_frames = max_frames
        self._every = every
        self._prepare = prepare
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="glaam-reader", daemon=True)
        self._started = False

    def _put(self, item) -> bool:
        """Queue ``item`` unless asked to stop; False when stopped."""
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _read(self) -> None:
        try:
            for index, timestamp, frame in first_frames(self._source, self._max_frames, self._every):
                ms = self._source.last_decode_ms
                if self._prepare is not None:
                    t0 = time.perf_counter()
                    frame = self._prepare(frame)
                    ms += (time.perf_counter() - t0) * 1e3
                if not self._put((index, timestamp, frame, ms)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(exc)
            return
        self._put(_END)

    def __iter__(self):
        if not self._started:
            self._started = True
            self._thread.start()
        while True:
            item = self._queue.get()
            if item is _END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item

    def close(self) -> None:
        """Stop the reader and wait for it (idempotent)."""
        self._stop.set()
        if self._started:
            while self._thread.is_alive():
                try:  # free a reader blocked on a full queue
                    self._queue.get(timeout=0.05)
                except queue.Empty:
                    pass
            self._thread.join()

    @property
    def alive(self) -> bool:
        """Whether the reader thread is still running."""
        return self._thread.is_alive()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False


class InTurn:
    """:class:`ReadAhead`'s items read in the consumer's own thread, each as it is asked for.

    For a process that runs glaam's work in one thread (``$GLAAM_THREADS`` 1:
    :func:`glaam.io.threads.one_thread`, ``glaam batch``'s workers) and for a
    source that holds its frames in memory (nothing to decode).  The same
    arguments and items as :class:`ReadAhead`, but ``prepare`` runs in the
    consumer's thread, so ``decode_ms`` is the decoding alone (0 for held
    frames); an error is raised where its frame would come.
    """

    def __init__(self, source, max_frames: int | None = None, prepare: Callable | None = None, every: int = 1):
        self._source, self._max_frames, self._prepare, self._every = source, max_frames, prepare, every

    def __iter__(self):
        for index, timestamp, frame in first_frames(self._source, self._max_frames, self._every):
            yield index, timestamp, frame if self._prepare is None else self._prepare(frame), \
                self._source.last_decode_ms

    def close(self) -> None:
        """Nothing to stop (:class:`ReadAhead`'s interface)."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        return False
