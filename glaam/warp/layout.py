"""The 40x42 normalised frame: the standard shape laid out as a shape-free texture.

Every normalised pixel lies in exactly one triangle of the frontal standard
shape (the front-most one where triangles overlap, as a depth test would
decide), so its source position in a frame is a fixed barycentric
combination of three projected vertices.  Both warp backends use this one
layout: the CPU backend evaluates the combination directly, the GL backend
rasterises the same triangles with the same depth order.

Convention (normalised frame):
    Images are ``(H, W) = (42, 40)`` (gray) or ``(42, 40, 3)`` (RGB),
    row 0 at the top of the face (forehead), column 0 at the viewer's left.
    Pixel ``(r, c)`` has its centre at normalised coordinates ``(c, r)``.
    Model point ``(x, y)`` maps to ``c = cx + fx * x``, ``r = cy - fy * y``:
    the frontal standard shape's bounding box fills the frame with a
    quarter-pixel margin (the scale may differ along x and y).
    Texture vectors are the masked pixels in row-major order: ``(N,)`` gray
    or ``(N, 3)`` RGB, ``float32`` in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from glaam.candide.model import CandideModel

WIDTH, HEIGHT = 40, 42
_MARGIN = 0.25  # keeps the outermost vertices off pixel centres
_INSIDE_EPS = 1e-7  # barycentric tolerance: shared edges belong to both triangles


@dataclass(frozen=True, eq=False)
class NormalisedLayout:
    """Where each normalised pixel samples the model, for one CANDIDE model.

    Attributes (all derived once, read-only):
        vertices: ``(n, 2)`` float64, normalised coordinates ``(c, r)`` of the
            standard shape's vertices.
        depth: ``(n,)`` float64, the standard shape's ``z`` (nearer is larger).
        triangles: ``(m, 3)`` int64, the faces that own at least one pixel, in
            file order (hidden ones, such as the eyeballs behind the lids, are
            dropped).
        mask: ``(H, W)`` bool, pixels inside the standard shape.
        pixel_vertices / pixel_weights: ``(N, 3)`` int64 / float64: the three
            vertices and barycentric weights of each masked pixel.
    """

    model: CandideModel
    width: int = WIDTH
    height: int = HEIGHT

    @cached_property
    def _affine(self) -> tuple[float, float, float, float]:
        xy = self.model.standard_shape[:, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        fx = (self.width - 1 - 2 * _MARGIN) / (hi[0] - lo[0])
        fy = (self.height - 1 - 2 * _MARGIN) / (hi[1] - lo[1])
        cx = _MARGIN - fx * lo[0]
        cy = _MARGIN + fy * hi[1]
        return cx, cy, fx, fy

    def model_to_normalised(self, xy) -> np.ndarray:
        """Map model ``(..., 2)`` x, y to normalised ``(..., 2)`` c, r."""
        cx, cy, fx, fy = self._affine
        xy = np.asarray(xy, float)
        return np.stack([cx + fx * xy[..., 0], cy - fy * xy[..., 1]], axis=-1)

    @cached_property
    def vertices(self) -> np.ndarray:
        return self.model_to_normalised(self.model.standard_shape[:, :2])

    @property
    def depth(self) -> np.ndarray:
        return self.model.standard_shape[:, 2]

    @cached_property
    def _ownership(self):
        """Front-most triangle and barycentrics at every pixel centre (z-buffer)."""
        faces = self.model.wireframe.faces
        w, h = self.width, self.height
        corners = self.vertices[faces]  # (T, 3, 2)
        # each face tested at the pixel centres of its bounding box, padded by a pixel (a centre
        # further off lies outside by far more than the tolerance): the same pixels as testing all
        lo = np.clip(np.ceil(corners.min(axis=1)) - 1, 0, [w - 1, h - 1]).astype(int)  # (T, 2)
        hi = np.clip(np.floor(corners.max(axis=1)) + 1, 0, [w - 1, h - 1]).astype(int)
        span = (hi - lo).max(axis=0) + 1
        oy, ox = np.mgrid[0 : span[1], 0 : span[0]]
        x, y = lo[:, None, 0] + ox.ravel(), lo[:, None, 1] + oy.ravel()  # (T, K)
        valid = (x <= hi[:, None, 0]) & (y <= hi[:, None, 1])
        bary = barycentric(corners, np.stack([x, y], axis=-1).astype(float))  # (T, K, 3); NaN: degenerate
        inside = valid & (bary >= -_INSIDE_EPS).all(axis=2)
        z = (bary * self.depth[faces][:, None, :]).sum(axis=2)
        # the faces in order at each pixel, as a z-buffer meets them: strictly nearer wins, ties
        # keep the earlier face (GL_LESS); a pixel lies in a few faces at most
        face, k = np.nonzero(inside)
        at = y[face, k] * w + x[face, k]
        order = np.lexsort((face, at))
        face, k, at = face[order], k[order], at[order]
        first = np.searchsorted(at, np.arange(w * h))
        count = np.bincount(at, minlength=w * h)
        best_z = np.full(w * h, -np.inf)
        owner = np.full(w * h, -1)
        chosen = np.full(w * h, -1)  # the winning face's entry in face, k
        for j in range(int(count.max(initial=0))):
            px = np.flatnonzero(count > j)
            e = first[px] + j
            zj = z[face[e], k[e]]
            win = zj > best_z[px] + 1e-9
            best_z[px[win]], owner[px[win]], chosen[px[win]] = zj[win], face[e[win]], e[win]
        weights = np.zeros((w * h, 3))
        owned = owner >= 0
        weights[owned] = bary[face[chosen[owned]], k[chosen[owned]]]
        return owner, weights

    @cached_property
    def mask(self) -> np.ndarray:
        owner, _ = self._ownership
        return (owner >= 0).reshape(self.height, self.width)

    @cached_property
    def owner_faces(self) -> np.ndarray:
        """Index (into the wireframe's faces) of the triangle owning each masked pixel, ``(N,)``."""
        owner, _ = self._ownership
        return owner[owner >= 0]

    @cached_property
    def triangle_ids(self) -> np.ndarray:
        """Indices of the wireframe faces that own pixels, ascending."""
        # not np.unique: it imports numpy.ma, 20 ms of every command's start
        return np.flatnonzero(np.bincount(self.owner_faces))

    @cached_property
    def triangles(self) -> np.ndarray:
        return self.model.wireframe.faces[self.triangle_ids]

    @cached_property
    def pixel_vertices(self) -> np.ndarray:
        return self.model.wireframe.faces[self.owner_faces]

    @cached_property
    def pixel_weights(self) -> np.ndarray:
        owner, weights = self._ownership
        return np.clip(weights[owner >= 0], 0.0, 1.0)

    @cached_property
    def n_pixels(self) -> int:
        return int(self.mask.sum())

    @cached_property
    def barycentric_matrix(self) -> np.ndarray:
        """``B`` ``(N, n)`` float64, read-only: :meth:`source_coords` is ``B @ V``.

        Three non-zeros a row (the pixel's triangle), each row summing to 1:
        the sample points are fixed affine combinations of the vertices.
        """
        n_pix = self.n_pixels
        B = np.zeros((n_pix, self.model.n_vertices))
        np.add.at(B, (np.arange(n_pix)[:, None], self.pixel_vertices), self.pixel_weights)
        B.flags.writeable = False
        return B

    def source_coords(self, frame_vertices) -> np.ndarray:
        """Frame position sampled by each masked pixel.

        Convention: ``frame_vertices`` ``(..., n, 2)`` frame pixels (x right,
        y down, pixel centres at integers); returns ``(..., N, 2)``.
        """
        v = np.asarray(frame_vertices)
        gathered = v[..., self.pixel_vertices, :]  # (..., N, 3, 2)
        return np.einsum("...pkc,pk->...pc", gathered, self.pixel_weights)

    def to_image(self, texture, fill=0.0) -> np.ndarray:
        """Scatter a texture vector ``(..., N[, 3])`` back into ``(..., H, W[, 3])``."""
        texture = np.asarray(texture)
        size = (self.height, self.width)
        if texture.shape[-1] == self.n_pixels:  # gray
            out = np.full(texture.shape[:-1] + size, fill, dtype=texture.dtype)
            out[..., self.mask] = texture
        else:
            out = np.full(texture.shape[:-2] + size + texture.shape[-1:], fill, dtype=texture.dtype)
            out[..., self.mask, :] = texture
        return out


def barycentric(triangle, points) -> np.ndarray | None:
    """Barycentric coordinates of ``points (P, 2)`` in ``triangle (3, 2)``; None if degenerate.

    ``triangle`` ``(T, 3, 2)``: ``(T, P, 3)`` for each triangle, NaN rows for a degenerate one.
    """
    tri = np.asarray(triangle, float)
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    m00, m01, m10, m11 = b[..., 0] - a[..., 0], c[..., 0] - a[..., 0], b[..., 1] - a[..., 1], c[..., 1] - a[..., 1]
    det = m00 * m11 - m01 * m10
    flat = np.abs(det) < 1e-12
    if tri.ndim == 2 and flat:
        return None
    det = np.where(flat, np.nan, det)[..., None]
    d = np.asarray(points, float) - a[..., None, :]
    l1 = (m11[..., None] * d[..., 0] - m01[..., None] * d[..., 1]) / det
    l2 = (-m10[..., None] * d[..., 0] + m00[..., None] * d[..., 1]) / det
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1)
