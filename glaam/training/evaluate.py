"""How well one update step ``dp = U r`` undoes a known perturbation."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.candide.pose import compose
from glaam.texture.residual import CpuResidual
from glaam.training.faces import FaceSource
from glaam.training.trainer import warp_face
from glaam.warp.base import WarpBackend


def one_step_reduction(model: CandideModel, active: ActiveModel, backend: WarpBackend,
                       sources: Iterable[FaceSource], deltas=(-0.1, -0.05, 0.05, 0.1)) -> np.ndarray:
    """Fraction of each single-parameter perturbation removed by one step.

    For each face, parameter ``k`` and step ``delta``: perturb the truth by
    ``delta e_k``, predict ``dp`` from the residual there, and score
    ``1 - |delta + dp_k| / |delta|`` (1 = undone exactly, 0 = no help,
    negative = worse).  Returns ``(faces, P, len(deltas))``.
    """
    residual = CpuResidual(active.texture, active.update)
    P = active.n_params
    deltas = np.asarray(deltas, float)
    dp = np.zeros((P, len(deltas), P))
    dp[np.arange(P), :, np.arange(P)] = deltas
    scores = []
    for src in sources:
        face = src.load(active.mode)
        tex, valid = warp_face(model, backend, face, lambda p: compose(p, dp.reshape(-1, P)))
        pred = np.array([residual(t, v)[0] for t, v in zip(tex, valid)]).reshape(P, len(deltas), P)
        k = np.arange(P)
        remaining = deltas[None, :] + pred[k, :, k]
        scores.append(1.0 - np.abs(remaining) / np.abs(deltas)[None, :])
    return np.array(scores)
