"""One policy for the stop signals SIGINT (Ctrl-C), SIGTERM and SIGHUP.

Outside a frame loop a stop signal raises :class:`Interrupted` (a
:class:`KeyboardInterrupt`), so every ``with`` block unwinds and temporary
files are removed, exactly as for Ctrl-C.  Inside :func:`deferred` (a frame
loop and the closing of its outputs) the signal is only recorded: the loop
finishes the frame it is on, stops at its next check, and closes every
output complete; further signals while that happens are ignored, so a
second Ctrl-C cannot cut the closing short.  The command then exits with
``128 + signal number`` (130, 143, 129), as shells report a process a
signal stopped.

The handlers are installed by :func:`stop_signals` (the command line does
it for every command) and only in the main thread, where Python runs signal
handlers; a signal whose disposition is "ignore" (e.g. SIGHUP under
``nohup``) stays ignored.
"""

from __future__ import annotations

import contextlib
import signal
import threading

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived; ``signum`` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(signal_name(self.signum))

    @property
    def exit_status(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP."""
        return 128 + self.signum


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for ``signal.SIGTERM`` (the number as text if unnamed)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def exit_status(exc: BaseException) -> int:
    """The exit status for an interruption: ``128 + signum``, 130 for a plain Ctrl-C."""
    return exc.exit_status if isinstance(exc, Interrupted) else 128 + signal.SIGINT


class _State:
    depth = 0  # open deferred() blocks
    pending: int | None = None  # the first signal recorded while deferring


def _handler(signum, frame):
    if _State.depth:
        if _State.pending is None:
            _State.pending = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_signals():
    """Install the stop-signal policy for the duration of the block.

    A no-op outside the main thread and when already installed; the
    previous handlers come back on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for s in STOP_SIGNALS:
        old = signal.getsignal(s)
        if old is _handler or old is signal.SIG_IGN:
            continue
        previous[s] = old
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)


class StopRequest:
    """What :func:`deferred` yields: has a stop signal arrived?"""

    @property
    def signum(self) -> int | None:
        """The first stop signal recorded, or ``None``."""
        return _State.pending

    def __bool__(self) -> bool:
        return _State.pending is not None

    def take(self) -> int | None:
        """The recorded signal, now handled: leaving the block will not raise it."""
        signum, _State.pending = _State.pending, None
        return signum


class _NoStop(StopRequest):
    signum = None

    def __bool__(self) -> bool:
        return False

    def take(self) -> None:
        return None


@contextlib.contextmanager
def deferred(drop_late: bool = False):
    """Record stop signals instead of raising them; yield a :class:`StopRequest`.

    The block checks the request at points where stopping is safe (after a
    frame).  A signal the block did not :meth:`~StopRequest.take` is raised
    as :class:`Interrupted` when the outermost block exits, unless
    ``drop_late``: a block that takes the request once its work is done
    (a frame loop whose outputs are closed) has nothing left to stop.  A
    ``KeyboardInterrupt`` raised by other means (no handler installed) is
    not deferred.  Outside the main thread, where no signal handler runs,
    the request never fires.
    """
    if threading.current_thread() is not threading.main_thread():
        yield _NoStop()
        return
    with stop_signals():
        if _State.depth == 0:
            _State.pending = None
        _State.depth += 1
        try:
            yield StopRequest()
        finally:
            _State.depth -= 1
            signum = _State.pending if _State.depth == 0 else None
            _State.pending = None if _State.depth == 0 else _State.pending
        if signum is not None and not drop_late:
            raise Interrupted(signum)
