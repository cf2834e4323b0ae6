"""The ``glaam`` command line: a registry of subcommands.

Each subcommand is its own module ``glaam/commands/<name>.py`` with a
function ``add_parser(subparsers)`` that adds its parser and sets
``func=<callable(args) -> int | None>`` as a default. To add one, write the
module and put its name in :data:`COMMANDS`; names whose module does not
exist (yet) are skipped, so the list can run ahead of the code. A module that
exists but fails to import still appears, and reports its import error when
run, so one broken command never takes the others down.

Errors: a :class:`~glaam.errors.GlaamError` escaping a command is printed as
``glaam: error: <message>`` (one line) on stderr with exit status 2, like an
argparse usage error; so is an :class:`OSError` (an output folder that cannot
be made, a full disk), as ``<file>: <reason>``.  SIGINT (Ctrl-C), SIGTERM
and SIGHUP follow :mod:`glaam.io.signals` and exit ``128 + signal number``
(130, 143, 129). Set ``GLAAM_DEBUG=1`` for tracebacks.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.util
import os
import signal
import sys

from glaam._version import __version__
from glaam.errors import GlaamError, os_error_message
from glaam.io import heap, signals

COMMANDS = ["info", "fit", "synth", "train", "track", "batch", "eval", "bench", "animate", "demo"]


def _broken(name: str, exc: BaseException):
    """Stand-in for a command module that exists but cannot be imported."""
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())

    def add_parser(subparsers):
        def run(args):
            raise GlaamError(f"command {name!r} is unavailable: {reason}")

        p = subparsers.add_parser(name, help=f"(unavailable: {reason})")
        p.add_argument("rest", nargs="*", help=argparse.SUPPRESS)
        p.set_defaults(func=run)

    return add_parser


def _command_modules(names=COMMANDS):
    """(name, add_parser) for each command of ``names`` whose module exists."""
    for name in names:
        modname = f"glaam.commands.{name}"
        try:
            if importlib.util.find_spec(modname) is None:
                continue
        except ModuleNotFoundError:  # glaam.commands itself missing (e.g. a stripped install)
            continue
        try:
            yield name, importlib.import_module(modname).add_parser
        except Exception as exc:
            yield name, _broken(name, exc)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or where ``argv`` starts with a command's name, of that one only
    (each command module imports what it runs: ``glaam track`` need not import the synthesiser)."""
    parser = argparse.ArgumentParser(
        prog="glaam",
        description="Real-time facial feature tracking with a CANDIDE-3 active model.",
    )
    parser.add_argument("--version", action="version", version=f"glaam {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    names = argv[:1] if argv and argv[0] in COMMANDS else COMMANDS
    for _name, add_parser in _command_modules(names):
        add_parser(subparsers)
    return parser


def _one_line(message: str) -> str:
    return " | ".join(line.strip() for line in message.splitlines() if line.strip())


def _error(message: str) -> int:
    print(f"glaam: error: {_one_line(message)}", file=sys.stderr)
    return 2


def _names_as_given() -> None:
    """Print file names as the OS gave them: a name that is not valid UTF-8
    (held by Python as surrogate escapes) goes out as its original bytes
    instead of raising UnicodeEncodeError."""
    reconfigure = getattr(sys.stdout, "reconfigure", None)
    if reconfigure is not None and (getattr(sys.stdout, "errors", None) or "strict") == "strict":
        reconfigure(errors="surrogateescape")


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the command, return its status."""
    heap.keep_freed_memory()  # before the first large array
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)  # usage errors: argparse prints and exits 2
    _names_as_given()
    try:
        with signals.stop_signals():
            status = args.func(args)
    except GlaamError as exc:
        if os.environ.get("GLAAM_DEBUG"):
            raise
        return _error(str(exc) or type(exc).__name__)
    except BrokenPipeError:  # the reader went away (`glaam info | head`): stop quietly, as a pipe's writer does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 128 + signal.SIGPIPE
    except OSError as exc:  # an output (or input) the OS refused: bad path, full disk, permissions
        if os.environ.get("GLAAM_DEBUG"):
            raise
        return _error(os_error_message(exc))
    except KeyboardInterrupt as exc:
        by = f" by {signals.signal_name(exc.signum)}" if isinstance(exc, signals.Interrupted) \
            and exc.signum != signal.SIGINT else ""
        print(f"glaam: interrupted{by}", file=sys.stderr)
        return signals.exit_status(exc)
    return int(status or 0)


def run() -> None:
    """The ``glaam`` program: :func:`main`, then exit with its status.

    What the command leaves is frozen out of the garbage collector first: the
    interpreter's exit would walk it all again in its last collections, for
    memory the system takes back anyway.  The outputs are closed by then.
    """
    status = main()
    gc.freeze()
    sys.exit(status)


if __name__ == "__main__":
    run()
