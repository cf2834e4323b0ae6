"""The CANDIDE-3 face as glaam uses it: standard shape, action units, shape units.

Convention (CANDIDE model units):
    Shapes are ``float64`` ``(113, 3)`` arrays of vertex positions with the
    model's axes: ``x`` to the viewer's right (the face's left), ``y`` up,
    ``z`` towards the viewer; the neutral face spans about x in [-0.61,
    0.61], y in [-0.85, 1.06].  Action-unit and shape-unit levels are
    dimensionless activations; level 1 displaces each listed vertex by the
    vector in the file.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from glaam.candide.wfm import Deformation, Wireframe, read_wfm
from glaam.errors import GlaamError

#: The paper's six action units, as keys (see :func:`unit_key`).
DEFAULT_ACTION_UNITS = (
    "jaw_drop",
    "lip_stretcher",
    "lip_corner_depressor",
    "upper_lip_raiser",
    "brow_lowerer",
    "outer_brow_raiser",
)


def unit_key(name: str) -> str:
    """A stable snake-case key for a unit name as written in the wfm file.

    Drops the ``AUVn`` prefix and a trailing ``(AU..)`` note; FAP units keep
    their number.

    >>> unit_key("AUV2   Lip stretcher (AU20)")
    'lip_stretcher'
    >>> unit_key("FAP 3 open_jaw"), unit_key("FAP10 raise_b_lip_lm")
    ('fap3_open_jaw', 'fap10_raise_b_lip_lm')
    """
    s = name.strip().lower()
    s = re.sub(r"\(.*?\)", " ", s)
    s = re.sub(r"^auv\d+\s+", "", s)
    s = re.sub(r"^fap\s*(\d+)", r"fap\1", s)
    return re.sub(r"[^a-z0-9]+", "_", s).strip("_")


def _basis(units: tuple[Deformation, ...], n_vertices: int) -> np.ndarray:
    """Stack units into a ``(n_vertices, 3, k)`` displacement basis."""
    if not units:
        return np.zeros((n_vertices, 3, 0))
    return np.stack([u.dense(n_vertices) for u in units], axis=-1)


@dataclass(frozen=True, eq=False)  # identity equality: hashable, usable as a cache key
class CandideModel:
    """CANDIDE-3 with a chosen set of action units as deformation parameters.

    ``shape(sigma, shape_levels)`` is ``s + S_shape @ shape_levels + S @
    sigma``, the deformed (but not yet posed) geometry of eq. (1).
    """

    wireframe: Wireframe
    action_unit_keys: tuple[str, ...] = DEFAULT_ACTION_UNITS

    def __post_init__(self):
        keys = self.all_unit_keys
        missing = [k for k in self.action_unit_keys if k not in keys]
        if missing:
            raise GlaamError(
                f"{self.wireframe.source}: no animation unit named {', '.join(missing)}; "
                f"available: {', '.join(keys)}"
            )

    @classmethod
    def from_file(cls, path, action_units=DEFAULT_ACTION_UNITS) -> "CandideModel":
        return cls(read_wfm(path), tuple(action_units))

    @cached_property
    def edges(self) -> np.ndarray:
        """The unique triangle edges of the wireframe, ``(E, 2)`` ``int64`` vertex indices."""
        f = np.asarray(self.wireframe.faces, np.int64)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        return np.unique(e, axis=0)

    @property
    def n_vertices(self) -> int:
        return self.wireframe.n_vertices

    @property
    def standard_shape(self) -> np.ndarray:
        """The neutral CANDIDE-3 shape ``s``, ``(n, 3)``."""
        return self.wireframe.vertices

    @cached_property
    def all_unit_keys(self) -> tuple[str, ...]:
        return tuple(unit_key(u.name) for u in self.wireframe.animation_units)

    @cached_property
    def action_units(self) -> tuple[Deformation, ...]:
        """The selected animation units, in parameter order."""
        by_key = dict(zip(self.all_unit_keys, self.wireframe.animation_units))
        return tuple(by_key[k] for k in self.action_unit_keys)

    @cached_property
    def action_basis(self) -> np.ndarray:
        """``S`` of eq. (1): ``(n, 3, n_action_units)``."""
        return _basis(self.action_units, self.n_vertices)

    @cached_property
    def shape_basis(self) -> np.ndarray:
        """All shape units: ``(n, 3, n_shape_units)``."""
        return _basis(self.wireframe.shape_units, self.n_vertices)

    @cached_property
    def shape_unit_keys(self) -> tuple[str, ...]:
        return tuple(unit_key(u.name) for u in self.wireframe.shape_units)

    @property
    def n_action_units(self) -> int:
        return len(self.action_unit_keys)

    @property
    def n_shape_units(self) -> int:
        return len(self.wireframe.shape_units)

    def person_shape(self, shape_levels: np.ndarray | None = None) -> np.ndarray:
        """The standard shape adapted to a person by shape-unit levels, ``(n, 3)``."""
        if shape_levels is None:
            return self.standard_shape
        return self.standard_shape + self.shape_basis @ np.asarray(shape_levels, float)

    def shape(self, sigma, shape_levels=None) -> np.ndarray:
        """``s + S sigma`` (with the person's shape units), ``(n, 3)``.

        ``sigma`` may carry leading batch dimensions: ``(..., k)`` gives
        ``(..., n, 3)``.
        """
        sigma = np.asarray(sigma, float)
        n = self.n_vertices
        flat = self.action_basis.reshape(n * 3, -1)  # (3n, k): one matmul for any batch
        return self.person_shape(shape_levels) + (sigma @ flat.T).reshape(sigma.shape[:-1] + (n, 3))
