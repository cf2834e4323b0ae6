"""The forward renderer: CPU reference, GL against it, depth test, compositing."""

from pathlib import Path

import numpy as np
import pytest

from glaam.candide.adaptation import Adaptation, load_adaptation
from glaam.candide.pose import pose_points
from glaam.errors import GlaamError
from glaam.render import composite, cpu, make_renderer

ASSET = Path(__file__).resolve().parents[1] / "glaam" / "assets" / "astronaut.adaptation.json"
#: A hand-placed fit (eyes at y = 102, chin at y = 172) for when the asset is absent.
ROUGH = {"rx": 0.0, "ry": 0.0, "rz": 0.0, "tx": 225.0, "ty": 112.0, "scale": 68.0}


@pytest.fixture(scope="module")
def astronaut(candide):
    """(model, RGB photo, adaptation, texture vertices)."""
    skimage_data = pytest.importorskip("skimage.data")
    image = skimage_data.astronaut()
    adaptation = load_adaptation(ASSET) if ASSET.is_file() else Adaptation("skimage:astronaut", dict(ROUGH))
    p = adaptation.params(candide)
    tv = pose_points(candide.shape(p[6:], adaptation.shape_levels(candide)), p)[:, :2]
    return candide, image, adaptation, tv


def random_poses(model, n, size=(320, 240), seed=0):
    rng = np.random.default_rng(seed)
    W, H = size
    p = np.zeros((n, 6 + model.n_action_units))
    p[:, :3] = rng.uniform(-0.35, 0.35, (n, 3))
    p[:, 3] = rng.uniform(0.4 * W, 0.6 * W, n)
    p[:, 4] = rng.uniform(0.4 * H, 0.6 * H, n)
    p[:, 5] = rng.uniform(0.2 * W, 0.3 * W, n)
    p[:, 6:] = rng.uniform(-0.6, 0.6, (n, model.n_action_units))
    p[:, 6] = np.abs(p[:, 6])  # jaw drop opens only
    return p


def backend_renderer(request, backend, *args):
    if backend == "gl":
        request.getfixturevalue("gl")  # skips without GL; checks glGetError afterwards
    return make_renderer(backend, *args)


@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_render_at_the_adaptation_reproduces_the_photo(request, astronaut, backend):
    model, image, adaptation, tv = astronaut
    r = backend_renderer(request, backend, model, image, tv, image.shape[1::-1])
    p, su = adaptation.params(model), adaptation.shape_levels(model)
    background = np.zeros_like(image)
    frame = r.render(p, su, background)
    mask = r.render_mask(p, su)
    assert frame.shape == image.shape and frame.dtype == np.uint8
    assert mask.sum() > 5000  # the face, not a sliver
    err = np.abs(frame.astype(int) - image)[mask]
    assert err.mean() <= 2 and np.percentile(err, 99) <= 2
    assert not frame[~mask].any()  # the background is untouched outside the face


@pytest.mark.parametrize("gray", [False, True], ids=["rgb", "gray"])
def test_gl_agrees_with_cpu(gl, astronaut, gray):
    from glaam.render.gl import Renderer as GLRenderer

    model, image, _, tv = astronaut
    texture = image[..., 1].copy() if gray else image
    size = (320, 240)
    with GLRenderer(model, texture, tv, size, ctx=gl) as rg:
        rc = cpu.Renderer(model, texture, tv, size)
        for p in random_poses(model, 5, size):
            fc, mc = rc.draw(p)
            fg, mg = rg.draw(p)
            assert fc.shape == fg.shape == size[::-1] + texture.shape[2:]
            # silhouettes may differ only where a pixel centre lies on an edge
            assert (mc ^ mg).sum() <= max(3, 0.002 * mc.sum())
            both = mc & mg
            diff = np.abs(fc.astype(int) - fg)[both]
            assert diff.mean() <= 1.0 and diff.max() <= 3


