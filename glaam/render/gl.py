"""GL renderer: one depth-tested indexed draw per frame into an offscreen FBO.

Why GL for a forward render: rasterisation with a depth buffer and bilinear
texture sampling is exactly what the pipeline does, so a frame costs one
small vertex upload, one draw and one read-back.  The photo is uploaded once
per :class:`Renderer` (RGBA8 for colour, R8 for gray: RGB8 uploads are slow
on llvmpipe), the frame-sized colour + depth framebuffer is made once too.

Convention (as :mod:`glaam.render`, details in ``shaders/render.vert``):
frame pixel centres at integers map to GL window pixel centres; image row 0
is drawn at GL's bottom row so the read-back needs no flip; texture
coordinates are ``((x + 0.5) / w, (y + 0.5) / h)`` (texel centres, photo
row 0 uploaded first); depth test GL_LESS on ``-depth``; no culling.
The read-back alpha channel is the coverage mask.
"""

from __future__ import annotations

import cv2
import moderngl
import numpy as np

from glaam.gl import get_context, load_program
from glaam.render import RendererBase


def _rebind_if_released(ctx: moderngl.Context) -> None:
    """Bind framebuffer 0 if the bound framebuffer has been released.

    Why: moderngl re-binds "the current framebuffer" after creating a new one
    and at the end of a scope; if some other code released the framebuffer it
    left bound, that re-bind names a deleted object and raises
    GL_INVALID_OPERATION in our calls.  Framebuffer 0 is always bindable.
    """
    fbo = ctx.fbo
    if fbo is not None and isinstance(fbo.mglo, moderngl.InvalidObject):
        ctx.detect_framebuffer(0).use()


class Renderer(RendererBase):
    """moderngl backend of :class:`glaam.render.RendererBase`.

    ``ctx`` defaults to the process's shared context
    (:func:`glaam.gl.get_context`).  Call :meth:`release` (or use ``with``)
    to free the GL objects early; the context outlives the renderer.
    """

    def __init__(self, model, texture_image, texture_vertices_px, size=(640, 480), ctx=None):
        super().__init__(model, texture_image, texture_vertices_px, size)

        self.ctx = ctx = ctx or get_context()
        self.program = load_program(ctx, vertex="render.vert", fragment="render.frag")
        h, w = self.texture.shape[:2]
        self.gray = self.texture.ndim == 2
        if self.gray:
            data = self.texture
        else:
            data = np.concatenate([self.texture, np.full((h, w, 1), 255, np.uint8)], axis=2)
        self.tex = ctx.texture((w, h), 1 if self.gray else 4, data=np.ascontiguousarray(data), alignment=1)
        self.tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.tex.repeat_x = self.tex.repeat_y = False  # clamp to edge, like BORDER_REPLICATE
        self.colour = ctx.texture(self.size, 4, alignment=1)
        self.depth = ctx.depth_renderbuffer(self.size)
        _rebind_if_released(ctx)
        self.fbo = ctx.framebuffer(color_attachments=[self.colour], depth_attachment=self.depth)
        n = model.n_vertices
        self.vbo = ctx.buffer(reserve=n * 5 * 4, dynamic=True)  # rewritten at each render
        self.ibo = ctx.buffer(self.faces.astype("i4").tobytes())
        self.vao = ctx.vertex_array(self.program, [(self.vbo, "3f 2f", "in_pos", "in_tex")],
                                    index_buffer=self.ibo, index_element_size=4)
    def _set(self, name, value):
        if name in self.program:  # the compiler may drop an unused uniform
            self.program[name].value = value

    def draw(self, p, shape_levels=None):
        W, H = self.size
        v = self.vertices(p, shape_levels)
        lo, hi = v[:, 2].min(), v[:, 2].max()
        # The program is cached per context and shared by every renderer, so
        # all its uniforms are set on each draw, not once in __init__.
        self._set("frame_size", self.size)
        self._set("tex_size", self.texture.shape[1::-1])
        self._set("gray", self.gray)
        self._set("tex", 0)
        self._set("depth_range", ((lo + hi) / 2, (hi - lo) / 2 * 1.01 + 1e-3))
        self.vbo.write(np.column_stack([v, self.texture_vertices]).astype("f4").tobytes())
        ctx = self.ctx
        _rebind_if_released(ctx)
        # Scope restores the caller's framebuffer and enable flags afterwards.
        # (Its own ``textures=`` argument raises GL_INVALID_ENUM in moderngl
        # 5.13, hence the explicit ``use``.)
        with ctx.scope(self.fbo, enable_only=moderngl.DEPTH_TEST):
            ctx.depth_func = "<"
            self.tex.use(0)
            self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self.vao.render(moderngl.TRIANGLES)
            data = self.fbo.read(components=4, alignment=1)
        rgba = np.frombuffer(data, np.uint8).reshape(H, W, 4)
        # OpenCV's channel shuffles are ~10x faster than NumPy's strided copies
        face = cv2.extractChannel(rgba, 0) if self.gray else cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
        return face, cv2.extractChannel(rgba, 3) > 127

    def release(self):
        """Free this renderer's GL objects (the shared program stays cached)."""
        if getattr(self, "fbo", None) is not None and self.ctx.fbo is self.fbo:
            self.ctx.detect_framebuffer(0).use()  # never leave a released framebuffer bound
        for name in ("vao", "vbo", "ibo", "fbo", "depth", "colour", "tex"):
            obj = self.__dict__.pop(name, None)
            if obj is not None:
                obj.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
