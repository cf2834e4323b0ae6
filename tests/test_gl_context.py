"""The headless GL context: EGL in-process, OSMesa and bad backends in subprocesses.

Subprocesses because the context is cached per process (and moderngl keeps
one default context), so another backend needs a fresh interpreter.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys

import pytest

from glaam.errors import BackendUnavailableError, GlaamError
from glaam.gl import create_context, describe_context, get_context, is_software_renderer

# Makes a context, renders a clear into a framebuffer, prints what it got.
PROBE = """
import json, os
from glaam.gl import get_context, describe_context
ctx = get_context()
fbo = ctx.simple_framebuffer((4, 4))
fbo.use()
fbo.clear(1.0, 0.5, 0.0, 1.0)
pixel = list(fbo.read(components=4)[:4])
print(json.dumps(dict(describe_context(ctx), pixel=pixel, error=ctx.error,
                      lp_num_threads=os.environ.get("LP_NUM_THREADS"))))
"""


def run_probe(**env):
    env = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
    result = subprocess.run([sys.executable, "-c", PROBE], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_context_is_gl33_with_renderer(gl):
    info = describe_context(gl)
    assert gl.version_code >= 330
    assert info["GL_RENDERER"] and info["GL_VERSION"] and info["GL_VENDOR"]
    assert info["backend"] in ("egl", "osmesa")
    assert isinstance(is_software_renderer(gl), bool)


def test_context_is_cached(gl):
    assert get_context() is gl


def test_lp_num_threads_defaults_to_0_and_respects_the_user():
    assert run_probe(LP_NUM_THREADS=None)["lp_num_threads"] == "0"
    assert run_probe(LP_NUM_THREADS="2")["lp_num_threads"] == "2"


def test_context_renders_without_error(gl):
    fbo = gl.simple_framebuffer((8, 8))
    fbo.use()
    fbo.clear(0.0, 1.0, 0.0, 1.0)
    assert fbo.read(components=4)[:4] == bytes([0, 255, 0, 255])
    # the shared context must not be left bound to a deleted framebuffer: moderngl binds the
    # bound one back after creating the next, which is then GL_INVALID_OPERATION (GlWarp.close)
    gl.detect_framebuffer(0).use()
    fbo.release()


def test_egl_backend_in_subprocess():
    try:
        out = run_probe(GLAAM_GL_BACKEND="egl")
    except AssertionError as exc:
        if "libegl1" in str(exc):
            pytest.skip(f"EGL unavailable: {exc}")
        raise
    assert out["backend"] == "egl" and out["version_code"] >= 330
    assert out["pixel"] == [255, 128, 0, 255] and out["error"] == "GL_NO_ERROR"


def _have_osmesa() -> bool:
    try:
        ctypes.CDLL("libOSMesa.so.8")
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _have_osmesa(), reason="libOSMesa.so.8 not installed (Debian: libosmesa6)")
def test_osmesa_backend_in_subprocess():
    out = run_probe(GLAAM_GL_BACKEND="osmesa")
    assert out["backend"] == "osmesa" and out["version_code"] >= 330
    assert out["pixel"] == [255, 128, 0, 255] and out["error"] == "GL_NO_ERROR"


@pytest.mark.skipif(not _have_osmesa(), reason="libOSMesa.so.8 not installed (Debian: libosmesa6)")
def test_falls_back_to_osmesa_when_egl_fails():
    out = run_probe(GLCONTEXT_LINUX_LIBEGL="/nonexistent/libEGL.so.1")
    assert out["backend"] == "osmesa" and out["error"] == "GL_NO_ERROR"


def test_bogus_backend_is_a_glaam_error():
    with pytest.raises(BackendUnavailableError, match="bogus"):
        create_context("bogus")
    assert issubclass(BackendUnavailableError, GlaamError)


def test_bogus_backend_from_env_in_subprocess():
    code = ("from glaam.gl import get_context\n"
            "from glaam.errors import BackendUnavailableError\n"
            "try:\n    get_context()\nexcept BackendUnavailableError as e:\n"
            "    print('unavailable:', e); raise SystemExit(3)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                            env={**os.environ, "GLAAM_GL_BACKEND": "bogus"})
    assert result.returncode == 3, result.stderr
    assert "bogus" in result.stdout and len(result.stdout.strip().splitlines()) == 1


def test_failed_egl_names_debian_packages():
    code = "from glaam.gl import get_context\nget_context()\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                            env={**os.environ, "GLAAM_GL_BACKEND": "egl",
                                 "GLCONTEXT_LINUX_LIBEGL": "/nonexistent/libEGL.so.1"})
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert "BackendUnavailableError" in last and "libegl1 libegl-mesa0 libgl1-mesa-dri" in last
