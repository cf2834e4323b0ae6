"""The one exception family glaam raises for bad input.

The command line turns any :class:`GlaamError` into a one-line message on
stderr and exit status 2; library callers can catch it the same way.
"""


class GlaamError(Exception):
    """Bad input or a missing resource, explained in one line."""


class WfmFormatError(GlaamError):
    """A CANDIDE wireframe (.wfm) file that does not follow Appendix D.

    Carries the file name and 1-based line number where parsing stopped and
    what was expected there.
    """

    def __init__(self, source: str, line: int, expected: str, found: str | None = None):
        self.source = source
        self.line = line
        self.expected = expected
        self.found = found
        where = f"{source}:{line}" if line > 0 else source
        msg = f"{where}: expected {expected}"
        if found is not None:
            msg += f", found {found!r}"
        super().__init__(msg)


class ModelNotFoundError(GlaamError):
    """No CANDIDE-3 model file at any of the places glaam looks."""


class BackendUnavailableError(GlaamError):
    """A warp backend that cannot run on this machine (e.g. no GL driver)."""


class TooFewFitsError(GlaamError):
    """A video with too few well-converged fits to learn a person model from."""


class OutputError(GlaamError):
    """An output that cannot be written (a bad ``--out``, a full disk), explained in one line."""


def os_error_message(exc: OSError) -> str:
    """One line for an :class:`OSError`: ``"<file>: <reason>"`` (the file where known).

    The command line prints it for any OS error a command lets escape, e.g.
    ``"out/params.csv: No space left on device"``.
    """
    reason = exc.strerror or str(exc) or type(exc).__name__
    names = [n for n in (exc.filename, exc.filename2) if n is not None]
    names = [n.decode(errors="backslashreplace") if isinstance(n, bytes) else str(n) for n in names]
    return f"{' -> '.join(names)}: {reason}" if names else reason