def test_gl_renderers_sharing_the_program_do_not_interfere(gl, astronaut):
    from glaam.render.gl import Renderer as GLRenderer

    model, image, adaptation, tv = astronaut
    p = random_poses(model, 1, (160, 120))[0]
    alone = cpu.Renderer(model, image, tv, (160, 120)).draw(p)[0]
    with GLRenderer(model, image, tv, (160, 120), ctx=gl) as a, \
            GLRenderer(model, image[::2, ::2].copy(), tv / 2, (96, 64), ctx=gl):
        fa, ma = a.draw(p)
    assert np.abs(fa.astype(int) - alone)[ma].mean() <= 1.0


def ramp_texture(model):
    """A texture whose grey value is the model x coordinate of the surface
    drawn there: 0 at x = -0.61 (viewer's left) to 255 at x = +0.61."""
    ramp = np.tile(np.arange(256, dtype=np.uint8), (4, 1))
    x = model.standard_shape[:, 0]
    tv = np.column_stack([(x + 0.61) / 1.22 * 255, np.full_like(x, 1.5)])
    return ramp, tv


def nearest_surface_x(model, p, size):
    """Brute force, independent of the renderers: per pixel centre, the model
    x of the nearest covering surface point (NaN where uncovered), and
    whether a far-side triangle (all vertices at model x > 0.3) covers it."""
    q = pose_points(model.standard_shape, p)
    W, H = size
    ys, xs = np.mgrid[0:H, 0:W]
    pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    best = np.full(len(pts), -np.inf)
    x_seen = np.full(len(pts), np.nan)
    far_covers = np.zeros(len(pts), bool)
    for f in model.wireframe.faces:
        a, b, c = q[f, :2]
        m = np.column_stack([b - a, c - a])
        if abs(np.linalg.det(m)) < 1e-9:
            continue
        w12 = np.linalg.solve(m, (pts - a).T).T
        w = np.column_stack([1 - w12.sum(1), w12])
        inside = (w >= -1e-9).all(1)
        z = w @ q[f, 2]
        if (model.standard_shape[f, 0] > 0.3).all():
            far_covers |= inside
        nearer = inside & (z > best)
        best[nearer] = z[nearer]
        x_seen[nearer] = (w @ model.standard_shape[f, 0])[nearer]
    return x_seen.reshape(H, W), far_covers.reshape(H, W)


@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_depth_test_hides_the_far_side(request, candide, backend):
    texture, tv = ramp_texture(candide)
    size = (200, 200)
    r = backend_renderer(request, backend, candide, texture, tv, size)
    p = np.zeros(6 + candide.n_action_units)
    p[1], p[3:6] = 1.0, (100, 100, 70)  # 57 degrees of yaw: the nose turns to +x, the +x cheek away
    x_seen, far_covers = nearest_surface_x(candide, p, size)
    hidden = far_covers & (x_seen < 0.2)  # far cheek lies behind nearer surface here
    assert hidden.sum() > 200  # the pose really does fold the far side behind the near side
    frame = r.render(p, None, np.zeros(size[::-1], np.uint8)).astype(int)
    expected = (x_seen + 0.61) / 1.22 * 255
    # where the far cheek is hidden, we see the near surface, not the cheek (> 190)
    assert np.abs(frame[hidden] - expected[hidden]).max() <= 3
    assert frame[hidden].max() < 175
    # and everywhere the image is the nearest surface (bar silhouette pixels)
    covered = r.render_mask(p) & np.isfinite(x_seen)
    assert np.mean(np.abs(frame[covered] - expected[covered]) <= 2) > 0.995


def test_depth_order_is_independent_of_triangle_order(candide):
    """Reversing the triangle list must not change a z-buffered image."""
    texture, tv = ramp_texture(candide)
    p = np.zeros(6 + candide.n_action_units)
    p[1], p[3:6] = -0.9, (100, 100, 70)
    r = cpu.Renderer(candide, texture, tv, (200, 200))
    a, ma = r.draw(p)
    r.faces = r.faces[::-1].copy()
    b, mb = r.draw(p)
    assert np.array_equal(ma, mb)
    assert np.abs(a.astype(int) - b)[ma].max() <= 1  # ties on shared edges only


