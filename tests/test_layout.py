"""The 40x42 normalised frame: geometry, ownership, hidden triangles."""

import numpy as np
import pytest

from glaam.candide import pose_points
from glaam.warp.layout import HEIGHT, WIDTH, NormalisedLayout, barycentric


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


def test_standard_shape_fills_the_frame(layout):
    v = layout.vertices
    assert v[:, 0].min() == pytest.approx(0.25) and v[:, 0].max() == pytest.approx(WIDTH - 1.25)
    assert v[:, 1].min() == pytest.approx(0.25) and v[:, 1].max() == pytest.approx(HEIGHT - 1.25)
    assert layout.mask.shape == (HEIGHT, WIDTH)
    # forehead (vertex 0, the top) is at the top row, chin (vertex 10) at the bottom
    assert v[0, 1] < v[10, 1]


def test_p0_reproduces_the_standard_shape(candide, layout):
    p0 = np.zeros(6 + candide.n_action_units)
    p0[5] = 1.0
    q = pose_points(candide.shape(p0[6:]), p0)
    s = candide.standard_shape
    np.testing.assert_array_equal(q, np.column_stack([s[:, 0], -s[:, 1], s[:, 2]]))
    # and the normalised frame is that shape under a fixed axis-aligned affine map
    c = layout.model_to_normalised(s[:, :2])
    np.testing.assert_allclose(c, layout.vertices)


def test_every_masked_pixel_is_owned_by_the_front_triangle(candide, layout):
    faces = candide.wireframe.faces
    rows, cols = np.nonzero(layout.mask)
    centres = np.column_stack([cols, rows]).astype(float)
    owner_z = np.einsum("pk,pk->p", layout.pixel_weights, layout.depth[layout.pixel_vertices])
    for tri in faces:
        bary = barycentric(layout.vertices[tri], centres)
        if bary is None:
            continue
        inside = (bary > 1e-6).all(axis=1)
        z = bary @ layout.depth[tri]
        assert np.all(z[inside] <= owner_z[inside] + 1e-9)
    # weights reproduce the pixel centre
    np.testing.assert_allclose(layout.source_coords(layout.vertices), centres, atol=1e-9)
    # and every pixel centre inside a triangle is owned (each triangle is tested on its bounding box)
    rr, cc = np.mgrid[0:layout.height, 0:layout.width]
    every = np.column_stack([cc.ravel(), rr.ravel()]).astype(float)
    covered = np.zeros(len(every), bool)
    for tri in faces:
        bary = barycentric(layout.vertices[tri], every)
        if bary is not None:
            covered |= (bary > 1e-6).all(axis=1)
    assert covered.any() and layout.mask.ravel()[covered].all()


def test_hidden_eyeball_triangles_are_dropped(candide, layout):
    # faces 168..183 are the eyeball and pupil surfaces added in CANDIDE 3.1.4
    eyeballs = set(range(168, len(candide.wireframe.faces)))
    assert eyeballs and eyeballs.isdisjoint(layout.triangle_ids.tolist())
    # moving vertices that only hidden triangles use cannot change any sample
    used = set(layout.pixel_vertices.ravel().tolist())
    hidden_only = sorted(set(candide.wireframe.faces[sorted(eyeballs)].ravel().tolist()) - used)
    moved = layout.vertices.copy()
    moved[hidden_only] += 5.0
    np.testing.assert_array_equal(layout.source_coords(moved), layout.source_coords(layout.vertices))


def test_to_image_round_trip(layout):
    rng = np.random.default_rng(1)
    g = rng.random(layout.n_pixels)
    img = layout.to_image(g)
    assert img.shape == (HEIGHT, WIDTH)
    np.testing.assert_array_equal(img[layout.mask], g)
    assert (img[~layout.mask] == 0).all()
    rgb = rng.random((2, layout.n_pixels, 3))
    np.testing.assert_array_equal(layout.to_image(rgb)[:, layout.mask], rgb)
