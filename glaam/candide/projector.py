"""Projected points of one person, fast enough for the per-iteration path.

:func:`glaam.candide.pose.pose_points` of :meth:`CandideModel.shape` allocates
and broadcasts for any batch shape; the search needs one set of positions per
iteration for a fixed person.  Eq. (1) in frame pixels is

    ``u = tx + s (R g)_x``,  ``v = ty - s (R g)_y``,  ``g = base + sum_l a_l S_l``

which is linear in the products ``w_l M_cj`` (``w = [1, a_1..a_k]``, ``M``
the 2 x 4 affine map ``[s R_x, tx; -s R_y, ty]`` acting on ``(g, 1)``).  So
with the person's shape and action-unit basis stacked once into a constant
``(4 (1 + k), m)`` matrix ``C`` (row ``(1 + k) j + l``: coordinate ``j`` of
term ``l``, coordinate 3 being 1 for the shape and 0 for the action units),
both rows ``u`` and ``v`` come from one product ``outer(M, w) @ C``: a
2 x 28 coefficient matrix built from ``p`` in two NumPy calls.

The points need not be vertices: any fixed affine combinations of them
(rows of ``weights`` summing to 1) project the same way, because eq. (1) is
affine in ``g``.  The normalised frame's sample points are such combinations
(:attr:`glaam.warp.layout.NormalisedLayout.barycentric_matrix`), so the
search gets its sample positions straight from ``p`` without projecting the
vertices first.
"""

from __future__ import annotations

import numpy as np

from glaam.candide.lips import LipContact
from glaam.candide.model import CandideModel
from glaam.candide.pose import rotation_entries, rotation_matrix


class Projector:
    """``pose_points(model.shape(p[6:], shape_levels), p)[:, :2]`` (then ``weights @``) for one ``p`` or a batch.

    Convention: ``p`` ``(6 + k,)`` as :mod:`glaam.candide.pose`;
    ``weights`` ``(m, n)`` (default: the identity, the vertices themselves),
    rows summing to 1.  :meth:`__call__` returns ``(m, 2)`` frame pixels,
    :meth:`rows` the same as ``(2, m)`` x and y rows, :meth:`rows_many` those of
    ``(K, 6 + k)`` parameter rows as ``(2, K, m)``, all in ``dtype``.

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
        basis = model.action_basis  # (n, 3, k)
        if weights is not None:
            W = np.asarray(weights, float)
            # one product for all units (a stack of k products of 3 columns each took 15 times as long)
            base, basis = W @ base, (W @ basis.reshape(basis.shape[0], -1)).reshape(len(W), *basis.shape[1:])
        basis = np.moveaxis(basis, -1, 0)  # (k, m, 3)
        k, m = basis.shape[0], base.shape[0]
        terms = np.zeros((1 + k, m, 4))  # (term l, point, coordinate j): (x, y, z, 1)
        terms[0, :, :3], terms[0, :, 3], terms[1:, :, :3] = base, 1.0, basis
        self._C = np.ascontiguousarray(terms.transpose(2, 0, 1).reshape(4 * (1 + k), m), dtype)
        self._C.flags.writeable = False
        # the product as points x terms times terms x 2: BLAS's kernels for a two-column result
        # are faster than for a two-row one (1280 points in float32: 11 against 25 us, OpenBLAS 0.3.29)
        self._CT = np.ascontiguousarray(self._C.T)
        self._w = np.ones(1 + k, dtype)  # [1, a_1..a_k], refilled per call
        self.n_points, self.dtype = m, np.dtype(dtype)

    @property
    def coefficients(self) -> np.ndarray:
        """``C``, ``(4 (1 + k), m)`` in ``dtype``, read-only: ``rows(p) = outer(M, w).reshape(2, -1) @ C``."""
        return self._C

    def rows(self, p: np.ndarray) -> np.ndarray:
        """``(2, m)``: frame x of every point, then frame y."""
        rx, ry, rz, tx, ty, s = p[:6].tolist()
        r = rotation_entries(rx, ry, rz)
        M = np.array([[s * r[0], s * r[1], s * r[2], tx],
                      [-s * r[3], -s * r[4], -s * r[5], ty]], self.dtype)  # image y points down
        self._w[1:] = p[6:]
        return np.ascontiguousarray((self._CT @ np.multiply.outer(M, self._w).reshape(2, -1).T).T)

    def rows_many(self, params: np.ndarray) -> np.ndarray:
        """``(2, K, m)``: :meth:`rows` of each of ``params`` ``(K, 6 + k)``, the x of every row of
        parameters, then the y (each plane contiguous, as ``cv2.remap`` reads them): one product
        of the ``(2 K, 4 (1 + k))`` coefficients by ``C`` (BLAS: a caller that runs it in
        several threads at once limits BLAS to one thread each, as the trainer does, else BLAS's
        threads add to theirs)."""
        P = np.asarray(params, float)
        R = rotation_matrix(P[:, :3])  # (K, 3, 3)
        s = P[:, 5, None]
        M = np.empty((2, len(P), 4))
        M[0, :, :3], M[0, :, 3] = s * R[:, 0], P[:, 3]
        M[1, :, :3], M[1, :, 3] = -s * R[:, 1], P[:, 4]  # image y points down
        w = np.concatenate([np.ones((len(P), 1)), P[:, 6:]], axis=1)  # (K, 1 + k)
        X = (M[..., None] * w[None, :, None, :]).reshape(2 * len(P), -1).astype(self.dtype)
        return (X @ self._C).reshape(2, len(P), -1)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self.rows(p).T


class PersonGeometry:
    """One person's two projectors (the model vertices, a warp layout's sample points) and lip contact.

    ``vertices(p)`` ``(n, 2)`` float64 (landmarks, the GL raster path);
    ``samples.rows(p)`` ``(2, N)`` float32, the positions
    :meth:`glaam.warp.base.WarpBackend.sample_at` reads (the search's path);
    ``lips`` the person's :class:`~glaam.candide.lips.LipContact`; ``layout`` the layout given.
    ``layout`` is a :class:`glaam.warp.layout.NormalisedLayout` (duck-typed:
    only its ``barycentric_matrix`` is read here; the compiled search reads its
    ``pixel_vertices`` and ``pixel_weights``, the same non-zeros).
    """

    def __init__(self, model: CandideModel, layout, shape_levels=None):
        self.shape_levels = shape_levels  # the caller's array: compared by identity first
        self.layout = layout
        self.vertices = Projector(model, shape_levels)
        self.samples = Projector(model, shape_levels, weights=layout.barycentric_matrix, dtype=np.float32)
        self.lips = LipContact(model, shape_levels)

    def is_for(self, shape_levels) -> bool:
        """Whether this geometry was built for ``shape_levels``."""
        if self.shape_levels is None or shape_levels is None:
            return self.shape_levels is None and shape_levels is None
        return self.shape_levels is shape_levels or np.array_equal(self.shape_levels, shape_levels)
