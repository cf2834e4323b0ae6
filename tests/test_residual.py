"""Residual and error: CpuResidual against TextureModel.residual, GlResidual against CpuResidual.

The model is fitted on normalised textures warped from a real 300-W photo,
the update matrix is random (only the algebra is under test), and the test
textures come from other poses, some of them partly off the image.
"""

import numpy as np
import pytest

from glaam.candide import pose_points
from glaam.errors import GlaamError
from glaam.io.images import to_mode
from glaam.texture import CpuResidual, TextureModel, normalise_textures
from glaam.warp import CpuWarp, NormalisedLayout

try:
    from tests._data import load_photo, photo_poses
except ImportError:  # tests/ is on sys.path itself (no tests/__init__.py)
    from _data import load_photo, photo_poses

PHOTO = "afw/1051618982_1"  # one face, fully inside the photo
N_PARAMS, N_COMPONENTS = 12, 20


def rel(a, b) -> float:
    """Relative difference of two arrays (norm) or numbers."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-30))


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


@pytest.fixture(scope="module")
def gl_warp(layout, gl_ctx):
    """The raster kernel for both warp() and draw(): the CPU residual then reads
    exactly the texels the GL residual reads."""
    from glaam.warp.gl import GlWarp

    w = GlWarp(layout, gl_ctx, method="raster")
    yield w
    w.close()


@pytest.fixture(scope="module")
def photo(shared_dir):
    return load_photo(shared_dir, PHOTO)


def _vertices(candide, pts, rng, n, off_image=False):
    """Projected vertices ``(n, 113, 2)`` at :func:`photo_poses` about the annotated face."""
    return np.array([pose_points(candide.shape(p[6:]), p)[:, :2]
                     for p in photo_poses(candide, pts, rng, n, off_image)])


@pytest.fixture(scope="module", params=["gray", "rgb"])
def scene(request, candide, layout, photo):
    """Frame, a texture model of 36 CPU warps, a random U, and test vertex sets."""
    mode = request.param
    image, pts = photo
    frame = to_mode(image, mode)
    cpu = CpuWarp(layout)
    cpu.set_frame(frame)
    rng = np.random.default_rng(7)
    tex, valid = cpu.warp_many(_vertices(candide, pts, rng, 36))
    model = TextureModel.fit(normalise_textures(tex, valid), mode, N_COMPONENTS)
    assert model.n_components == N_COMPONENTS
    U = rng.normal(size=(N_PARAMS, model.dim)) / np.sqrt(model.dim)
    tests = {False: _vertices(candide, pts, rng, 4), True: _vertices(candide, pts, rng, 4, off_image=True)}
    return dict(mode=mode, frame=frame, cpu=cpu, model=model, U=U, vertices=tests)


def _check_cpu_against_model(model, U, j, valid):
    r, error = model.residual(j, valid)
    dp, error_cpu = CpuResidual(model, U)(j, valid)
    assert error_cpu == pytest.approx(error, rel=1e-4)
    assert rel(dp, U @ r) < 1e-4
    dp_none, error_none = CpuResidual(model)(j, valid)
    assert dp_none is None and error_none == pytest.approx(error, rel=1e-4)


@pytest.mark.parametrize("mode", ["gray", "rgb"])
@pytest.mark.parametrize("invalid", [False, True])
def test_cpu_residual_matches_texture_model_on_random_data(layout, mode, invalid):
    rng = np.random.default_rng(3)
    n = layout.n_pixels
    shape = (n,) if mode == "gray" else (n, 3)
    train = rng.random((40,) + shape, dtype=np.float32)
    model = TextureModel.fit(normalise_textures(train), mode, N_COMPONENTS)
    U = rng.normal(size=(N_PARAMS, model.dim))
    for _ in range(3):
        j = rng.random(shape, dtype=np.float32)
        valid = rng.random(n) > 0.3 if invalid else np.ones(n, bool)
        _check_cpu_against_model(model, U, j, valid)


def test_cpu_residual_matches_texture_model_on_real_warps(scene):
    for off_image, verts in scene["vertices"].items():
        for v in verts:
            j, valid = scene["cpu"].warp(v)
            assert valid.all() != off_image
            _check_cpu_against_model(scene["model"], scene["U"], j, valid)


@pytest.mark.parametrize("off_image", [False, True])
def test_gl_residual_matches_cpu_on_real_warps(scene, layout, gl_warp, gl, off_image):
    """Same texture (the GL warp's, read back for the CPU): dp, error rel 1e-3, r to 1e-4.

    Seen on llvmpipe: dp within 3e-5 of max |dp|, error rel 4e-6, r within 2e-5.
    """
    from glaam.texture.gl_residual import GlResidual

    model, U = scene["model"], scene["U"]
    cpu_res = CpuResidual(model, U)
    gl_res = GlResidual(model, U, gl, layout)
    gl_warp.set_frame(scene["frame"])
    for v in scene["vertices"][off_image]:
        j, valid = gl_warp.warp(v)
        assert 0.3 < valid.mean() < 0.95 if off_image else valid.all()
        tex = gl_warp.draw(v[None])
        dp, error = gl_res(tex)
        dp_ref, error_ref = cpu_res(j, valid)
        assert dp.dtype == np.float32 and dp.shape == (N_PARAMS,)
        np.testing.assert_allclose(dp, dp_ref, rtol=1e-3, atol=1e-3 * np.abs(dp_ref).max())
        assert error == pytest.approx(error_ref, rel=1e-3)
        r_ref, _ = model.residual(j, valid)
        np.testing.assert_allclose(gl_res.residual(tex), r_ref, atol=1e-4)
    gl_res.close()


def test_gl_residual_close_to_cpu_pipeline(scene, layout, gl_warp, gl):
    """End to end, GL warp + GL residual against CPU warp + CPU residual.

    The two warps differ by up to a few 1/255 per sample (rasteriser
    rounding), so this bounds the whole path loosely, not the residual.
    """
    from glaam.texture.gl_residual import GlResidual

    model, U = scene["model"], scene["U"]
    gl_res = GlResidual(model, U, gl, layout)
    gl_warp.set_frame(scene["frame"])
    for verts in scene["vertices"].values():
        for v in verts:
            dp, error = gl_res(gl_warp.draw(v[None]))
            dp_ref, error_ref = CpuResidual(model, U)(*scene["cpu"].warp(v))
            assert error == pytest.approx(error_ref, rel=0.02)  # seen: <= 3e-3
            assert rel(dp, dp_ref) < 0.15  # seen: <= 5e-2 (a random U sums sample noise)
    gl_res.close()


def test_gl_residual_reads_any_tile_of_a_batch(scene, layout, gl_warp, gl):
    """Tiles beyond the first atlas row (16 per row) are addressed correctly."""
    from glaam.texture.gl_residual import GlResidual

    model, U = scene["model"], scene["U"]
    verts = np.concatenate([scene["vertices"][False], scene["vertices"][True]] * 3)[:18]
    gl_warp.set_frame(scene["frame"])
    tex, valid = gl_warp.warp_many(verts)
    atlas = gl_warp.draw(verts)
    gl_res, cpu_res = GlResidual(model, U, gl, layout), CpuResidual(model, U)
    for k in (0, 5, 16, 17):
        dp, error = gl_res(atlas, tile=k)
        dp_ref, error_ref = cpu_res(tex[k], valid[k])
        np.testing.assert_allclose(dp, dp_ref, rtol=1e-3, atol=1e-3 * np.abs(dp_ref).max())
        assert error == pytest.approx(error_ref, rel=1e-3)
    gl_res.close()


def test_gl_residual_without_update_and_bad_inputs(scene, layout, gl_warp, gl):
    from glaam.texture.gl_residual import GlResidual

    model = scene["model"]
    gl_res = GlResidual(model, None, gl, layout)
    gl_warp.set_frame(scene["frame"])
    v = scene["vertices"][True][0]
    dp, error = gl_res(gl_warp.draw(v[None]))
    assert dp is None
    assert error == pytest.approx(CpuResidual(model)(*gl_warp.warp(v))[1], rel=1e-3)
    wrong = gl.texture((layout.width, layout.height), 4 if scene["mode"] == "gray" else 2, dtype="f4")
    with pytest.raises(ValueError):
        gl_res(wrong)
    wrong.release()
    with pytest.raises(ValueError):
        gl_res(gl_warp.draw(v[None]), tile=1)
    gl_res.close()
    other = TextureModel.fit(np.zeros((2, 7), np.float32), scene["mode"], 1)
    with pytest.raises(GlaamError):
        GlResidual(other, None, gl, layout)


@pytest.mark.parametrize("mode", ["gray", "rgb"])
def test_cpu_residual_is_accurate_when_the_fit_is_good(layout, mode):
    """Near a training texture ``|r|^2`` is a small difference of large sums: the
    all-valid path (sums of ``j``, no ``d``) must still match the explicit one."""
    rng = np.random.default_rng(11)
    n = layout.n_pixels
    shape = (n,) if mode == "gray" else (n, 3)
    base = 0.5 + 0.15 * rng.standard_normal(shape)
    modes = 0.01 * rng.standard_normal((5,) + shape)  # textures with five small modes of variation
    train = (base + np.tensordot(rng.standard_normal((30, 5)), modes, 1)).astype(np.float32)
    model = TextureModel.fit(normalise_textures(train), mode, 5)
    U = rng.normal(size=(N_PARAMS, model.dim)) / np.sqrt(model.dim)
    for noise in (1e-3, 1e-2):
        j = (train[3] + noise * rng.standard_normal(shape)).astype(np.float32)
        r, error = model.residual(j)
        assert error < 0.005  # a good fit: |r|^2 is a small difference of sums near D
        dp, error_cpu = CpuResidual(model, U)(j, np.ones(n, bool))
        assert error_cpu == pytest.approx(error, rel=1e-3)
        assert rel(dp, U @ r) < 1e-3  # dp is small here: float32's share of it is larger