def test_channels_follow_the_background(astronaut):
    model, image, adaptation, tv = astronaut
    p, size = adaptation.params(model), image.shape[1::-1]
    gray_bg = np.full(image.shape[:2], 7, np.uint8)
    out = cpu.Renderer(model, image, tv, size).render(p, None, gray_bg)
    assert out.shape == gray_bg.shape
    rgb_bg = np.full(image.shape, 7, np.uint8)
    out = cpu.Renderer(model, image[..., 0].copy(), tv, size).render(p, None, rgb_bg)
    assert out.shape == rgb_bg.shape
    mask = cpu.Renderer(model, image, tv, size).render_mask(p)
    assert np.array_equal(out[mask][:, 0], out[mask][:, 2])  # gray face replicated
    assert (out[~mask] == 7).all()


def test_composite_keeps_background_outside_mask():
    bg = np.arange(12, dtype=np.uint8).reshape(3, 4)
    face = np.full((3, 4), 200, np.uint8)
    mask = np.zeros((3, 4), bool)
    mask[1, 2] = True
    out = composite(face, mask, bg)
    assert out[1, 2] == 200 and (out[~mask] == bg[~mask]).all() and bg[1, 2] == 6


def test_face_outside_the_frame_draws_nothing(astronaut):
    model, image, adaptation, tv = astronaut
    p = adaptation.params(model)
    p[3] = -1000
    r = cpu.Renderer(model, image, tv, (64, 48))
    assert not r.render_mask(p).any()


def test_bad_inputs_are_glaam_errors(astronaut):
    model, image, adaptation, tv = astronaut
    p = adaptation.params(model)
    with pytest.raises(GlaamError, match="texture image"):
        cpu.Renderer(model, image.astype(float), tv, (64, 48))
    with pytest.raises(GlaamError, match="texture vertices"):
        cpu.Renderer(model, image, tv[:10], (64, 48))
    with pytest.raises(GlaamError, match="frame size"):
        cpu.Renderer(model, image, tv, (0, 48))
    r = cpu.Renderer(model, image, tv, (64, 48))
    with pytest.raises(GlaamError, match="background is"):
        r.render(p, None, np.zeros((48, 65, 3), np.uint8))
    with pytest.raises(GlaamError, match="parameters"):
        r.render_mask(p[:6])
    with pytest.raises(GlaamError, match="unknown render backend"):
        make_renderer("vulkan", model, image, tv)


@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_synthesise_then_normalise_returns_the_source_texture(request, astronaut, backend):
    """j(frame rendered at p) at p equals j(photo) at its adaptation: mean error <= 2/255.

    Near-frontal poses (|angles| <= 0.15 rad), where no triangle hides
    another, at about the photo's own scale so no resolution is lost.
    """
    from glaam.warp import CpuWarp, NormalisedLayout

    model, image, adaptation, tv = astronaut
    su = adaptation.shape_levels(model)
    renderer = backend_renderer(request, backend, model, image, tv, (320, 240))
    warp = CpuWarp(NormalisedLayout(model))
    warp.set_frame(image)
    source, source_valid = warp.warp(tv)
    rng = np.random.default_rng(11)
    background = np.full((240, 320, 3), 90, np.uint8)
    for _ in range(5):
        p = adaptation.params(model).copy()
        p[:3] = rng.uniform(-0.15, 0.15, 3)
        p[3:5] = rng.uniform(140, 180), rng.uniform(105, 135)
        p[5] *= rng.uniform(1.0, 1.2)
        p[6:] = rng.uniform(-0.3, 0.3, model.n_action_units)
        frame = renderer.render(p, su, background)
        warp.set_frame(frame)
        j, valid = warp.warp(pose_points(model.shape(p[6:], su), p)[:, :2])
        ok = valid & source_valid
        assert ok.mean() > 0.99
        assert np.abs(j - source)[ok].mean() <= 2 / 255
