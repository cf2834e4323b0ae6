"""The threads glaam's own work may use in this process: ``$GLAAM_THREADS``.

Unset, each part of the work takes what suits it (the trainer up to four threads; the labelling
and the tracker a reader thread beside their own, the labelling a landmark thread too).  ``1``
runs all of it in the calling thread: ``glaam batch`` sets it in its workers where they are as
many as its ``--jobs`` (one per core), whose work then fills the cores without threads of their
own contending for them, and the cores a worker may take where there are fewer
(:func:`glaam.pipeline.batch.worker_threads`).
"""

from __future__ import annotations

import os

from glaam.errors import GlaamError


def thread_budget() -> int | None:
    """``$GLAAM_THREADS`` as a whole number of at least 1, or ``None`` where it is unset or empty.

    Raises :class:`~glaam.errors.GlaamError` (one line) for a value that is not a whole number.
    """
    wanted = os.environ.get("GLAAM_THREADS", "").strip()
    if not wanted:
        return None
    try:
        return max(1, int(wanted))
    except ValueError:
        raise GlaamError(f"GLAAM_THREADS must be a whole number, got {wanted!r}") from None


def one_thread() -> bool:
    """Whether glaam's work runs in the calling thread alone (``$GLAAM_THREADS`` is 1)."""
    return thread_budget() == 1
