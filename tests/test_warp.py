"""Warp backends: CPU reference and GL agree on real photos; identity; validity."""

import cv2
import numpy as np
import pytest

from glaam.candide import pose_points
from glaam.errors import GlaamError
from glaam.io.images import to_mode
from glaam.warp import CpuWarp, NormalisedLayout, make_backend

PHOTOS = ["afw/1051618982_1.jpg", "afw/134212_1.jpg", "helen_testset/2968560214_1.jpg"]


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


@pytest.fixture(scope="module", params=["compute", "raster"])
def gl_warp(layout, gl_ctx, request):
    from glaam.warp.gl import GlWarp

    w = GlWarp(layout, gl_ctx, method=request.param)
    yield w
    w.close()


def _photo(shared_dir, name):
    path = shared_dir / "data" / "faces-300w" / name
    if not path.is_file():
        pytest.skip(f"{path} missing")
    return cv2.imread(str(path))


def _poses(candide, image, rng, n):
    """Random plausible poses with the face inside (and partly outside) the photo."""
    h, w = image.shape[:2]
    out = []
    for _ in range(n):
        p = np.zeros(6 + candide.n_action_units)
        p[:3] = rng.uniform(-0.35, 0.35, 3)
        p[3:5] = rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h
        p[5] = rng.uniform(0.1, 0.4) * min(h, w)
        p[6:] = rng.uniform(-0.5, 0.8, candide.n_action_units)
        out.append(pose_points(candide.shape(p[6:]), p)[:, :2])
    return np.array(out)


@pytest.mark.parametrize("mode", ["gray", "rgb"])
@pytest.mark.parametrize("photo", PHOTOS)
def test_gl_matches_cpu_on_real_photos(shared_dir, candide, layout, gl_warp, gl, mode, photo):
    frame = to_mode(_photo(shared_dir, photo), mode)
    cpu = CpuWarp(layout)
    cpu.set_frame(frame)
    gl_warp.set_frame(frame)
    rng = np.random.default_rng(PHOTOS.index(photo))
    verts = _poses(candide, frame, rng, 8)
    for v in verts:
        a, va = cpu.warp(v)
        b, vb = gl_warp.warp(v)
        assert a.shape == b.shape == ((layout.n_pixels,) if mode == "gray" else (layout.n_pixels, 3))
        np.testing.assert_array_equal(va, vb)
        d = np.abs(a - b)[va]
        # both sample at positions rounded to 1/32 px (frame_sample.glsl, cv2.remap); the raster
        # kernel interpolates each position from the vertices in another order: a rare one
        # (0.03-0.2% seen) lands in the neighbouring 1/32 step, moving its sample by at most
        # 1/32 px times the local gradient (<= 1 per px in [0, 1] units); the rest agree to float32
        assert np.mean(d > 1e-5) <= 0.005 and d.max() <= 1 / 32, (np.mean(d > 1e-5), d.max())
        if gl_warp.samples_positions:  # one warp samples at the CPU's own positions: a float32 rounding
            assert d.max() <= 1e-6, d.max()
    # batches equal single warps, on both backends
    A, vA = cpu.warp_many(verts)
    B, vB = gl_warp.warp_many(verts)
    # A batched and a single matrix product may round a sample position 1 ulp apart
    # (another BLAS kernel), and cv2.remap quantises positions to 1/32 px: a rare
    # position then lands in the neighbouring 1/32 step, moving its sample by at most
    # 1/32 px times the local gradient (<= 1 per px in [0, 1] units).
    single = cpu.warp(verts[3])[0]
    np.testing.assert_allclose(A[3], single, rtol=0, atol=1 / 32)
    assert np.mean(np.abs(A[3] - single) > 1e-6) <= 0.01
    # another tile of the atlas: same samples up to float rounding of the rasteriser
    np.testing.assert_allclose(B[5], gl_warp.warp(verts[5])[0], atol=4 / 255)
    np.testing.assert_array_equal(vA, vB)
    d = np.abs(A - B)[vA]
    assert np.mean(d > 1e-5) <= 0.005 and d.max() <= 1 / 32


