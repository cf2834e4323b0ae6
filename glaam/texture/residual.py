"""The per-iteration residual on the CPU, with the projection and the normalisation folded in.

``U r = U (I - X X^T)(n(j) - x)``: the projection is folded into ``U' = U (I
- X X^T)`` once, and the error ``|r|^2 = |d|^2 - |X^T d|^2`` (``d = n(j) -
x``, ``X`` orthonormal) needs only ``X^T d``.  Stacking ``U'`` over ``X^T``
gives the matrix ``A`` of every iteration.

The normalisation ``n(j) = (j - m) / sigma`` (per-channel means ``m_c``,
pooled deviation ``sigma``) is affine in ``j`` once ``m`` and ``sigma`` are
known, and both follow from sums of ``j``.  So when every sample is valid
(the usual case) one product with ``[A; x; e_c]`` (``e_c`` selecting channel
``c``) and ``j . j`` give everything:

    ``A d = (A j - sum_c m_c A e_c) / sigma - A x``,
    ``|d|^2 = |t|^2 / sigma^2 - 2 (t . x) / sigma + |x|^2``,
    ``|t|^2 = j . j - N sum_c m_c^2``,  ``t . x = j . x - sum_c m_c (e_c . x)``,

with the constant ``A e_c``, ``A x``, ``e_c . x`` and ``|x|^2`` computed
once: two products with ``j`` and a few operations on ``P + K`` numbers
instead of forming ``d``.  With invalid samples ``d`` is formed explicitly
(:meth:`CpuResidual.difference`).
"""

from __future__ import annotations

import numpy as np

from glaam.texture.model import VARIANCE_EPS, TextureModel, expand_valid, normalise_textures


class CpuResidual:
    """``(dp, error)`` of a warped texture, NumPy implementation.

    Convention: ``j`` ``(N,)`` / ``(N, 3)`` float32 in [0, 1] with validity
    ``(N,)`` (as the warp backends return them); ``dp`` ``(P,)`` in the
    units of :func:`glaam.candide.pose.compose` (None without an update
    matrix); ``error`` = ``|r|^2 / D``.
    """

    name = "cpu"

    def __init__(self, texture: TextureModel, update: np.ndarray | None = None):
        self.texture = texture
        X = texture.components.astype(np.float64)
        rows = [X.T]
        self.n_params = 0
        if update is not None:
            U = np.asarray(update, np.float64)
            rows.insert(0, U - (U @ X) @ X.T)
            self.n_params = U.shape[0]
        x = texture.mean.astype(np.float64)
        D = texture.dim
        channels = 3 if texture.mode == "rgb" else 1
        selectors = np.zeros((channels, D))
        for c in range(channels):
            selectors[c, c::channels] = 1.0  # textures are pixel-major: (N, 3) flattened
        self._channels, self._n = channels, D // channels
        stacked = np.ascontiguousarray(np.vstack(rows + [x[None], selectors]), np.float32)
        stacked.flags.writeable = False
        self._stacked = stacked
        self._rows = len(stacked) - 1 - channels  # the rows of A
        self._A = stacked[: self._rows]  # a contiguous view
        A = self._A.astype(np.float64)  # the float32 matrix, exactly
        x32 = stacked[self._rows].astype(np.float64)
        self._A_selectors = A @ selectors.T  # (P + K, C)
        self._A_x = A @ x32
        self._selectors_x = selectors @ x32  # (C,)
        self._x_x = float(x32 @ x32)
        self._x = texture.mean

    def __call__(self, j: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray | None, float]:
        if valid.all():
            y, d_d = self._all_valid(j)
        else:
            d = self.difference(j, valid)
            y = (self._A @ d).astype(np.float64)
            d_d = float(d @ d)
        xi = y[self.n_params:]
        error = (d_d - float(xi @ xi)) / self.texture.dim
        return (y[: self.n_params] if self.n_params else None), max(error, 0.0)

    def _all_valid(self, j: np.ndarray) -> tuple[np.ndarray, float]:
        """``(A d, |d|^2)`` from ``[A; x; e_c] j`` and ``j . j`` (see the module docstring)."""
        flat = j.reshape(-1)
        z = (self._stacked @ flat).astype(np.float64)
        jj = float(flat @ flat)
        k, n = self._rows, self._n
        if self._channels == 1:
            m = z[k + 1] / n
            t_t = jj - n * m * m
            t_x = z[k] - m * self._selectors_x[0]
            inv = 1.0 / np.sqrt(t_t / flat.size + VARIANCE_EPS)
            y = z[:k] * inv - (self._A_selectors[:, 0] * (m * inv) + self._A_x)
        else:
            m = z[k + 1:] / n
            t_t = jj - n * float(m @ m)
            t_x = z[k] - float(m @ self._selectors_x)
            inv = 1.0 / np.sqrt(t_t / flat.size + VARIANCE_EPS)
            y = (z[:k] - self._A_selectors @ m) * inv - self._A_x
        d_d = t_t * inv * inv - 2.0 * t_x * inv + self._x_x
        return y, d_d

    @property
    def matrix(self) -> np.ndarray:
        """``[U (I - X X^T); X^T]``, ``(P + K, D)`` float32, read-only: what each call multiplies."""
        return self._A

    # the two halves of one search iteration, as the search times them
    def sample(self, backend, p: np.ndarray, geometry) -> tuple[np.ndarray, np.ndarray]:
        """``(j, valid)`` at ``p``: the backend samples at ``geometry.samples.rows(p)``.

        ``geometry``: a :class:`glaam.candide.projector.PersonGeometry`.
        """
        if backend.samples_positions:
            return backend.sample_at(geometry.samples.rows(p))
        return backend.warp(geometry.vertices(p))

    def solve(self, sampled) -> tuple[np.ndarray | None, float]:
        return self(*sampled)

    def difference(self, j: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """``d = n(j) - x`` with invalid samples zeroed, ``(D,)`` float32."""
        d = normalise_textures(j, valid) - self._x
        return d * expand_valid(valid, d.shape[-1])
