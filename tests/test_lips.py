"""glaam.candide.lips: the inner lips touch but do not cross."""

import numpy as np

from glaam.candide.lips import INNER_LIP_PAIRS, TOUCH, LipContact
from glaam.candide.pose import N_POSE
from glaam.synth.motion import default_motion


def test_pairs_meet_in_the_closed_neutral_mouth_and_jaw_drop_opens_them(candide):
    s = candide.standard_shape
    for upper, lower in INNER_LIP_PAIRS:
        assert np.allclose(s[upper], s[lower])
    lips = LipContact(candide)
    p = np.zeros(N_POSE + candide.n_action_units)
    assert np.allclose(lips.opening(p), 0.0)
    p[N_POSE + candide.action_unit_keys.index("jaw_drop")] = 1.0
    assert np.all(lips.opening(p) > 0.1)  # model units: a clearly open mouth


def test_project_moves_only_crossed_lips_and_the_mesh_the_least(candide):
    lips = LipContact(candide)
    S = candide.action_basis
    rng = np.random.default_rng(0)
    crossed = 0
    for _ in range(200):
        p = np.r_[rng.uniform(-0.5, 0.5, 3), 320.0, 240.0, 150.0, rng.uniform(-2.0, 2.5, candide.n_action_units)]
        q = lips.project(p)
        o = lips.opening(p)
        if o.min() >= -TOUCH:
            assert q is p
            continue
        crossed += 1
        assert np.array_equal(q[:N_POSE], p[:N_POSE])  # the pose is never touched
        assert -TOUCH <= lips.opening(q).min() < 1e-12  # just touching
        # close to the least mesh motion |S da|: no less than the least motion onto
        # the most violated pair alone (a lower bound for all three), at most 5% more
        k = int(np.argmin(o))
        row, step = lips._rows[k], q[N_POSE:] - p[N_POSE:]
        metric = np.einsum("nck,ncl->kl", S, S)
        bound = -o[k] / np.sqrt(row @ np.linalg.solve(metric, row))
        motion = np.linalg.norm(S @ step)
        assert bound - 1e-12 <= motion <= 1.05 * bound
    assert 30 < crossed < 170  # both cases were exercised


def test_synthetic_motion_never_crosses_the_lips(candide):
    lips = LipContact(candide)
    motion = default_motion(600, (640, 480), 150.0, candide.action_unit_keys)
    assert min(lips.opening(p).min() for p in motion) >= 0.0
    # and it still closes the mouth: the neutral frames have the lips touching
    assert np.isclose(min(lips.opening(p).min() for p in motion), 0.0)
