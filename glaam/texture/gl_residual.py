"""The per-iteration residual on the GL device, reading j where the warp drew it.

Convention:
    Input: the atlas texture :meth:`glaam.warp.gl.GlWarp.draw` returns,
    RG32F (gray: sample, validity) or RGBA32F (rgb + validity), samples in
    [0, 1]; ``tile`` picks one 40x42 tile of a batch (0 for a single warp).
    Output as :class:`~glaam.texture.residual.CpuResidual`: ``dp`` ``(P,)``
    float32 in the units of :func:`glaam.candide.pose.compose` (None without
    an update matrix), ``error = |r|^2 / D`` in normalised units (a float);
    :meth:`GlResidual.residual` gives ``r`` ``(D,)`` float32, pixel-major.

Why this design: on the search path j never has to leave the device.  One
compute dispatch of one 256-invocation work group does everything
CpuResidual does -- gather the masked texels, per-channel means and the
variance by shared-memory reductions over the valid values, ``d`` in shared
memory (``D`` <= 4096 floats), ``y = A d`` with the same folded matrix ``A``
(bit for bit: it is CpuResidual's float32 matrix, its rows zero-padded to a
multiple of 4 for vec4 loads, one invocation per row), then the error -- so
per iteration only ``P + 1`` floats come back.  A single work group keeps
the reductions free of cross-group synchronisation; the matrix-vector
product (``(P + K) x D``, about 40 k multiply-adds for gray at K = 20) is
small enough for it.  The mask coordinates and sizes travel in an SSBO per
instance, so instances share the one compiled program and only two uniforms
(tile origin, residual on/off), set on change.  On llvmpipe the CPU path is
faster (see ``benchmarks/residual.py``); this one is for devices where the
readback and the host round trip are the cost.
"""

from __future__ import annotations

import moderngl
import numpy as np

from glaam.candide import load_default_model
from glaam.errors import GlaamError
from glaam.gl.context import get_context
from glaam.gl.shaders import load_program
from glaam.texture.model import TextureModel
from glaam.texture.residual import CpuResidual
from glaam.warp.gl import TILES_PER_ROW
from glaam.warp.layout import NormalisedLayout

MAX_D = 4096  # shared floats for d in shaders/residual.comp
_UNIT = 7  # texture unit for j: away from the warp's 0 and 1


class GlResidual:
    """``(dp, error)`` of a warped texture that is still a GL texture.

    ``layout`` defaults to that of the default CANDIDE-3 model; it must give
    ``N`` with ``N C = D`` of the texture model.
    """

    name = "gl"

    def __init__(self, texture: TextureModel, update: np.ndarray | None = None,
                 ctx: moderngl.Context | None = None, layout: NormalisedLayout | None = None):
        if layout is None:
            layout = NormalisedLayout(load_default_model())
        self.texture = texture
        self.layout = layout
        self.ctx = ctx or get_context()
        self.channels = 3 if texture.mode == "rgb" else 1
        if layout.n_pixels * self.channels != texture.dim:
            raise GlaamError(f"texture model has D = {texture.dim}, the layout {layout.n_pixels} "
                             f"pixels x {self.channels} channels")
        if texture.dim > MAX_D:
            raise GlaamError(f"GlResidual handles D <= {MAX_D}, got {texture.dim}")
        cpu = CpuResidual(texture, update)  # the folded matrix, exactly as on the CPU
        self.n_params = cpu.n_params
        rows, dim = cpu.matrix.shape
        A = np.zeros((rows, -(-dim // 4) * 4), np.float32)  # rows padded to vec4s
        A[:, :dim] = cpu.matrix
        r, c = np.nonzero(layout.mask)  # row-major: the texture vector's order
        config = np.concatenate([np.array([self.channels, layout.n_pixels, self.n_params, rows], "i4"),
                                 np.column_stack([c, r]).astype("i4").ravel()])
        self._prog = load_program(self.ctx, compute="residual.comp")
        self._prog["j_tex"].value = _UNIT
        pad = bytes(16)  # GL buffers cannot be empty (A is when P = K = 0)
        self._buffers = [self.ctx.buffer(config.tobytes()),
                         self.ctx.buffer(texture.mean.astype("f4").tobytes()),
                         self.ctx.buffer(A.tobytes() + pad),
                         self.ctx.buffer(reserve=(rows + 1) * 4),
                         self.ctx.buffer(reserve=texture.dim * 4)]
        self._comps = 2 if self.channels == 1 else 4

    def _run(self, j_texture: moderngl.Texture, tile: int, write_residual: bool) -> None:
        if not self._buffers:
            raise RuntimeError("GlResidual is closed")
        if j_texture.components != self._comps:
            raise ValueError(f"a {self.texture.mode} model needs a {self._comps}-component "
                             f"texture, got {j_texture.components}")
        w, h = self.layout.width, self.layout.height
        state = ((tile % TILES_PER_ROW * w, tile // TILES_PER_ROW * h), write_residual)
        tw, th = j_texture.size
        if tile < 0 or state[0][0] + w > tw or state[0][1] + h > th:
            raise ValueError(f"tile {tile} is not in a {tw}x{th} atlas")
        prog = self._prog
        if prog.extra != state:  # the program is shared: set uniforms only on change (~2 us each)
            prog["origin"].value = state[0]
            prog["write_residual"].value = write_residual
            prog.extra = state
        j_texture.use(_UNIT)
        for binding, buf in enumerate(self._buffers):
            buf.bind_to_storage_buffer(binding)
        prog.run(1)
        self.ctx.memory_barrier(moderngl.Context.BUFFER_UPDATE_BARRIER_BIT)

    def __call__(self, j_texture: moderngl.Texture, tile: int = 0) -> tuple[np.ndarray | None, float]:
        self._run(j_texture, tile, False)
        p = self.n_params
        y = np.frombuffer(self._buffers[3].read(size=(p + 1) * 4), np.float32)
        return (y[:p].copy() if p else None), float(y[p])

    # the two halves of one search iteration, as the search times them
    def sample(self, backend, p: np.ndarray, geometry) -> moderngl.Texture:
        """Rasterise j at ``p`` on a :class:`~glaam.warp.gl.GlWarp` without reading it back.

        ``geometry``: a :class:`glaam.candide.projector.PersonGeometry` (its vertices are drawn).
        """
        return backend.draw(geometry.vertices(p)[None])

    def solve(self, j_texture: moderngl.Texture) -> tuple[np.ndarray | None, float]:
        return self(j_texture)

    def residual(self, j_texture: moderngl.Texture, tile: int = 0) -> np.ndarray:
        """``r = (I - X X^T)(n(j) - x)`` ``(D,)`` float32, computed on the device and read back."""
        self._run(j_texture, tile, True)
        return np.frombuffer(self._buffers[4].read(), np.float32).copy()

    def close(self) -> None:
        for buf in self._buffers:
            buf.release()
        self._buffers = []
