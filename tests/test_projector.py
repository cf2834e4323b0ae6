"""The per-person projector: eq. (1) for the vertices, and for the warp layout's sample points."""

import numpy as np

from glaam.candide import pose_points
from glaam.candide.projector import PersonGeometry, Projector
from glaam.warp import NormalisedLayout


def _random_params(candide, rng):
    p = np.zeros(6 + candide.n_action_units)
    p[:3] = rng.uniform(-0.6, 0.6, 3)
    p[3:6] = rng.uniform(50, 600), rng.uniform(50, 400), rng.uniform(20, 300)
    p[6:] = rng.uniform(-1.5, 2.0, candide.n_action_units)
    return p


def test_vertices_are_eq1_for_a_person(candide):
    rng = np.random.default_rng(4)
    levels = rng.uniform(-0.5, 0.5, len(candide.shape_unit_keys))
    proj = Projector(candide, levels)
    for _ in range(10):
        p = _random_params(candide, rng)
        exact = pose_points(candide.shape(p[6:], levels), p)[:, :2]
        np.testing.assert_allclose(proj(p), exact, atol=1e-9)
        np.testing.assert_allclose(proj.rows(p), exact.T, atol=1e-9)


def test_sample_points_are_the_layout_combinations_of_the_vertices(candide):
    """Projecting the barycentric combinations equals combining the projected vertices."""
    layout = NormalisedLayout(candide)
    rng = np.random.default_rng(5)
    levels = rng.uniform(-0.5, 0.5, len(candide.shape_unit_keys))
    geometry = PersonGeometry(candide, layout, levels)
    assert geometry.samples.dtype == np.float32 and geometry.samples.n_points == layout.n_pixels
    for _ in range(10):
        p = _random_params(candide, rng)
        rows = geometry.samples.rows(p)
        assert rows.shape == (2, layout.n_pixels) and rows.dtype == np.float32
        expected = layout.source_coords(geometry.vertices(p)).T
        np.testing.assert_allclose(rows, expected, atol=1e-4 * max(p[3:6]))  # float32 pixels


def test_rows_of_many_parameter_rows_are_each_rows(candide):
    """``rows_many`` (one product for a batch, what training samples at) gives each row's
    ``rows`` to float32 rounding (1e-4 of the largest pixel value): x planes, then y."""
    layout = NormalisedLayout(candide)
    rng = np.random.default_rng(6)
    levels = rng.uniform(-0.5, 0.5, len(candide.shape_unit_keys))
    samples = PersonGeometry(candide, layout, levels).samples
    params = np.stack([_random_params(candide, rng) for _ in range(9)])
    many = samples.rows_many(params)
    assert many.shape == (2, 9, layout.n_pixels) and many.dtype == np.float32
    assert many[0].flags.c_contiguous and many[1].flags.c_contiguous
    for k, p in enumerate(params):
        np.testing.assert_allclose(many[:, k], samples.rows(p), atol=1e-4 * max(p[3:6]))


def test_barycentric_rows_sum_to_one(candide):
    B = NormalisedLayout(candide).barycentric_matrix
    np.testing.assert_allclose(B.sum(axis=1), 1.0, atol=1e-6)
    assert ((B > 0).sum(axis=1) <= 3).all() and not B.flags.writeable


def test_geometry_knows_its_person(candide):
    layout = NormalisedLayout(candide)
    levels = np.zeros(len(candide.shape_unit_keys))
    g = PersonGeometry(candide, layout, levels)
    assert g.is_for(levels) and g.is_for(levels.copy())
    other = levels.copy()
    other[0] = 0.1
    assert not g.is_for(other) and not g.is_for(None)
    assert PersonGeometry(candide, layout).is_for(None)


def test_nan_parameters_give_nan_points(candide):
    """No exception on the search path: the tracker's plausibility test catches NaN."""
    p = np.full(6 + candide.n_action_units, np.nan)
    assert np.isnan(Projector(candide)(p)).all()
