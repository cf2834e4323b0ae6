"""OpenGL warp: the normalised texture rendered from the standard shape.

Two kernels compute the same piecewise-affine warp.  ``raster``, the paper's
way: the standard shape's triangles are drawn into the 40x42 tile with the
projected vertices as texture coordinates.  ``compute``: the standard shape
was rasterised once (:class:`~glaam.warp.layout.NormalisedLayout`), so a
compute shader resolves each pixel's barycentric sum of projected vertices
and samples the frame there; on Mesa llvmpipe it avoids the per-triangle
setup and runs about twice as fast.  ``compute`` is the default where the
context has compute shaders (GL 4.3); both are tested against the CPU.

Per frame the image is uploaded once, as its 8-bit integers (R8UI for gray;
for colour R32UI, each texel's channels packed in one integer from RGBA: RGB
uploads are 3x slower on Mesa, and one gather then reads a cell's four
colour texels, where three gathers took a third longer on llvmpipe), into a
texture kept for its size (:data:`FRAME_TEXTURE_BYTES`).  Every kernel
samples it with ``frame_sample.glsl``: a cell's four texels read (GL 4: one
gather) and interpolated in the shader at the position rounded to 1/32 pixel, as the CPU
reference samples (``cv2.remap``; the compiled kernel), so the two backends'
samples agree to float32 rounding.  A texture unit's own bilinear filter
would weigh with 8 bits (Mesa llvmpipe, and GPUs commonly), and on Table 1's
sequence GL's tracks then parted from the CPU's within frames; with the
shader's filter they are the CPU's, frame for frame.
Per warp only the projected vertices travel (a ``113 x K`` RG32F texture),
one instanced, depth-tested draw renders K tiles of 40x42 into a float
framebuffer, and one read brings them back.  The depth test uses the
standard shape's own depth, so where triangles overlap in the frontal view
(eyeballs behind the lids) the front one wins, exactly as
:class:`~glaam.warp.layout.NormalisedLayout` decides for the CPU backend.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import moderngl
import numpy as np

from glaam.gl import calls
from glaam.gl.context import get_context, proc_address
from glaam.gl.shaders import load_program, shader_source
from glaam.warp.base import WarpBackend
from glaam.warp.layout import NormalisedLayout

#: Tiles per atlas row: 16 x 40 = 640 px wide, any K fits in ceil(K/16) rows.
TILES_PER_ROW = 16
METHODS = ("compute", "raster")
_COMPUTE_GROUP = 256  # local_size_x in warp.comp (256 measured ~10% faster than 64 on llvmpipe)
_SAMPLE_GROUP = 128  # local_size_x in sample.comp (each invocation samples four positions)
# sample.comp's bindings (its layout qualifiers) and the frame's texture unit (its sampler uniform)
_POSITIONS_BINDING, _SAMPLES_BINDING, _FRAME_UNIT = 0, 3, 0
#: bytes kept in frame textures of recent sizes (a working window's texture: 10-250 KiB)
FRAME_TEXTURE_BYTES = 8 << 20


def _texture_bytes(tex: moderngl.Texture) -> int:
    return tex.width * tex.height * tex.components * int(tex.dtype[1:])


class GlWarp(WarpBackend):
    """moderngl implementation of :class:`~glaam.warp.base.WarpBackend`."""

    name = "gl"

    def __init__(self, layout: NormalisedLayout, ctx: moderngl.Context | None = None,
                 method: str | None = None, sampler_defines: str = ""):
        """``sampler_defines``: extra ``#define`` lines for ``sample.comp`` (benchmarks only)."""
        super().__init__(layout)
        self.ctx = ctx or get_context()
        if method is None:
            method = "compute" if self.ctx.version_code >= 430 else "raster"
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method
        self._programs = {
            1: load_program(self.ctx, vertex="warp.vert", fragment="warp_gray.frag"),
            3: load_program(self.ctx, vertex="warp.vert", fragment="warp_rgb.frag"),
        }
        depth = layout.depth
        span = max(depth.max() - depth.min(), 1e-9)
        rank = 0.9 - 1.8 * (depth - depth.min()) / span  # nearer -> smaller NDC depth
        std = np.column_stack([layout.vertices, rank]).astype("f4")
        self._vbo = self.ctx.buffer(std.tobytes())
        self._ibo = self.ctx.buffer(layout.triangles.astype("i4").tobytes())
        self._vaos = {
            c: self.ctx.vertex_array(prog, [(self._vbo, "2f 1f", "in_std", "in_depth")],
                                     index_buffer=self._ibo)
            for c, prog in self._programs.items()
        }
        self._frame_tex: moderngl.Texture | None = None
        #: frame textures by (W, H, components), the most recent last: a working window's size
        #: wanders by a pixel or two between frames, and allocating a texture costs as much as
        #: filling it, so each size's texture is kept for when that size comes back
        self._frame_textures: OrderedDict[tuple[int, int, int], moderngl.Texture] = OrderedDict()
        self._src_tex: moderngl.Texture | None = None
        self._targets: dict[tuple[int, int], tuple] = {}  # (K, channels) -> (fbo, out, cols, bufs)
        self._bound: tuple[int, int] | None = None  # (K, channels) the compute uniforms are set for
        self._bound_raster: tuple[int, int] | None = None  # ... and the raster program's
        self._mask_flat = np.flatnonzero(layout.mask)  # take() is 10x faster than 2-D fancy indexing
        self._handles: dict[int, np.ndarray] = {}  # channels -> compiled_sampling's handles
        if method == "compute":
            self._init_compute(sampler_defines)

    def _init_compute(self, sampler_defines: str) -> None:
        source = shader_source("warp.comp")
        self._kernels = {}
        for channels in (1, 3):
            defines = f"#define CHANNELS {channels}\n"
            head, _, body = source.partition("\n")  # defines go right after #version
            self._kernels[channels] = self.ctx.compute_shader(head + "\n" + defines + body)
        n = self.layout.n_pixels
        verts = np.zeros((n, 4), np.int32)
        verts[:, :3] = self.layout.pixel_vertices
        weights = np.zeros((n, 4), np.float32)
        weights[:, :3] = self.layout.pixel_weights
        self._pixel_vertices = self.ctx.buffer(verts.tobytes())
        self._pixel_weights = self.ctx.buffer(weights.tobytes())
        self._src_buffer = None
        self._sample_buffer = None
        n4 = -(-n // 4)
        # std140 vec4 xs[n4], ys[n4]: 10 KB for the 40x42 layout, within the 16 KB every GL guarantees
        self._uniform_positions = 2 * n4 * 16 <= int(self.ctx.info.get("GL_MAX_UNIFORM_BLOCK_SIZE", 16384))
        # written at every sampling: a dynamic buffer (Mesa formats a performance warning, a
        # vsnprintf and a lock, at each glBufferSubData of a static one)
        self._positions = self.ctx.buffer(reserve=2 * n4 * 16, dynamic=True)
        self._padded = None if n % 4 == 0 else np.zeros((2, n4 * 4), np.float32)
        self._samplers = {}
        for channels in ((1, 3) if self._uniform_positions else ()):
            head, _, body = shader_source("sample.comp").partition("\n")
            kernel = self.ctx.compute_shader(
                f"{head}\n#define N_VEC4 {n4}\n#define GROUP {_SAMPLE_GROUP}\n#define CHANNELS {channels}\n"
                f"{sampler_defines}\n{body}")
            kernel["frame"].value = _FRAME_UNIT
            self._samplers[channels] = kernel
        # sample.comp's output: 4 n4 samples' channels (float32), then their validity (a byte
        # each); the padding's are written too, and only the first n of each are read
        self._sampled = {c: (self.ctx.buffer(reserve=4 * n4 * (4 * c + 1)), 16 * n4 * c) for c in (1, 3)}
        self._sample_groups = -(-n4 // _SAMPLE_GROUP)

    # -- per frame -----------------------------------------------------------------
    def set_frame(self, frame: np.ndarray) -> None:
        frame = self._check_frame(frame)
        h, w = frame.shape[:2]
        gray = frame.ndim == 2
        # R8UI, or R32UI holding each colour texel's channels r | g << 8 | b << 16 (frame_sample.glsl)
        data = np.ascontiguousarray(frame) if gray else cv2.cvtColor(frame, cv2.COLOR_RGB2RGBA).view(np.uint32)
        key = (w, h, data.itemsize)
        tex = self._frame_textures.get(key)
        if tex is None:
            kept = sum(_texture_bytes(t) for t in self._frame_textures.values())
            while self._frame_textures and kept + data.nbytes > FRAME_TEXTURE_BYTES:
                old = self._frame_textures.popitem(last=False)[1]
                kept -= _texture_bytes(old)
                old.release()
            tex = self.ctx.texture((w, h), 1, dtype=f"u{data.itemsize}")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)  # an integer texture filters no other way
            tex.repeat_x = tex.repeat_y = False  # clamp to edge (the gather's), as the CPU border mode
            self._frame_textures[key] = tex
        else:
            self._frame_textures.move_to_end(key)
        self._frame_tex = tex
        tex.write(data)
        for handles in self._handles.values():
            handles[calls.FRAME] = tex.glo

    # -- per warp ------------------------------------------------------------------
    def _target(self, k: int, channels: int):
        key = (k, channels)
        if key not in self._targets:
            tw, th = self.layout.width, self.layout.height
            cols = min(k, TILES_PER_ROW)
            size = (cols * tw, math.ceil(k / cols) * th)
            comps = 2 if channels == 1 else 4
            # a texture, not a renderbuffer, so a shader pass can read j without a readback
            color = self.ctx.texture(size, comps, dtype="f4")
            color.filter = (moderngl.NEAREST, moderngl.NEAREST)
            depth = self.ctx.depth_renderbuffer(size)
            fbo = self.ctx.framebuffer([color], depth)
            out = np.empty((size[1], size[0], comps), np.float32)
            self._targets[key] = (fbo, out, cols, (color, depth))
        return self._targets[key]

    def _upload_vertices(self, frame_vertices: np.ndarray) -> None:
        k, n = frame_vertices.shape[:2]
        tex = self._src_tex
        if tex is None or tex.size != (n, k):
            if tex is not None:
                tex.release()
            tex = self.ctx.texture((n, k), 2, dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._src_tex = tex
        tex.write(np.ascontiguousarray(frame_vertices, dtype=np.float32))

    def draw(self, frame_vertices: np.ndarray) -> moderngl.Texture:
        """Rasterise K tiles of j without reading them back; returns the atlas texture.

        (The ``raster`` kernel, whatever :attr:`method` is.)  Texel ``(c, r)``
        of tile ``k`` (tile origin ``(k % 16 * 40, k // 16 * 42)``) holds the
        sample of normalised pixel ``(r, c)`` in its first channel(s) and
        validity (1.0 / 0.0) in its last.
        """
        fbo = self._draw(np.asarray(frame_vertices))
        return fbo.color_attachments[0]

    def _draw(self, frame_vertices: np.ndarray):
        if self._frame_tex is None:
            raise RuntimeError("set_frame() first")
        k = frame_vertices.shape[0]
        channels = self.channels
        fbo, _, cols, _ = self._target(k, channels)
        self._upload_vertices(frame_vertices)
        prog = self._programs[channels]
        if self._bound_raster != (k, channels):  # uniforms cost ~2 us each on Mesa: set on change only
            prog["tile_size"].value = (self.layout.width, self.layout.height)
            prog["tiles_per_row"].value = cols
            prog["atlas_size"].value = fbo.size
            prog["frame"].value = 0
            prog["src_vertices"].value = 1
            self._bound_raster = (k, channels)
        self._frame_tex.use(0)
        self._src_tex.use(1)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable_only(moderngl.DEPTH_TEST)
        self.ctx.depth_func = "<"
        self._vaos[channels].render(moderngl.TRIANGLES, instances=k)
        return fbo

    def _dispatch(self, frame_vertices: np.ndarray) -> moderngl.Buffer:
        """The compute kernel: one invocation per (warp, masked pixel).

        Returns the buffer holding ``(K, N, 2)`` (gray: sample, valid) or
        ``(K, N, 4)`` (r, g, b, valid) float32, in texture-vector order.
        """
        k, n = frame_vertices.shape[:2]
        channels = self.channels
        data = np.ascontiguousarray(frame_vertices, dtype=np.float32)
        self._src_buffer = self._buffer_at_least(self._src_buffer, data.nbytes)
        self._src_buffer.write(data)
        comps = 2 if channels == 1 else 4
        self._sample_buffer = self._buffer_at_least(self._sample_buffer, k * self.layout.n_pixels * comps * 4)
        kernel = self._kernels[channels]
        if self._bound != (k, channels):
            kernel["n_pixels"].value = self.layout.n_pixels
            kernel["n_vertices"].value = n
            kernel["n_warps"].value = k
            kernel["frame"].value = 0
            self._bound = (k, channels)
        self._pixel_vertices.bind_to_storage_buffer(0)
        self._pixel_weights.bind_to_storage_buffer(1)
        self._src_buffer.bind_to_storage_buffer(2)
        self._sample_buffer.bind_to_storage_buffer(3)
        self._frame_tex.use(0)
        kernel.run(-(-k * self.layout.n_pixels // _COMPUTE_GROUP))
        return self._sample_buffer

    def _buffer_at_least(self, buf, nbytes: int) -> moderngl.Buffer:
        """``buf``, or a larger buffer in its place, dynamic: rewritten at each batch."""
        if buf is None or buf.size < nbytes:
            if buf is not None:
                buf.release()
            buf = self.ctx.buffer(reserve=nbytes, dynamic=True)
        return buf

    def _samples(self, frame_vertices: np.ndarray) -> np.ndarray:
        """``(K, N, comps)`` float32 samples and validity, by either kernel."""
        k = frame_vertices.shape[0]
        if self.method == "compute":
            buf = self._dispatch(frame_vertices)
            comps = 2 if self.channels == 1 else 4
            out = np.empty((k, self.layout.n_pixels, comps), np.float32)
            buf.read_into(out, size=out.nbytes)
            return out
        atlas = self._render(frame_vertices)
        tw, th = self.layout.width, self.layout.height
        _, _, cols, _ = self._target(k, self.channels)
        rows = atlas.shape[0] // th
        tiles = atlas.reshape(rows, th, cols, tw, -1).transpose(0, 2, 1, 3, 4).reshape(rows * cols, th * tw, -1)
        return tiles[:k].take(self._mask_flat, axis=1)

    def _render(self, frame_vertices: np.ndarray) -> np.ndarray:
        """Draw K tiles; returns the atlas ``(rows*42, cols*40, comps)`` float32."""
        self._draw(frame_vertices)
        _, out, _, (color, _) = self._target(frame_vertices.shape[0], self.channels)
        color.read_into(out)
        return out

    @property
    def samples_positions(self) -> bool:
        return self.method == "compute" and self._uniform_positions

    def sample_at(self, xy):
        """The per-iteration path: positions into the uniform block, one dispatch, one read."""
        if not self.samples_positions:
            return super().sample_at(xy)
        if self._padded is not None:
            self._padded[:, : xy.shape[1]] = xy
            xy = self._padded
        self._positions.write(xy)
        channels = self.channels
        out, split = self._sampled[channels]
        self._positions.bind_to_uniform_block(_POSITIONS_BINDING)
        out.bind_to_storage_buffer(_SAMPLES_BINDING)
        self._frame_tex.use(_FRAME_UNIT)
        self._samplers[channels].run(self._sample_groups)
        data = np.empty(out.size, np.uint8)  # each call's own: the caller may keep what it returns
        out.read_into(data)
        n = self.layout.n_pixels
        tex = data[:split].view(np.float32)[: n * channels]
        return (tex if channels == 1 else tex.reshape(n, 3)), data[split : split + n].view(np.bool_)

    def compiled_sampling(self, channels: int):
        """``(handles, positions)``: :meth:`sample_at`'s GL calls as a compiled caller makes them
        (:mod:`glaam.gl.calls`), for ``channels`` 1 or 3; ``None`` where :attr:`samples_positions`
        is false or the GL library lacks one of the calls.

        Convention: ``handles`` ``(calls.N_HANDLES,)`` int64, its frame texture kept current by
        :meth:`set_frame`; ``positions`` ``(2, 4 ceil(N / 4))`` float32, the uniform block's x and y
        rows for a caller whose ``(2, N)`` positions need padding, ``(2, 0)`` where N % 4 == 0 (the
        positions are written as they are)."""
        if not self.samples_positions:
            return None
        handles = self._handles.get(channels)
        if handles is None:
            try:
                entry_points = [proc_address(self.ctx, name) for name in calls.FUNCTIONS]
            except OSError:
                return None
            out, split = self._sampled[channels]
            handles = calls.sampling_handles(entry_points, self._samplers[channels].glo, self._positions.glo,
                                             _POSITIONS_BINDING, out.glo, _SAMPLES_BINDING, _FRAME_UNIT,
                                             self._sample_groups, split)
            if self._frame_tex is not None:
                handles[calls.FRAME] = self._frame_tex.glo
            self._handles[channels] = handles
        pad = self._padded if self._padded is not None else np.zeros((2, 0), np.float32)
        return handles, pad

    def warp_many(self, frame_vertices):
        px = self._samples(np.asarray(frame_vertices))
        tex = px[..., 0] if px.shape[-1] == 2 else px[..., :3]
        return np.ascontiguousarray(tex), px[..., -1] > 0.5

    def close(self) -> None:
        # rebind the context's own framebuffer first: moderngl restores the
        # last bound one when it creates the next, and a deleted one is an error
        self.ctx.detect_framebuffer(0).use()
        for fbo, _, _, bufs in self._targets.values():
            fbo.release()
            for b in bufs:
                b.release()
        self._targets.clear()
        for obj in (*getattr(self, "_samplers", {}).values(), getattr(self, "_positions", None),
                    *(b for b, _ in getattr(self, "_sampled", {}).values())):
            if obj is not None:
                obj.release()
        self._samplers, self._positions, self._sampled, self._handles = {}, None, {}, {}
        for obj in (*self._vaos.values(), *getattr(self, "_kernels", {}).values(), self._vbo, self._ibo,
                    *self._frame_textures.values(), self._src_tex, getattr(self, "_src_buffer", None),
                    getattr(self, "_sample_buffer", None),
                    getattr(self, "_pixel_vertices", None), getattr(self, "_pixel_weights", None)):
            if obj is not None:
                obj.release()
        self._vaos, self._vbo, self._ibo, self._frame_tex, self._src_tex = {}, None, None, None, None
        self._frame_textures.clear()
        self._kernels, self._src_buffer, self._pixel_vertices, self._pixel_weights = {}, None, None, None
        self._sample_buffer = None
