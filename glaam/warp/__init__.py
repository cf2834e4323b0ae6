"""Warp backends: the frame mapped onto the model and rendered as the 40x42 texture j(p).

``make_backend("gl" | "cpu" | None, layout)``; ``None`` (unspecified) is GL
on a GPU and the CPU on a software GL renderer (Mesa's llvmpipe: the CPU
backend tracks about 20% faster there, and trains 3x faster), on a machine
without a GPU device (:func:`glaam.gl.devices.gpu_device_present`: no GL
context is made at all), or where no GL context can be made (with a warning).
"""

from __future__ import annotations

import warnings

from glaam.errors import BackendUnavailableError, GlaamError
from glaam.gl import devices
from glaam.warp.base import WarpBackend, valid_samples
from glaam.warp.cpu import CpuWarp
from glaam.warp.layout import HEIGHT, WIDTH, NormalisedLayout

BACKENDS = ("gl", "cpu")


def make_backend(name: str | None, layout: NormalisedLayout) -> WarpBackend:
    """A warp backend by name; ``None``: GL on a GPU, else the CPU (see the module docstring).

    Training warps 241 perturbed copies per face in a batch; on Mesa llvmpipe
    that is ~3x slower than the CPU's single remap (133 s against 46 s for all
    of 300-W mirrored, measured); tracking the shared clips, the two
    backends' lip r are 0.002 apart on the median clip (docs/expressions.md), and the CPU is faster there.
    """
    if name not in (None, *BACKENDS):
        raise GlaamError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "cpu" or (name is None and not devices.gpu_device_present()):
        return CpuWarp(layout)
    try:
        from glaam.gl.context import get_context, is_software_renderer

        if name is None and is_software_renderer(get_context()):
            return CpuWarp(layout)
        from glaam.warp.gl import GlWarp

        return GlWarp(layout)
    except BackendUnavailableError as exc:
        if name == "gl":
            raise
        warnings.warn(f"GL backend unavailable, using the CPU backend: {exc}", RuntimeWarning, stacklevel=2)
        return CpuWarp(layout)


__all__ = ["BACKENDS", "CpuWarp", "HEIGHT", "NormalisedLayout", "WIDTH", "WarpBackend",
           "make_backend", "valid_samples"]