@pytest.mark.parametrize("mode", ["gray", "rgb"])
def test_sampling_at_positions_equals_warping(shared_dir, candide, layout, gl_warp, gl, mode):
    """sample_at (the search's path: positions straight from p) gives the warp's j."""
    from glaam.candide.projector import PersonGeometry

    frame = to_mode(_photo(shared_dir, PHOTOS[0]), mode)
    cpu = CpuWarp(layout)
    cpu.set_frame(frame)
    gl_warp.set_frame(frame)
    geometry = PersonGeometry(candide, layout)
    rng = np.random.default_rng(9)
    h, w = frame.shape[:2]
    for _ in range(6):
        p = np.zeros(6 + candide.n_action_units)
        p[:3] = rng.uniform(-0.35, 0.35, 3)
        p[3:6] = rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h, rng.uniform(0.1, 0.4) * min(h, w)
        p[6:] = rng.uniform(-0.5, 0.8, candide.n_action_units)
        xy = geometry.samples.rows(p)
        a, va = cpu.warp(geometry.vertices(p))
        b, vb = cpu.sample_at(xy)
        np.testing.assert_array_equal(va, vb)
        # float32 positions from another sum: cv2.remap's 1/32-pixel weights may tip
        assert np.abs(a - b).max() <= 1 / 32 and np.abs(a - b).mean() <= 1e-3
        if not gl_warp.samples_positions:
            with pytest.raises(NotImplementedError):
                gl_warp.sample_at(xy)
            continue
        c, vc = gl_warp.sample_at(xy)
        np.testing.assert_array_equal(vb, vc)
        # the same positions, rounded alike, interpolated in float32 in another order: a few ulps
        # of 1.0 (1.2e-7 each; 1.2e-7 seen)
        np.testing.assert_allclose(c[vb], b[vb], rtol=0, atol=1e-6)


def _backend(name, layout, request):
    if name == "cpu":
        return make_backend("cpu", layout)
    from glaam.warp.gl import GlWarp

    return GlWarp(layout, request.getfixturevalue("gl"), method=name.split("-")[1])


BACKEND_NAMES = ["cpu", "gl-compute", "gl-raster"]


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_identity_warp_returns_the_normalised_image(layout, backend, request):
    """A frame that *is* the normalised frame, warped at the standard shape, comes back.

    The frame is a pixel wider and taller than the normalised frame (41 x 43: rows of an odd
    number of bytes, which a texture upload aligned to 4 bytes would shear)."""
    w = _backend(backend, layout, request)
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (layout.height + 1, layout.width + 1, 3), dtype=np.uint8)
    for frame in (img[..., 0].copy(), img):
        w.set_frame(frame)
        tex, valid = w.warp(layout.vertices)
        assert valid.all()
        expected = frame[: layout.height, : layout.width][layout.mask].astype(np.float32) / 255
        np.testing.assert_allclose(tex, expected, atol=1e-5)
    w.close()


def _bilinear(img, x, y):
    """Exact bilinear samples of a float image at frame positions, clamped to the edge."""
    h, w = img.shape
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0

    def at(r, c):
        return img[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)]

    return ((at(y0, x0) * (1 - fx) + at(y0, x0 + 1) * fx) * (1 - fy)
            + (at(y0 + 1, x0) * (1 - fx) + at(y0 + 1, x0 + 1) * fx) * fy)


def test_cpu_samples_are_bilinear_at_positions_rounded_to_a_32nd_pixel(layout):
    """What the CPU warp's docstring says of cv2.remap: bilinear, positions rounded to 1/32 px."""
    w = make_backend("cpu", layout)
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    w.set_frame(frame)
    xy = np.stack([rng.uniform(0, 63, layout.n_pixels), rng.uniform(0, 47, layout.n_pixels)]).astype(np.float32)
    tex, valid = w.sample_at(xy)
    img = frame.astype(np.float64) / 255
    x, y = xy.astype(np.float64)
    rounded = _bilinear(img, np.round(x * 32) / 32, np.round(y * 32) / 32)
    assert valid.all()
    np.testing.assert_allclose(tex, rounded, atol=1e-5)
    assert np.abs(tex - _bilinear(img, x, y)).max() > 1e-3  # not the exact positions
    w.close()


def test_cpu_batch_positions_are_the_barycentric_combinations(layout):
    """A batch's sample positions (each pixel's three vertices gathered) are ``B @ V`` for
    every copy, to float32 rounding (1e-4 px at positions of a few hundred pixels)."""
    w = make_backend("cpu", layout)
    rng = np.random.default_rng(11)
    B = np.asarray(layout.barycentric_matrix, np.float64)
    verts = rng.uniform(0.0, 400.0, (7, B.shape[1], 2)).astype(np.float32)
    xy = w.sample_positions(verts)
    assert xy.shape == (2, 7, layout.n_pixels) and xy.dtype == np.float32
    np.testing.assert_allclose(xy, np.einsum("pn,knc->ckp", B, verts.astype(np.float64)), atol=1e-3)
    single = w.sample_positions(verts[:1])
    np.testing.assert_allclose(single[:, 0], (verts[0].T.astype(np.float64) @ B.T), atol=1e-3)
    w.close()


