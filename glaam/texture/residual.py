"""The per-iteration residual on the CPU, with the projection and the normalisation folded in.

``U r = U (I - X X^T)(n(j) - x)``: the projection is folded into ``U' = U (I
- X X^T)`` once, and the error ``|r|^2 = |d|^2 - |X^T d|^2`` (``d = n(j) -
x``, ``X`` orthonormal) needs only ``X^T d``.  Stacking ``U'`` over ``X^T``
gives the matrix ``A`` of every iteration.

The normalisation ``n(j) = t / sigma`` with ``t = j - m`` (per-channel
means ``m_c``, pooled deviation ``sigma``) is affine in ``j`` once ``m`` and
``sigma`` are known: ``t = Z j`` for the fixed centring ``Z`` (subtract each
channel's mean).  So when every sample is valid (the usual case) one product
with the constant ``A Z`` and a few sums of ``j`` (``e_c`` selects channel
``c``) give everything:

    ``A d = (A Z j) / sigma - A x``,
    ``|d|^2 = |t|^2 / sigma^2 - 2 (j . Z x) / sigma + |x|^2``,
    ``|t|^2 = j . j - sum_c (e_c . j)^2 / N``,  ``sigma^2 = |t|^2 / D + eps``,

with ``A x``, ``Z x`` and ``|x|^2`` computed once: one matrix product and a
few dot products instead of forming ``d``.  With invalid
samples ``d`` is formed explicitly (:meth:`CpuResidual.difference`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from glaam.texture.model import VARIANCE_EPS, TextureModel, expand_valid, normalise_textures


class ResidualConstants(NamedTuple):
    """What every evaluation of :class:`CpuResidual` reads, for a compiled implementation of its formulas.

    Convention: ``A`` and ``stacked`` (``A Z``) ``(P + K, D)`` float32;
    ``sums`` ``(C + 1, D)`` float64 (the channel selectors ``e_c``, then
    ``Z x``); ``A_x`` ``(P + K,)`` float64; ``x`` the mean texture ``(D,)``
    float32; ``x_x = |x|^2``; ``n_params = P``; ``channels = C``.
    """

    A: np.ndarray
    stacked: np.ndarray
    sums: np.ndarray
    A_x: np.ndarray
    x: np.ndarray
    x_x: float
    n_params: int
    channels: int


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
        self._A = np.ascontiguousarray(np.vstack(rows), np.float32)  # A, as the explicit path and GL use it
        self._A.flags.writeable = False
        self._x = texture.mean
        D, channels = texture.dim, (3 if texture.mode == "rgb" else 1)
        selectors = np.zeros((channels, D))
        for c in range(channels):
            selectors[c, c::channels] = 1.0  # textures are pixel-major: (N, 3) flattened
        self._n = D // channels
        A, x = self._A.astype(np.float64), self._x.astype(np.float64)

        def centred(M):  # M Z: subtract from every entry its row's per-channel mean
            return M - (M @ selectors.T / self._n) @ selectors

        self._stacked = np.ascontiguousarray(centred(A), np.float32)
        self._stacked.flags.writeable = False
        # the float64 sums of j as one product: e_c . j for every channel, then Z x . j
        self._sums = np.ascontiguousarray(np.vstack([selectors, centred(x[None])]))
        self._sums.flags.writeable = False
        self._A_x = A @ x
        self._x_x = float(x @ x)
        self._channels = channels

    def constants(self) -> ResidualConstants:
        """The read-only arrays of the formulas above (see :class:`ResidualConstants`)."""
        x = np.ascontiguousarray(self._x, np.float32)
        return ResidualConstants(self._A, self._stacked, self._sums, self._A_x, x, self._x_x, self.n_params,
                                 self._channels)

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
        """``(A d, |d|^2)`` from ``A Z j`` and sums of ``j`` (see the module docstring).

        ``|d|^2`` is a small difference of sums near ``2 D``, so those sums are
        taken in float64 (float32 ones put 2% into an error of 1e-4).
        """
        flat = j.reshape(-1)
        z = self._stacked @ flat
        j64 = flat.astype(np.float64)
        *sums, j_zx = (self._sums @ j64).tolist()
        t_t = float(j64 @ j64) - sum(c * c for c in sums) / self._n
        inv = 1.0 / math.sqrt(t_t / flat.size + VARIANCE_EPS)
        d_d = t_t * inv * inv - 2.0 * j_zx * inv + self._x_x
        return z * inv - self._A_x, d_d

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
