"""GLSL sources live as files in the package's ``shaders/`` folder (package data).

Keeping them as files (not Python strings) lets editors highlight them and
lets the GL and CPU implementations be reviewed side by side.
"""

from __future__ import annotations

import re
import weakref

import moderngl

from glaam.errors import GlaamError
from glaam.io.paths import package_file

SHADER_DIR = package_file("shaders")

# ctx -> {(vertex, fragment, compute): program}; weak so a released context
# does not keep its programs (or a recycled id()) alive.
_programs: "weakref.WeakKeyDictionary[moderngl.Context, dict]" = weakref.WeakKeyDictionary()


def shader_source(name: str) -> str:
    """The text of shader file ``name`` (e.g. ``"warp.vert"``), each ``#include "other"`` line
    replaced by the text of shader file ``other`` (one level: GLSL has no include of its own)."""
    text = _read(name)
    return _INCLUDE.sub(lambda m: _read(m.group(1)), text)


_INCLUDE = re.compile(r'^#include "([^"]+)"[ \t]*$', re.MULTILINE)


def _read(name: str) -> str:
    path = SHADER_DIR / name
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GlaamError(f"shader file not found: {path}") from None
    except OSError as exc:
        raise GlaamError(f"cannot read shader file {path}: {exc}") from None


def load_program(ctx: moderngl.Context, vertex: str | None = None, fragment: str | None = None,
                 compute: str | None = None):
    """A compiled program from shader file names, cached per context.

    Give ``vertex`` (and usually ``fragment``) for a render program, or only
    ``compute`` for a :class:`moderngl.ComputeShader`. Compiler errors become
    a :class:`GlaamError` naming the files.
    """
    if (compute is None) == (vertex is None):
        raise ValueError("load_program needs either vertex (+ fragment) or compute, not both")
    key = (vertex, fragment, compute)
    cache = _programs.setdefault(ctx, {})
    if key in cache:
        return cache[key]
    names = ", ".join(n for n in key if n)
    try:
        if compute is not None:
            program = ctx.compute_shader(shader_source(compute))
        else:
            program = ctx.program(
                vertex_shader=shader_source(vertex),
                fragment_shader=shader_source(fragment) if fragment else None,
            )
    except moderngl.Error as exc:
        log = str(exc)
        for stage, name in (("vertex_shader", vertex), ("fragment_shader", fragment),
                            ("compute_shader", compute)):
            if name:
                log = log.replace(stage, f"{stage} ({name})")
        log = " | ".join(line.strip() for line in log.splitlines() if line.strip("= \t"))
        raise GlaamError(f"shader {names} failed to compile or link: {log}") from None
    cache[key] = program
    return program
