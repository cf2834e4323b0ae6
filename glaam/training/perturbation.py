"""The update matrix by perturbation, as the paper trains it.

Every parameter is perturbed alone, on every training face, by the steps of
a :class:`PerturbationProtocol` (0.01 in [-0.1, 0.1] by default); the
residuals ``r(p + delta e_k)`` give the gradient ``G = dr/dp`` (least-squares
slope over the steps, averaged over faces) and ``U = -pinv(G)``.

Because ``r = (I - X X^T)(n(j) - x)`` is linear in ``n(j)`` given the
eigentextures, ``G = (I - X X^T) H`` with ``H = d n(j) / dp`` the slope of the
*normalised textures* themselves.  So one pass over the faces accumulates
``H`` and the unperturbed textures for the PCA, and ``G`` follows once the
eigentextures are known: the same matrix as perturbing the residuals, without
a second pass over the images.
"""

from __future__ import annotations

import numpy as np

from glaam.activemodel.protocol import PerturbationProtocol
from glaam.candide.model import CandideModel
from glaam.candide.pose import compose, pose_points
from glaam.texture.model import expand_valid, normalise_textures


def perturbed_params(p: np.ndarray, protocol: PerturbationProtocol) -> np.ndarray:
    """``(1 + P * S, P)``: ``p`` itself, then each parameter by each step.

    Row ``1 + k * S + s`` is ``compose(p, deltas[s] * e_k)``.
    """
    P = len(p)
    d = protocol.parameter_deltas(P)
    dp = np.zeros((P, d.shape[1], P))
    dp[np.arange(P), :, np.arange(P)] = d
    return np.concatenate([p[None], compose(p, dp.reshape(-1, P))])


def face_slopes(textures: np.ndarray, valid: np.ndarray, protocol: PerturbationProtocol, n_params: int):
    """One face's part of :class:`GradientAccumulator`: its unperturbed normalised texture
    ``(D,)``, the slopes ``d n(j) / dp`` ``(P, D)`` and where they count ``(P, D)``.

    Convention: ``textures`` ``(1 + P*S, N[, 3])`` and ``valid`` ``(1 + P*S, N)`` the warps at
    :func:`perturbed_params`.
    """
    n = normalise_textures(textures, valid)  # (1 + P*S, D)
    v = expand_valid(valid, n.shape[-1])
    d = protocol.parameter_deltas(n_params)  # (P, S)
    P, S = d.shape
    base, pert = n[0], n[1:].reshape(P, S, -1)
    both = v[0] * v[1:].reshape(P, S, -1)  # a value counts where both warps saw the image
    slope = np.einsum("ps,psd->pd", d, (pert - base) * both) / (d * d).sum(axis=1)[:, None]
    return base, slope, both.min(axis=1)


class GradientAccumulator:
    """Sums per-face slopes ``d n(j) / dp`` and keeps the unperturbed textures."""

    def __init__(self, n_params: int, protocol: PerturbationProtocol):
        self.protocol = protocol
        self.n_params = n_params
        self.slope_sum: np.ndarray | None = None  # (P, D) float64
        self.slope_weight: np.ndarray | None = None  # (P, D) faces contributing per value
        self.textures: list[np.ndarray] = []  # unperturbed n(j), (D,) float32 each
        self.names: list[str] = []

    def add(self, name: str, textures: np.ndarray, valid: np.ndarray) -> None:
        """Add one face's warps for :func:`perturbed_params` ``(1 + P*S, N[, 3])``."""
        self.add_slopes(name, face_slopes(textures, valid, self.protocol, self.n_params))

    def add_slopes(self, name: str, slopes: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Add one face's :func:`face_slopes` (made elsewhere, e.g. in another thread)."""
        base, slope, weight = slopes
        if self.slope_sum is None:
            self.slope_sum = np.zeros(slope.shape)
            self.slope_weight = np.zeros(slope.shape)
        self.slope_sum += slope
        self.slope_weight += weight
        self.textures.append(base.astype(np.float32))
        self.names.append(name)

    @property
    def n_faces(self) -> int:
        return len(self.textures)

    def texture_gradient(self) -> np.ndarray:
        """``H`` ``(D, P)``: mean slope of the normalised texture per parameter."""
        return (self.slope_sum / np.maximum(self.slope_weight, 1.0)).T


def update_matrix(G: np.ndarray, ridge: float = 0.0) -> np.ndarray:
    """``U = -pinv(G)`` (``ridge = 0``, the paper), or its ridge-regularised form, ``(P, D)``.

    With ``ridge > 0``: ``U = -N^-1 (Gn^T Gn + ridge I)^-1 Gn^T`` where ``Gn =
    G N^-1`` has unit columns (``N`` their norms).  Scaling the columns first
    makes the ridge shrink every parameter alike (by ``1 / (1 + ridge)`` for
    independent ones) instead of wiping out those with weak gradients, such
    as the action units; what it does suppress is the noise of nearly
    collinear columns, which the plain pseudo-inverse amplifies when a
    texture model spans many people.
    """
    if ridge <= 0:
        return -np.linalg.pinv(G, rcond=1e-6)
    norms = np.linalg.norm(G, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Gn = G / norms
    return -np.linalg.solve(Gn.T @ Gn + ridge * np.eye(G.shape[1]), Gn.T) / norms[:, None]


def face_vertices(model: CandideModel, params: np.ndarray, shape_levels: np.ndarray) -> np.ndarray:
    """Projected vertices ``(K, n, 2)`` for parameter rows ``(K, P)``."""
    return pose_points(model.shape(params[:, 6:], shape_levels), params)[..., :2]
