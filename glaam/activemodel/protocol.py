"""How an update matrix was learned: the perturbation steps, stored with the model.

The model file records the protocol so that a model can be retrained, or its
update matrix compared, under the same steps; training
(:mod:`glaam.training.perturbation`) applies it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class PerturbationProtocol:
    """Steps ``delta`` applied to each parameter (units of the local ``dp``)."""

    step: float = 0.01
    limit: float = 0.1
    #: the action units' steps are these times the pose steps (1: the paper)
    action_unit_scale: float = 1.0

    @property
    def deltas(self) -> np.ndarray:
        n = int(round(self.limit / self.step))
        d = np.arange(-n, n + 1) * self.step
        return d[d != 0]

    def parameter_deltas(self, n_params: int) -> np.ndarray:
        """``(P, S)``: the steps of each parameter (pose first, then action units)."""
        scale = np.where(np.arange(n_params) < 6, 1.0, self.action_unit_scale)
        return scale[:, None] * self.deltas[None, :]

    def to_json(self) -> dict:
        return asdict(self)
