"""Normalised textures, their mean and eigentextures (PCA by SVD).

Convention (texture vectors):
    A warped texture ``j`` (``(N,)`` gray or ``(N, 3)`` RGB, float32 in
    [0, 1], see :mod:`glaam.warp.base`) is flattened pixel-major to ``D = N``
    or ``D = 3 N`` values.  Photometric normalisation (:func:`normalise_textures`)
    removes the DC level (per colour channel) and divides by the standard
    deviation over all valid values, so ``n(j)`` has zero mean and unit
    variance: a change of camera gain, offset or white balance leaves it
    unchanged and cannot look like motion.  Invalid (off-frame) samples are
    left out of both statistics and set to 0, the normalised mean level.
    The mean texture ``x`` ``(D,)`` and eigentextures ``X`` ``(D, K)``
    (orthonormal columns) live in this normalised space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glaam.errors import GlaamError

#: added to the variance in n(j), so a flat texture normalises to zeros, not NaNs
VARIANCE_EPS = 1e-6


def normalise_textures(j: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """``n(j)``: zero DC per channel, unit variance, ``float32`` ``(..., D)``.

    Accepts ``(..., N)`` gray or ``(..., N, 3)`` RGB textures with validity
    ``(..., N)``; returns the flattened normalised vectors.

    >>> n = normalise_textures(np.array([0.2, 0.4, 0.6, 0.8], np.float32))
    >>> [round(float(v), 3) for v in n], round(float(n.std()), 3)
    ([-1.342, -0.447, 0.447, 1.342], 1.0)
    """
    j = np.asarray(j, np.float32)
    rgb = j.ndim >= 2 and j.shape[-1] == 3  # N is never 3: a trailing 3 is the colour axis
    t = j if rgb else j[..., None]  # (..., N, C)
    if valid is None:
        w = np.ones(t.shape[:-1] + (1,), np.float32)
    else:
        w = np.asarray(valid, np.float32)[..., None]
    count = np.maximum(w.sum(axis=-2, keepdims=True), 1.0)  # (..., 1, 1)
    mean = (t * w).sum(axis=-2, keepdims=True) / count  # per channel
    d = (t - mean) * w
    var = (d * d).sum(axis=(-2, -1), keepdims=True) / (count * t.shape[-1])
    n = d / np.sqrt(var + VARIANCE_EPS)
    return n.reshape(n.shape[:-2] + (-1,))


@dataclass(frozen=True)
class TextureModel:
    """Mean texture and eigentextures in the normalised space.

    Attributes:
        mode: "gray" or "rgb".
        mean: ``x``, ``(D,)`` float32.
        components: ``X``, ``(D, K)`` float32, orthonormal columns.
        variances: ``(K,)`` variance of the training textures along each.
        total_variance: summed variance of the training textures about ``x``.
    """

    mode: str
    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray
    total_variance: float

    @property
    def dim(self) -> int:
        return self.mean.shape[0]

    @property
    def n_components(self) -> int:
        return self.components.shape[1]

    @property
    def variance_kept(self) -> float:
        return float(self.variances.sum() / self.total_variance) if self.total_variance > 0 else 1.0

    @classmethod
    def fit(cls, normalised: np.ndarray, mode: str, components: int | float = 0.95) -> "TextureModel":
        """PCA of normalised training textures ``(M, D)``.

        ``components``: an int keeps that many eigentextures; a float in
        (0, 1] keeps the fewest that explain that fraction of the variance.
        """
        t = np.asarray(normalised, np.float64)
        if t.ndim != 2 or len(t) < 2:
            raise GlaamError(f"need at least two training textures, got {len(t)}")
        mean = t.mean(axis=0)
        var, vt = _principal_axes(t - mean)
        total = float(var.sum())
        if isinstance(components, float):
            if not 0.0 < components <= 1.0:
                raise GlaamError(f"variance fraction must be in (0, 1], got {components}")
            k = int(np.searchsorted(np.cumsum(var) / total, components - 1e-12) + 1)
        else:
            k = int(components)
            if k < 0:
                raise GlaamError(f"number of components must be >= 0, got {k}")
        k = min(k, len(var))
        return cls(
            mode=mode,
            mean=mean.astype(np.float32),
            components=np.ascontiguousarray(vt[:k].T, np.float32),
            variances=var[:k].astype(np.float64),
            total_variance=total,
        )

    def project_out(self, d: np.ndarray) -> np.ndarray:
        """``(I - X X^T) d`` for ``d`` ``(..., D)``: the part the eigentextures cannot explain."""
        X = self.components
        return d - (d @ X) @ X.T

    def residual(self, j: np.ndarray, valid: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """``r = n(j) - x(p)`` with ``x(p) = x + X X^T (n(j) - x)`` and error ``mean(r^2)``.

        The error is the squared norm divided by ``D`` so that it reads as a
        mean squared residual per value (normalised units), whatever the mode.
        Invalid samples do not count.
        """
        d = normalise_textures(j, valid) - self.mean
        if valid is not None:
            d = d * expand_valid(valid, self.dim)
        r = self.project_out(d)
        return r, float(r @ r) / self.dim


def _principal_axes(centred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Variances (descending) and unit principal axes (rows) of ``centred`` ``(M, D)``.

    The SVD's right singular vectors, computed from the smaller of the two
    Gram matrices (``M x M`` when there are fewer textures than values, as
    usual): the same axes, several times faster than the SVD here.
    """
    m = len(centred)
    if m <= centred.shape[1]:
        evals, evecs = np.linalg.eigh(centred @ centred.T)
        order = np.argsort(evals)[::-1]
        evals = np.clip(evals[order], 0.0, None)
        keep = evals > evals[0] * 1e-12 if evals[0] > 0 else np.zeros(m, bool)
        axes = (evecs[:, order[keep]].T @ centred) / np.sqrt(evals[keep])[:, None]
        var = evals[keep]
    else:
        evals, evecs = np.linalg.eigh(centred.T @ centred)
        order = np.argsort(evals)[::-1]
        var, axes = np.clip(evals[order], 0.0, None), evecs[:, order].T
    return var / (m - 1), axes


def expand_valid(valid: np.ndarray, dim: int) -> np.ndarray:
    """Validity ``(..., N)`` as a ``(..., D)`` float mask."""
    valid = np.asarray(valid, np.float32)
    c = dim // valid.shape[-1]
    return np.repeat(valid, c, axis=-1) if c > 1 else valid
