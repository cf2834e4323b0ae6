"""Shared fixtures: the GL context, the ../shared data directory, CANDIDE-3.

Missing optional resources (no GL driver, no ../shared, no model file) skip
the tests that need them, with the reason, instead of failing: the suite must
run on a bare CI machine and on a laptop without the data.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from glaam.errors import BackendUnavailableError, ModelNotFoundError

SHARED_DIR = Path(__file__).resolve().parents[1].parent / "shared"


def skip_or_fail(reason: str):
    """Skip locally; under CI (``CI`` set) the resource must be there, so fail."""
    if os.environ.get("CI"):
        pytest.fail(f"required in CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def gl_ctx():
    """The process's shared moderngl context (skips when none can be made)."""
    from glaam.gl import get_context

    try:
        return get_context()
    except BackendUnavailableError as exc:
        skip_or_fail(str(exc))


@pytest.fixture
def gl(gl_ctx):
    """``gl_ctx``, then a check that the test left no GL error behind.

    ``ctx.error`` reads and clears glGetError, so a failure names the test
    that caused it rather than a later one (moderngl's own suite does this).
    """
    gl_ctx.error  # clear anything a non-checking test left behind
    yield gl_ctx
    assert gl_ctx.error == "GL_NO_ERROR"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` next to the repository: data sets and the CANDIDE-3 model."""
    if not SHARED_DIR.is_dir():
        skip_or_fail("../shared not found (the project's data and CANDIDE-3 model live there)")
    return SHARED_DIR


@pytest.fixture(scope="session")
def candide():
    """The default CANDIDE-3 model (skips when no model file can be found)."""
    import glaam.candide

    try:
        return glaam.candide.load_default_model()
    except ModelNotFoundError as exc:
        skip_or_fail(str(exc))


@pytest.fixture(scope="session")
def small_sequence(tmp_path_factory):
    """``small_sequence(frames)``: a 320x240 astronaut sequence (default motion, CPU renderer)
    of that many frames, synthesised once per length for the whole session."""
    pytest.importorskip("skimage")
    from glaam.cli import main

    made = {}

    def make(frames: int) -> Path:
        if frames not in made:
            out = tmp_path_factory.mktemp(f"seq{frames}")
            assert main(["synth", "--out", str(out), "--frames", str(frames), "--size", "320x240",
                         "--backend", "cpu"]) == 0
            made[frames] = out
        return made[frames]

    return make
