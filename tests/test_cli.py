"""The ``glaam`` command line: exit statuses and one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from glaam import cli
from glaam.errors import GlaamError


def glaam(*args, **kw):
    return subprocess.run([sys.executable, "-m", "glaam", *args], capture_output=True, text=True,
                          timeout=120, **kw)


def test_info_runs():
    result = glaam("info")
    assert result.returncode == 0, result.stderr
    for word in ("glaam", "numpy", "opencv", "moderngl", "candide", "gl "):
        assert word in result.stdout


def test_unknown_subcommand_exits_2():
    result = glaam("no-such-command")
    assert result.returncode == 2
    assert "invalid choice" in result.stderr


def test_no_subcommand_exits_2():
    assert glaam().returncode == 2


def test_glaam_error_is_one_line_and_exit_2():
    result = glaam("info", "--candide", "/nonexistent/candide3.wfm")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("glaam: error: ") and "/nonexistent/candide3.wfm" in lines[0]
    assert result.stdout == ""


@pytest.fixture
def fake_command(monkeypatch):
    """Register an in-memory command module 'fake' whose func the test sets."""
    import importlib.machinery
    import types

    module = types.ModuleType("glaam.commands.fake")
    module.__spec__ = importlib.machinery.ModuleSpec("glaam.commands.fake", None)  # for find_spec
    module.behaviour = None

    def add_parser(subparsers):
        subparsers.add_parser("fake").set_defaults(func=lambda args: module.behaviour())

    module.add_parser = add_parser
    monkeypatch.setitem(sys.modules, "glaam.commands.fake", module)
    monkeypatch.setattr(cli, "COMMANDS", ["info", "fake", "not-written-yet"])
    return module


def test_multiline_glaam_error_is_printed_on_one_line(fake_command, capsys):
    def fail():
        raise GlaamError("first line\nsecond line")

    fake_command.behaviour = fail
    assert cli.main(["fake"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("glaam: error: first line")


def test_keyboard_interrupt_exits_130(fake_command):
    def interrupt():
        raise KeyboardInterrupt

    fake_command.behaviour = interrupt
    assert cli.main(["fake"]) == 130


def test_command_status_is_returned(fake_command):
    fake_command.behaviour = lambda: 5
    assert cli.main(["fake"]) == 5
    fake_command.behaviour = lambda: None
    assert cli.main(["fake"]) == 0


def test_broken_command_module_reports_instead_of_crashing(fake_command, capsys):
    del fake_command.add_parser  # a module that exists but is broken
    parser = cli.build_parser()  # still builds: 'info' is usable
    assert parser.parse_args(["info"]).command == "info"
    assert cli.main(["fake"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'fake' is unavailable" in err


def test_a_closed_pipe_stops_quietly():
    """`glaam info | head -1`: the reader leaves; glaam stops without an error line (128 + SIGPIPE)."""
    import signal
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "glaam", "info"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # before the interpreter has started: every write meets a closed pipe
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 128 + signal.SIGPIPE and err == ""
