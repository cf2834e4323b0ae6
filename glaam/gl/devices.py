"""Whether this machine has a GPU for GL, answered without loading any GL library.

The default warp backend asks this of every command (:func:`glaam.warp.make_backend`); loading
moderngl to ask would cost each CPU-only command its import (8 ms).
"""

from __future__ import annotations

import glob

#: device nodes through which a GPU driver serves GL: DRM render nodes (Mesa's hardware drivers),
#: NVIDIA's proprietary driver, WSL2's GPU
GPU_DEVICES = ("/dev/dri/renderD*", "/dev/nvidia[0-9]*", "/dev/dxg")


def gpu_device_present() -> bool:
    """Whether the machine shows a GPU device node (:data:`GPU_DEVICES`); without one, any GL
    context is Mesa's software renderer, and learning so by making one costs 0.1 s."""
    return any(glob.glob(pattern) for pattern in GPU_DEVICES)
