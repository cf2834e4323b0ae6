"""Projected points of one person, fast enough for the per-iteration path.

:func:`glaam.candide.pose.pose_points` of :meth:`CandideModel.shape` allocates
and broadcasts for any batch shape; the search needs one set of positions per
iteration for a fixed person.  Eq. (1) in frame pixels is

    ``u = tx + s (R g)_x``,  ``v = ty - s (R g)_y``,  ``g = base + sum_l a_l S_l``

which is linear in the products ``w_l R_ij`` (``w = [1, a_1..a_k]``) plus
``t``.  So with the person's shape and action-unit basis stacked once into a
constant ``(3 (1 + k) + 1, m)`` matrix ``C`` (the last row all ones, for
``t``), both rows ``u`` and ``v`` come from one ``(2, 3 (1 + k) + 1) @ C``
product with a 2 x 22 coefficient matrix built from ``p``.

The points need not be vertices: any fixed affine combinations of them
(rows of ``weights`` summing to 1) project the same way, because eq. (1) is
affine in ``g``.  The normalised frame's sample points are such combinations
(:attr:`glaam.warp.layout.NormalisedLayout.barycentric_matrix`), so the
search gets its sample positions straight from ``p`` without projecting the
vertices first.
"""

from __future__ import annotations

import numpy as np

from glaam.candide.model import CandideModel
from glaam.candide.pose import rotation_matrix


class Projector:
    """``pose_points(model.shape(p[6:], shape_levels), p)[:, :2]`` (then ``weights @``) for single ``p``.

    Convention: ``p`` ``(6 + k,)`` as :mod:`glaam.candide.pose`;
    ``weights`` ``(m, n)`` (default: the identity, the vertices themselves),
    rows summing to 1.  :meth:`__call__` returns ``(m, 2)`` frame pixels,
    :meth:`rows` the same as ``(2, m)`` x and y rows, both in ``dtype``.

    >>> from glaam.candide.locate import load_default_model
    >>> from glaam.candide.pose import pose_points
    >>> model = load_default_model()
    >>> p = np.r_[0.1, -0.2, 0.05, 320.0, 240.0, 150.0, np.full(model.n_action_units, 0.3)]
    >>> exact = pose_points(model.shape(p[6:]), p)[:, :2]
    >>> bool(np.allclose(Projector(model)(p), exact))
    True
    """

    def __init__(self, model: CandideModel, shape_levels=None, weights=None, dtype=np.float64):
        base = model.person_shape(shape_levels)  # (n, 3)
        basis = np.moveaxis(model.action_basis, -1, 0)  # (k, n, 3)
        if weights is not None:
            W = np.asarray(weights, float)
            base, basis = W @ base, W @ basis
        k, m = basis.shape[0], base.shape[0]
        # rows 3 l + j: coordinate j of term l (l = 0 the shape, l >= 1 action unit l), then ones
        terms = np.concatenate([base[None], basis])  # (1 + k, m, 3)
        C = np.concatenate([terms.transpose(0, 2, 1).reshape(3 * (1 + k), m), np.ones((1, m))])
        self._C = np.ascontiguousarray(C, dtype)
        self._C.flags.writeable = False
        self._K = np.zeros((2, 3 * (1 + k) + 1), dtype)  # the coefficients, rebuilt per call
        self._w = np.ones(1 + k)
        self.n_points, self.n_action_units, self.dtype = m, k, np.dtype(dtype)

    def rows(self, p: np.ndarray) -> np.ndarray:
        """``(2, m)``: frame x of every point, then frame y."""
        s = p[5]
        M = rotation_matrix(p[:3])[:2] * np.array([[s], [-s]])  # image y points down
        self._w[1:] = p[6:]
        K = self._K
        K[:, :-1].reshape(2, -1, 3)[...] = M[:, None, :] * self._w[None, :, None]
        K[:, -1] = p[3:5]
        return K @ self._C

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self.rows(p).T


class PersonGeometry:
    """One person's two projectors: the model vertices and a warp layout's sample points.

    ``vertices(p)`` ``(n, 2)`` float64 (landmarks, the GL raster path);
    ``samples.rows(p)`` ``(2, N)`` float32, the positions
    :meth:`glaam.warp.base.WarpBackend.sample_at` reads (the search's path).
    ``layout`` is a :class:`glaam.warp.layout.NormalisedLayout` (duck-typed:
    only its ``barycentric_matrix`` is read).
    """

    def __init__(self, model: CandideModel, layout, shape_levels=None):
        self.shape_levels = shape_levels  # the caller's array: compared by identity first
        self.vertices = Projector(model, shape_levels)
        self.samples = Projector(model, shape_levels, weights=layout.barycentric_matrix, dtype=np.float32)

    def is_for(self, shape_levels) -> bool:
        """Whether this geometry was built for ``shape_levels``."""
        if self.shape_levels is None or shape_levels is None:
            return self.shape_levels is None and shape_levels is None
        return self.shape_levels is shape_levels or np.array_equal(self.shape_levels, shape_levels)