@pytest.mark.parametrize("mode", ["gray", "rgb"])
def test_cpu_batch_sampled_at_positions_is_the_batch_warped_from_vertices(candide, layout, mode):
    """``sample_many`` at a batch's positions from ``p`` (``Projector.rows_many``, training's path)
    gives ``warp_many``'s textures from the projected vertices: the two positions agree to
    float32 rounding, and ``cv2.remap`` rounds both to 1/32 pixel, so a sample differs only where
    they fall on either side of a 32nd (a bilinear step of at most 1/32 of a neighbour
    difference: 0.03), the median not at all; the same validity."""
    from glaam.candide import pose_points
    from glaam.candide.projector import Projector

    w = make_backend("cpu", layout)
    rng = np.random.default_rng(12)
    frame = rng.integers(0, 256, (240, 320) if mode == "gray" else (240, 320, 3), dtype=np.uint8)
    w.set_frame(frame)
    params = np.zeros((6, 6 + candide.n_action_units))
    params[:, :3] = rng.uniform(-0.3, 0.3, (6, 3))
    params[:, 3:6] = np.c_[rng.uniform(120, 200, 6), rng.uniform(100, 140, 6), rng.uniform(60, 120, 6)]
    params[:, 6:] = rng.uniform(-0.5, 1.0, (6, candide.n_action_units))
    params[0, 3] = 300.0  # off the frame's right edge: invalid samples
    vertices = pose_points(candide.shape(params[:, 6:]), params)[..., :2]
    tex_v, valid_v = w.warp_many(vertices)
    xy = Projector(candide, weights=layout.barycentric_matrix, dtype=np.float32).rows_many(params)
    tex_p, valid_p = w.sample_many(xy)
    assert tex_p.shape == tex_v.shape and tex_p.dtype == np.float32
    assert not valid_p[0].all() and (valid_p == valid_v).mean() > 0.999
    both = valid_p & valid_v
    diff = np.abs(tex_p - tex_v)[both]
    assert np.median(diff) == 0.0 and diff.max() <= 0.04
    w.close()


@pytest.mark.parametrize("backend", ["gl-compute", "gl-raster"])
def test_gl_samples_are_bilinear_at_positions_rounded_to_a_32nd_pixel(layout, backend, request):
    """GL filters in the shader as the CPU does (frame_sample.glsl), not with the texture unit's
    8-bit weights: bilinear at each position rounded to 1/32 px, on a frame of random texels.

    The positions come from GL's own barycentric sums, float32, where the expectation's are
    float64: a position within rounding of a 1/32 step boundary (about 1 in 3000 here) may land
    on its other side, moving its sample by at most 1/32 px times the gradient (<= 1 per px).
    """
    w = _backend(backend, layout, request)
    rng = np.random.default_rng(6)
    frame = rng.integers(0, 256, (96, 128), dtype=np.uint8)
    w.set_frame(frame)
    # the standard shape moved by a random sub-pixel offset and scaled: samples fall between texels
    v = layout.vertices * 1.7 + rng.uniform(5.0, 9.0, 2)
    tex, valid = w.warp(v)
    x, y = layout.source_coords(v).T
    img = frame.astype(np.float64) / 255
    d = np.abs(tex - _bilinear(img, np.round(x * 32) / 32, np.round(y * 32) / 32))[valid]
    assert valid.all()
    assert np.mean(d > 1e-5) <= 0.005 and d.max() <= 1 / 32, (np.mean(d > 1e-5), d.max())
    assert np.abs(tex - _bilinear(img, x, y)).max() > 1e-3  # not the exact positions
    w.close()


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_off_frame_samples_are_invalid(layout, backend, request):
    w = _backend(backend, layout, request)
    frame = np.full((60, 80), 200, np.uint8)
    w.set_frame(frame)
    v = layout.vertices + [60.0, 0.0]  # right part of the face beyond x = 79.5
    src = layout.source_coords(v)
    tex, valid = w.warp(v)
    np.testing.assert_array_equal(valid, src[:, 0] <= 79.5)
    assert 0 < valid.sum() < layout.n_pixels
    # clamp to edge: off-frame samples still read the border value
    np.testing.assert_allclose(tex, 200 / 255, atol=1e-6)
    w.close()


