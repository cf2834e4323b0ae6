"""Headless OpenGL for the warp: the shared context and shader loading.

The names below load moderngl on first use only (:mod:`glaam.gl.devices` needs none of it).
"""

import importlib

_WHERE = {"create_context": "context", "describe_context": "context", "get_context": "context",
          "is_software_renderer": "context", "proc_address": "context", "load_program": "shaders",
          "shader_source": "shaders"}

__all__ = sorted(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"glaam.gl.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'glaam.gl' has no attribute {name!r}")
