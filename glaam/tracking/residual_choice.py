"""Which residual the tracker runs on a GL backend: measured, not guessed.

On Mesa llvmpipe the CPU residual after a GL warp is several times faster
than the compute-shader residual; on a real GPU the balance can flip (the
read-back of ``j`` then costs more than the shader).  So at start-up both
are timed on the backend at hand, over a few dozen iterations of a dummy
frame, and the faster wins.
"""

from __future__ import annotations

import numpy as np

from glaam.activemodel import ActiveModel
from glaam.candide.projector import PersonGeometry
from glaam.numerics import median
from glaam.texture.residual import CpuResidual
from glaam.tracking.timing import time_calls
from glaam.warp.base import WarpBackend


def choose_residual(active: ActiveModel, backend: WarpBackend, repeats: int = 40):
    """``(residual, timings)``: the faster of CPU and GL residual on ``backend``.

    ``timings`` maps each candidate's name to its median µs per iteration
    (warp + residual + dp); a backend without GL gets the CPU one untimed.
    """
    cpu = CpuResidual(active.texture, active.update)
    if backend.name != "gl":
        return cpu, {}

    from glaam.texture.gl_residual import GlResidual  # here: moderngl's import is 15 ms of a CPU command's start

    gl = GlResidual(active.texture, active.update, ctx=backend.ctx, layout=backend.layout)
    rng = np.random.default_rng(0)
    shape = (256, 256) if active.mode == "gray" else (256, 256, 3)
    backend.set_frame(rng.integers(0, 256, shape, dtype=np.uint8))
    geometry = PersonGeometry(backend.layout.model, backend.layout, active.shape_levels)
    p = np.zeros(6 + backend.layout.model.n_action_units)
    p[3:6] = 128.0, 128.0, 80.0  # a frontal ~100-px face in the middle of the frame
    timings = {}
    for candidate in (cpu, gl):
        secs = time_calls(lambda: candidate.solve(candidate.sample(backend, p, geometry)), repeats, warmup=5)
        timings[candidate.name] = float(median(secs) * 1e6)
    best = min((cpu, gl), key=lambda c: timings[c.name])
    if best is not gl:
        gl.close()
    return best, timings