@pytest.mark.parametrize("backend", ["gl-compute", "gl-raster"])
def test_every_kernel_follows_the_frame(layout, backend, request):
    """Frames of changing size and mode in turn: each kernel sees the size of the frame it samples.

    The GL kernels read the frame's size from the texture they sample, and the backend
    keeps a texture per recent size: the validity edge (x <= W - 0.5) shows the size a
    kernel used, the clamped border value (another each frame) which texture it read.
    Then sizes that overflow the kept textures' budget, and back.
    """
    from glaam.warp.gl import FRAME_TEXTURE_BYTES

    w = _backend(backend, layout, request)
    try:
        v = layout.vertices + [60.0, 0.0]
        xy = np.ascontiguousarray(layout.source_coords(v).T, np.float32)
        big = int(np.sqrt(FRAME_TEXTURE_BYTES / 2)) + 1  # two gray textures (a byte a texel) overflow it
        sizes = [(60, 80, 1), (60, 90, 1), (60, 80, 3), (60, 70, 1), (60, 90, 3), (60, 90, 1), (60, 80, 1),
                 (big, big, 1), (big, big + 1, 1), (60, 80, 1), (big, big, 1)]
        for step, (height, width, channels) in enumerate(sizes):
            value = 40 + 17 * step
            w.set_frame(np.full((height, width) + ((3,) if channels == 3 else ()), value, np.uint8))
            on = xy[0] <= width - 0.5
            runs = [w.warp(v), w.warp_many(v[None])]
            runs = [runs[0], (runs[1][0][0], runs[1][1][0])]
            if w.samples_positions:
                runs.append(w.sample_at(xy))
            for tex, valid in runs:
                np.testing.assert_array_equal(valid, on)
                np.testing.assert_allclose(tex, value / 255, atol=1e-6)
    finally:
        w.close()


def test_dispatch_only_sampler_samples_nothing_and_keeps_validity(layout, gl):
    """The kernel ``benchmarks/iteration_floor.py`` times against ``sample_at``: same work but the samples."""
    from glaam.warp.gl import GlWarp

    full, bare = GlWarp(layout, gl), GlWarp(layout, gl, sampler_defines="#define DISPATCH_ONLY")
    try:
        if not full.samples_positions:
            pytest.skip("this context has no compute shaders")
        frame = np.full((60, 80), 200, np.uint8)
        xy = np.ascontiguousarray(layout.source_coords(layout.vertices + [60.0, 0.0]).T, np.float32)
        for w in (full, bare):
            w.set_frame(frame)
        (a, va), (b, vb) = full.sample_at(xy), bare.sample_at(xy)
        np.testing.assert_array_equal(va, xy[0] <= 79.5)
        np.testing.assert_array_equal(vb, va)
        assert 0 < va.sum() < layout.n_pixels
        np.testing.assert_allclose(a, 200 / 255, atol=1e-6)
        assert not b.any()
    finally:
        full.close()
        bare.close()


def test_bad_inputs(layout):
    with pytest.raises(GlaamError):
        make_backend("vulkan", layout)
    w = CpuWarp(layout)
    with pytest.raises(RuntimeError):
        w.warp(layout.vertices)
    with pytest.raises(ValueError):
        w.set_frame(np.zeros((10, 10), np.float32))


def test_the_default_backend_is_the_cpu_without_a_gpu(candide, gl_ctx, monkeypatch):
    """No GPU device: the CPU backend, and no GL context made to learn it; a GPU device whose GL is
    Mesa's software renderer: the CPU too; a hardware renderer: GL."""
    from glaam.gl import context as gl_context
    from glaam.gl import devices
    from glaam.warp import make_backend

    layout = NormalisedLayout(candide)
    monkeypatch.setattr(devices, "gpu_device_present", lambda: False)
    monkeypatch.setattr(gl_context, "get_context", lambda: pytest.fail("a GL context was made"))
    assert make_backend(None, layout).name == "cpu"
    monkeypatch.setattr(devices, "gpu_device_present", lambda: True)
    monkeypatch.setattr(gl_context, "get_context", lambda: object())
    monkeypatch.setattr(gl_context, "is_software_renderer", lambda ctx: True)
    assert make_backend(None, layout).name == "cpu"
    assert make_backend("cpu", layout).name == "cpu"
    monkeypatch.setattr(gl_context, "get_context", lambda: gl_ctx)
    monkeypatch.setattr(gl_context, "is_software_renderer", lambda ctx: False)
    hardware = make_backend(None, layout)
    assert hardware.name == "gl"
    hardware.close()
