"""Lip contact: the inner lips of the model may touch but never pass through each other.

CANDIDE-3's closed neutral mouth puts each upper inner-lip vertex on its
lower partner.  The action units move them apart (jaw drop) but also
together: a negative jaw drop or upper-lip raiser pushes one lip through the
other, which no face can do.  Left free, the search used that: with the lips
pressed together it crossed the mesh's lips by a varying amount, so the
tracked inner-lip opening of a closed mouth swung instead of resting at 0
(on GRID lwbsza the opening's correlation with the reference was -0.67,
0.75 with each keypoint's mean offset removed; measured with
``benchmarks/real_clips.py --bootstrap``).

For each pair the opening, in model units along the model's y axis (up),
is affine in the action units ``a``::

    o_k(a) = (g_u - g_l)_y + (S_u - S_l)_y . a        (g: the person's shape, S: the AU basis)

and contact means ``o_k(a) >= 0`` for every pair.  :meth:`LipContact.project`
moves ``a`` onto the contact of the pair whose constraint is violated most,
and repeats until none is (one or two steps: the pairs' rows are nearly
parallel), by the move that displaces the mesh the least: the smallest sum
of squared vertex displacements ``|S da|^2``, not the smallest change of
the levels.  The difference matters: per unit of opening the jaw drop's row
is four times the upper-lip raiser's, so the smallest change of levels
opens the jaw whenever the search presses the upper lip down, and on GRID
bbaf2n that opened the mesh's mouth by up to 25 pixels over a closed one;
the smallest mesh motion raises the upper lip instead (mostly the
upper-lip raiser, a quarter as much jaw drop) and keeps the mouth closed.
The pose never enters: the constraint lives in model coordinates.

Convention: ``p`` ``(6 + k,)`` as :mod:`glaam.candide.pose` (only
``p[6:]``, the action-unit levels, is read or changed); openings in CANDIDE
model units, positive when open.
"""

from __future__ import annotations

import numpy as np

from glaam.candide.model import CandideModel
from glaam.candide.pose import N_POSE

#: ``(upper, lower)`` inner-lip vertices that meet in the closed mouth (the
#: CANDIDE-3 report's vertex table): the middle points of the inner lip
#: contours (MPEG-4 FFP 2.2 and 2.3), then the midpoints towards the left
#: (FFP 2.5) and right (FFP 2.4) inner corners.
INNER_LIP_PAIRS = ((87, 40), (81, 83), (82, 84))
#: Openings down to minus this (model units, about 1e-7 pixels) count as touching: one
#: step onto one pair leaves the nearly parallel others at rounding-error overlaps
TOUCH = 1e-9


class LipContact:
    """The half-spaces ``o_k(a) >= 0`` of one person's inner-lip pairs.

    >>> from glaam.candide.locate import load_default_model
    >>> model = load_default_model()
    >>> lips = LipContact(model)
    >>> p = np.zeros(6 + model.n_action_units)
    >>> p[6 + model.action_unit_keys.index("jaw_drop")] = -0.5    # the chin through the upper lip
    >>> bool(lips.opening(p).min() < 0), bool(abs(lips.opening(lips.project(p)).min()) < 1e-12)
    (True, True)
    >>> q = p.copy(); q[6 + model.action_unit_keys.index("jaw_drop")] = 0.5    # an open mouth stays
    >>> lips.project(q) is q
    True
    """

    def __init__(self, model: CandideModel, shape_levels=None, pairs=INNER_LIP_PAIRS):
        g = model.person_shape(shape_levels)
        S = model.action_basis  # (n, 3, k)
        upper, lower = (list(v) for v in zip(*pairs))
        self._rows = np.ascontiguousarray(S[upper, 1] - S[lower, 1])  # (pairs, k)
        self._rest = g[upper, 1] - g[lower, 1]  # (pairs,)
        # the least-mesh-motion move onto o_k = 0 is -o_k d_k / (r_k . d_k) with d_k = M^-1 r_k,
        # M = S^T S over every vertex coordinate
        metric = np.einsum("nck,ncl->kl", S, S)
        directions = np.linalg.solve(metric, self._rows.T).T  # (pairs, k)
        gains = np.einsum("ij,ij->i", self._rows, directions)  # r_k . d_k
        moves = gains > 0  # pairs the action units can open or close
        self._movable = [int(k) for k in np.flatnonzero(moves)]
        steps = directions / np.where(moves, gains, 1.0)[:, None]  # level changes per unit overlap
        # for project's Python path: pair k's move as (index into p, change) for the levels it
        # changes, and how much it opens every pair (row j . step k)
        self._steps = [[(N_POSE + int(c), float(st[c])) for c in np.flatnonzero(st)] for st in steps]
        self._coupling = (steps @ self._rows.T).tolist()
        self._arrays = (self._rest.copy(), self._rows.copy(), np.ascontiguousarray(steps),
                        np.array(self._coupling), moves.copy())

    def arrays(self) -> tuple[np.ndarray, ...]:
        """``(rest, rows, steps, coupling, movable)``: :meth:`project`'s constants as arrays.

        ``rest`` ``(pairs,)`` and ``rows`` ``(pairs, k)`` give the openings
        ``rest + rows @ p[6:]``; ``steps`` ``(pairs, k)`` the level change per
        unit of pair ``i``'s overlap; ``coupling`` ``(pairs, pairs)`` how much
        that step opens every pair; ``movable`` ``(pairs,)`` bool.  For a
        compiled implementation of :meth:`project`.
        """
        return self._arrays

    def opening(self, p: np.ndarray) -> np.ndarray:
        """``(pairs,)`` openings ``o_k`` at ``p``, model units."""
        return self._rest + self._rows @ np.asarray(p, float)[N_POSE:]

    def project(self, p: np.ndarray) -> np.ndarray:
        """``p`` itself when the lips do not cross, else a copy with the action units moved onto contact.

        ``p``: a float ``ndarray``.  Called once per search iteration, and a
        closed mouth crosses on about every other step, so after the one
        :meth:`opening` that tests ``p`` the moves work on Python floats: each step
        updates the few levels it changes and, through the pairs' fixed
        coupling, the openings (NumPy per-call overhead made that path 20 us).
        """
        o = self.opening(p).tolist()
        if min(o) >= -TOUCH or not self._movable:
            return p
        q = p.copy()
        for _ in range(2 * len(o)):  # nearly parallel rows need one or two steps; this bounds any other case
            k = min(self._movable, key=o.__getitem__)
            overlap = o[k]
            if overlap >= -TOUCH:
                break
            for i, step in self._steps[k]:
                q[i] -= overlap * step
            o = [oj - overlap * c for oj, c in zip(o, self._coupling[k])]
        return q
