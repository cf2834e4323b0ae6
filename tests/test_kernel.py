"""The compiled search (glaam.tracking.kernel) against the NumPy one, and the fallback without numba.

The kernel rounds every sample position to the nearest 1/32 pixel, as
``cv2.remap``'s interpolation table does, so both paths interpolate the
same pixels with the same weights (multiples of 1/32); what differs is the
float32 arithmetic: the order of the products, and the kernel reading the
``uint8`` frame and scaling by 1/255 last where ``cv2.remap`` reads the float
frame.  Each sample in [0, 1] then differs by a few float32 ulps (1.2e-7),
hence 2e-6.  Without that rounding the samples would differ by up to the
frame's local gradient times 1/64 pixel (a few 1e-3 here) and the errors by
~2%, enough to flip the search's stopping rule on some starts.  The residual,
its error and ``dp`` are the same formulas (float32 products, float64 sums).
"""

import sys

import cv2
import numpy as np
import pytest

from glaam.candide.pose import compose, pose_points
from glaam.cli import main
from glaam.errors import BackendUnavailableError, GlaamError
from glaam.io.images import to_mode
from glaam.texture import CpuResidual, TextureModel, normalise_textures
from glaam.texture.structure import texture_structure
from glaam.tracking import kernel
from glaam.tracking.search import FixedUpdateSearch, SearchSettings
from glaam.training.faces import collect_faces
from glaam.training.trainer import train_active_model
from glaam.warp import CpuWarp, NormalisedLayout
from glaam.warp.window import window_rect, working_window

try:
    from tests._data import load_photo, photo_poses
except ImportError:  # tests/ is on sys.path itself (no tests/__init__.py)
    from _data import load_photo, photo_poses

PHOTO = "afw/1051618982_1"  # one face, fully inside the photo (as tests/test_residual.py)
N_PARAMS, N_COMPONENTS = 12, 20
needs_numba = pytest.mark.skipif(not kernel.available(), reason="numba not installed (glaam[fast])")


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


@pytest.fixture(scope="module")
def photo(shared_dir):
    return load_photo(shared_dir, PHOTO)


@pytest.fixture(scope="module", params=["gray", "rgb"])
def scene(request, candide, layout, photo):
    """A real photo in the backend, a texture model of its warps, a random U, poses on and off the image."""
    from glaam.candide.projector import PersonGeometry

    mode = request.param
    image, pts = photo
    warp = CpuWarp(layout)
    warp.set_frame(to_mode(image, mode))
    rng = np.random.default_rng(7)
    train = [pose_points(candide.shape(p[6:]), p)[:, :2] for p in photo_poses(candide, pts, rng, 36)]
    tex, valid = warp.warp_many(np.array(train))
    model = TextureModel.fit(normalise_textures(tex, valid), mode, N_COMPONENTS)
    U = rng.normal(size=(N_PARAMS, model.dim)) / np.sqrt(model.dim)
    poses = {False: photo_poses(candide, pts, rng, 4), True: photo_poses(candide, pts, rng, 4, off_image=True)}
    return dict(warp=warp, residual=CpuResidual(model, U), geometry=PersonGeometry(candide, layout), poses=poses)


@needs_numba
def test_kernel_sampling_is_remap(scene):
    """The kernel's samples and validity against ``cv2.remap``'s, on and off the image: 2e-6."""
    warp, geometry = scene["warp"], scene["geometry"]
    for off_image, poses in scene["poses"].items():
        for p in poses:
            xy = geometry.samples.rows(p)
            j_ref, valid_ref = warp.sample_at(xy)
            j, valid = kernel.sample(warp.image, xy)
            assert j.shape == j_ref.shape and j.dtype == np.float32
            np.testing.assert_array_equal(valid, valid_ref)
            assert valid.all() != off_image
            np.testing.assert_allclose(j, j_ref, rtol=0, atol=2e-6)


@needs_numba
def test_kernel_evaluation_matches_the_numpy_residual(scene):
    """dp and error of one compiled evaluation: the NumPy residual of the kernel's samples (rel 1e-4),
    which are the NumPy path's samples but where float32 positions round the other way."""
    warp, residual, geometry = scene["warp"], scene["residual"], scene["geometry"]
    compiled = kernel.CompiledSearch(residual, geometry)
    for poses in scene["poses"].values():
        for p in poses:
            dp, error, (j, valid) = compiled.evaluate(warp.image, p)
            dp_ref, error_ref = residual(j, valid)
            assert error == pytest.approx(error_ref, rel=1e-4)
            np.testing.assert_allclose(dp, dp_ref, rtol=0, atol=1e-4 * np.abs(dp_ref).max())
            j_np, valid_np = warp.sample_at(geometry.samples.rows(p))  # the NumPy positions and samples
            np.testing.assert_array_equal(valid, valid_np)
            # the kernel's float64 positions differ from the NumPy projector's float32 ones by ~1e-5 px
            # at this ~300 px face; where that moves a rounded position by 1/32 px the sample moves by
            # up to 1/32 of a neighbour difference (<= 1/32 in [0, 1] units)
            assert np.median(np.abs(j - j_np)) < 1e-6 and np.abs(j - j_np).max() <= 1 / 32


@needs_numba
def test_compiled_residual_matches_the_numpy_residual(scene):
    """The residual alone, as the gl backend's search runs it: rel 1e-4 (float32 products in both)."""
    warp, residual = scene["warp"], scene["residual"]
    compiled = kernel.CompiledResidual(residual)
    for poses in scene["poses"].values():
        for p in poses:
            j, valid = warp.sample_at(scene["geometry"].samples.rows(p))
            dp, error = compiled(j, valid)
            dp_ref, error_ref = residual(j, valid)
            assert error == pytest.approx(error_ref, rel=1e-4)
            np.testing.assert_allclose(dp, dp_ref, rtol=0, atol=1e-4 * np.abs(dp_ref).max())


@needs_numba
def test_compiled_projections_match_the_projectors(scene):
    """The vertices (window extent, landmarks) and the sample positions the gl search takes.

    The vertices are float64 both ways, the same products summed in another order: 1e-9 px.
    The NumPy sample positions are a float32 product at this ~300 px face (ulp 3e-5 px, 28
    terms), the compiled ones float64 rounded once to float32: 1e-3 px.
    """
    residual, geometry = scene["residual"], scene["geometry"]
    compiled = kernel.CompiledSearch(residual, geometry)
    for poses in scene["poses"].values():
        for p in poses:
            np.testing.assert_allclose(compiled.vertex_rows(p), geometry.vertices.rows(p), rtol=0, atol=1e-9)
            # the working window's crop and shrink from the extent: the same integers as window_rect's
            # from the NumPy extent (1e-9 px apart: a rect differs only where an edge lies that near
            # an integer)
            xs, ys = geometry.vertices.rows(p)
            m = 0.2 * p[5]
            bounds = (xs.min() - m, ys.min() - m, xs.max() + m, ys.max() + m)
            for step in (1, 8):
                assert compiled.window_rect(p, 0.2, (480, 640), 64.0, step) == \
                    window_rect(bounds, p[5], (480, 640), 64.0, step)
            xy = compiled.positions(p)
            assert xy.dtype == np.float32 and xy.shape == (2, geometry.layout.n_pixels)
            np.testing.assert_allclose(xy, geometry.samples.rows(p), rtol=0, atol=1e-3)


@needs_numba
def test_compiled_structure_matches_texture_structure(scene, layout):
    """Contrast and sharpness of real warps, all valid and partly valid, gray and RGB: the same
    float64 sums in another order, 1e-9 relative."""
    warp, geometry = scene["warp"], scene["geometry"]
    structure = kernel.CompiledStructure(layout)
    for poses in scene["poses"].values():
        for p in poses:
            j, valid = warp.sample_at(geometry.samples.rows(p))
            for v in (valid, valid & (np.arange(len(valid)) % 3 > 0)):
                ref, got = texture_structure(j, v, layout), structure(j, v)
                assert ref.contrast > 0 and ref.sharpness > 0
                assert got.contrast == pytest.approx(ref.contrast, rel=1e-9)
                assert got.sharpness == pytest.approx(ref.sharpness, rel=1e-9)
    assert structure(j, np.zeros_like(valid)).contrast == 0.0  # under a tenth valid: no structure


@needs_numba
def test_bare_fit_work_is_the_fits_own_work(scene, layout):
    """What ``benchmarks/iteration_floor.py`` counts of a fit besides its evaluations, called bare: the
    window's rect, the structure of the evaluated sample and the vertices, each as the search's own."""
    warp, residual, geometry = scene["warp"], scene["residual"], scene["geometry"]
    compiled = kernel.CompiledSearch(residual, geometry)
    structure = kernel.CompiledStructure(layout)
    p = scene["poses"][False][0]
    q = p.copy()
    q[3] += 2.5
    _, _, (j, valid) = compiled.evaluate(warp.image, q)
    rect, (contrast, sharpness) = compiled.bare_fit_work(p, 0.2, (480, 640), 64.0, 8)()
    vertices = compiled._geometry[2].copy()  # the buffer the fit's landmarks are read from
    assert rect == compiled.window_rect(p, 0.2, (480, 640), 64.0, 8)
    ref = structure(j, valid)
    assert ref.contrast > 0 and (contrast, sharpness) == (ref.contrast, ref.sharpness)  # the same compiled sums
    np.testing.assert_array_equal(vertices, compiled.vertex_rows(p))  # the evaluation left q's there


# -- the whole search on a synthetic clip --------------------------------------------------------

@pytest.fixture(scope="module")
def clip(candide, tmp_path_factory):
    """A 60-frame astronaut sequence to search (seed 0) and gray and RGB person models from another (seed 1)."""
    pytest.importorskip("skimage")
    from glaam.synth.sequence import load_sequence

    dirs = {}
    for seed in (0, 1):
        d = dirs[seed] = tmp_path_factory.mktemp(f"kseq{seed}")
        assert main(["synth", "--out", str(d), "--frames", "60", "--seed", str(seed)]) == 0
    layout = NormalisedLayout(candide)
    sources = collect_faces(candide, [dirs[1]], stride=2).sources
    models = {m: train_active_model(candide, sources, m, CpuWarp(layout), components=0.95)[0] for m in ("gray", "rgb")}
    return load_sequence(dirs[0]), models


@needs_numba
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["gray", "rgb"])
def test_compiled_search_follows_the_numpy_search(candide, clip, mode):
    """From the same perturbed starts the two searches take the same iterations on almost every
    start and end within a thousandth of a pixel of each other.

    The evaluations agree to float32 rounding (above), but a step whose gain lies within that of
    ``min_improvement``, or a sample position on a rounding boundary, can still stop one search
    a step before the other (seen: gray, every start the same, 6e-6 px median; RGB, one start of
    20 a step apart, 0.65 px at its worst vertex).
    """
    seq, models = clip
    active = models[mode]
    warp = CpuWarp(NormalisedLayout(candide))
    searches = {k: FixedUpdateSearch(candide, active, warp, SearchSettings(kernel=k)) for k in ("numpy", "compiled")}
    assert searches["compiled"].kernel == "compiled" and searches["numpy"].kernel == "numpy"
    rng = np.random.default_rng(5)
    frames = list(seq.read_frames(rgb=False))
    same, medians, worst, truth_err = 0, [], [], {"numpy": [], "compiled": []}
    starts = range(0, len(frames), 3)
    for i in starts:
        start = compose(seq.params[i], np.r_[rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.1, 0.1, 6)])
        window = working_window(frames[i], start, mode=mode)
        warp.set_frame(window.image)
        results = {k: s.run(window.to_window(start), active.shape_levels) for k, s in searches.items()}
        a, b = results["numpy"], results["compiled"]
        # the same search from the frame's pixels, converted in the compiled call, with its landmarks:
        # the window's start is the same arithmetic as to_window's, so the same kernel runs from it
        p, fitted = searches["compiled"].fit(window, start, active.shape_levels)
        assert fitted.iterations == b.iterations and fitted.error == pytest.approx(b.error, rel=1e-12)
        np.testing.assert_allclose(p, window.to_frame(b.params), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(fitted.landmarks, searches["numpy"].vertices(p, active.shape_levels),
                                   rtol=0, atol=1e-9)
        # and the sample it ends on, copied out in the same call (float32 samples: 1e-6 is their rounding)
        np.testing.assert_allclose(fitted.sampled[0], b.sampled[0], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(fitted.sampled[1], b.sampled[1])
        assert fitted.structure == pytest.approx(b.structure, rel=1e-9)
        p_ref, reference = searches["numpy"].fit(window, start, active.shape_levels)
        assert reference.landmarks is None and reference.iterations == a.iterations
        np.testing.assert_array_equal(p_ref, window.to_frame(a.params))
        same += a.iterations == b.iterations
        assert all(y <= x for x, y in zip(b.errors, b.errors[1:]))
        assert b.error == pytest.approx(b.errors[-1]) and b.converged
        v = {k: searches["numpy"].vertices(window.to_frame(r.params), active.shape_levels) for k, r in results.items()}
        d = np.linalg.norm(v["numpy"] - v["compiled"], axis=1)
        medians.append(np.median(d))
        worst.append(d.max())
        for k in v:
            truth_err[k].append(np.median(np.linalg.norm(v[k] - seq.landmarks[i], axis=1)))
        j, valid = b.sampled
        assert j.shape == a.sampled[0].shape and valid.all()
        # the compiled search measures the structure of the sample it ends on; the NumPy one leaves it
        ref = texture_structure(j, valid, warp.layout)
        assert a.structure is None and ref.contrast > 0
        assert b.structure.contrast == pytest.approx(ref.contrast, rel=1e-9)
        assert b.structure.sharpness == pytest.approx(ref.sharpness, rel=1e-9)
    assert same >= 0.9 * len(starts)
    assert np.median(medians) < 1e-3 and max(worst) < 1.0  # one step more or less: under a pixel
    # and as far from the truth (each about 0.1 px), start by start
    assert np.median(np.abs(np.subtract(truth_err["compiled"], truth_err["numpy"]))) < 1e-3


@needs_numba
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["gray", "rgb"])
def test_compiled_search_keeps_bounds_and_samples_through_gl(candide, clip, mode, gl):
    """Held within action-unit bounds, the compiled search follows the NumPy one as unbounded
    (above) and leaves no unit outside them (the lip contact, which may move a unit past a bound
    after the clipping, is off here).  Sampling through the GL warp from inside its loop
    (``sample.comp``'s calls, :meth:`GlWarp.compiled_sampling`) it is the same search: GL
    samples as the kernel does (frame_sample.glsl), so the first sample matches the kernel's to
    float32 rounding of values in [0, 1] (2e-6, as above) and the searches agree as two compiled
    ones on one frame: on every start on this host, on most where a GL rounds a last bit apart."""
    from glaam.warp.gl import GlWarp

    seq, models = clip
    active = models[mode]
    warp = CpuWarp(NormalisedLayout(candide))
    gl_warp = GlWarp(NormalisedLayout(candide), gl)
    if gl_warp.compiled_sampling(1) is None:
        gl_warp.close()
        pytest.skip("this GL samples by rasterising: the compiled search does not sample through it")
    searches = {k: FixedUpdateSearch(candide, active, warp, SearchSettings(kernel=k, lip_contact=False))
                for k in ("numpy", "compiled")}
    k = candide.n_action_units
    low, high = np.full(k, -0.15), np.full(k, 0.15)
    rng = np.random.default_rng(11)
    frames = list(seq.read_frames(rgb=False))
    same, medians, clipped, same_gl, apart_gl = 0, [], 0, 0, []
    starts = range(1, len(frames), 4)
    s = searches["compiled"].settings
    compiled = searches["compiled"].compiled(active.shape_levels)
    channels = 3 if mode == "rgb" else 1
    on_gl = kernel.CompiledSearch(searches["compiled"].residual, searches["compiled"].geometry(active.shape_levels),
                                  gl_sampling=gl_warp.compiled_sampling(channels))
    for i in starts:
        start = compose(seq.params[i], np.r_[rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.3, 0.3, 6)])
        window = working_window(frames[i], start, mode=mode)
        warp.set_frame(window.image)
        gl_warp.set_frame(window.image)
        q0 = window.to_window(start)
        clipped += bool((q0[6:] < low).any() or (q0[6:] > high).any())
        for search in searches.values():
            search.bounds = (low, high)
        a, b = (searches[k].run(q0, active.shape_levels) for k in ("numpy", "compiled"))
        for r in (a, b):
            assert (r.params[6:] >= low - 1e-12).all() and (r.params[6:] <= high + 1e-12).all()
        same += a.iterations == b.iterations
        v = [searches["numpy"].vertices(window.to_frame(r.params), active.shape_levels) for r in (a, b)]
        medians.append(np.median(np.linalg.norm(v[0] - v[1], axis=1)))
        j0, valid0 = compiled.evaluate(warp.image, q0)[2]
        # moderngl work between searches (warp.comp binds its own buffers to binding 3, and a
        # frame write its own texture unit): each compiled search binds its sampling again
        gl_warp.warp_many(searches["numpy"].vertices(q0, active.shape_levels)[None])
        j1, valid1 = on_gl.evaluate(None, q0)[2]
        np.testing.assert_array_equal(valid1, valid0)
        np.testing.assert_allclose(j1, j0, rtol=0, atol=2e-6)
        gl_warp.warp_many(searches["numpy"].vertices(q0, active.shape_levels)[None])
        p, e, it, converged, errors, *_, (j, valid), structure = on_gl.run(
            None, q0, s.steps, s.max_iterations, s.min_improvement, s.lip_contact, (low, high))
        assert (p[6:] >= low - 1e-12).all() and (p[6:] <= high + 1e-12).all()
        same_gl += it == b.iterations and converged == b.converged
        v = [searches["numpy"].vertices(window.to_frame(q), active.shape_levels) for q in (p, b.params)]
        apart_gl.append(np.median(np.linalg.norm(v[0] - v[1], axis=1)))
    # its bounds dropped, the search that last ran within them runs as a new one does (the arguments
    # it keeps for the bounds it was given are not left over)
    loop = (s.steps, s.max_iterations, s.min_improvement, s.lip_contact)
    new = kernel.CompiledSearch(searches["compiled"].residual, searches["compiled"].geometry(active.shape_levels))
    np.testing.assert_array_equal(compiled.run(warp.image, q0, *loop)[0], new.run(warp.image, q0, *loop)[0])
    fresh = GlWarp(NormalisedLayout(candide), gl)
    unset = kernel.CompiledSearch(searches["compiled"].residual, searches["compiled"].geometry(active.shape_levels),
                                  gl_sampling=fresh.compiled_sampling(channels))
    with pytest.raises(RuntimeError, match="set_frame"):
        unset.run(None, q0, s.steps, s.max_iterations, s.min_improvement, s.lip_contact)
    fresh.close()
    gl_warp.close()
    assert clipped >= len(starts) // 2  # most starts begin outside the bounds
    assert same >= 0.8 * len(starts) and np.median(medians) < 1e-3
    assert same_gl >= 0.9 * len(starts) and np.median(apart_gl) < 1e-4, (same_gl, np.median(apart_gl))
    for search in searches.values():
        search.bounds = None


# -- selection and fallback ----------------------------------------------------------------------

def test_without_numba_the_numpy_search_runs(candide, layout, monkeypatch, scene):
    """``auto`` falls back to the Python loop; ``compiled`` says what to install; the search still works."""
    monkeypatch.setitem(sys.modules, "numba", None)  # what an import of a missing package finds
    monkeypatch.delitem(sys.modules, "glaam.tracking._jit", raising=False)
    monkeypatch.delenv("GLAAM_KERNEL", raising=False)
    assert not kernel.available() and kernel.default_kernel() == "numpy"
    warp, residual = scene["warp"], scene["residual"]
    search = FixedUpdateSearch(candide, _Active(residual), warp, residual=residual)
    assert search.kernel == "numpy"
    p = scene["poses"][False][0]
    result = search.run(p, None)
    assert result.iterations >= 1 and np.isfinite(result.error) and result.errors[0] >= result.error
    monkeypatch.setenv("GLAAM_KERNEL", "compiled")  # asked for by name: says what to install
    with pytest.raises(GlaamError, match="glaam\\[fast\\]"):
        kernel.default_kernel()
    monkeypatch.delenv("GLAAM_KERNEL")
    with pytest.raises(BackendUnavailableError, match="glaam\\[fast\\]"):
        FixedUpdateSearch(candide, _Active(residual), warp, SearchSettings(kernel="compiled"), residual)
    with pytest.raises(BackendUnavailableError):
        kernel.CompiledSearch(residual, search.geometry(None))


class _Active:
    """The two attributes of an ActiveModel that FixedUpdateSearch reads."""

    def __init__(self, residual):
        self.texture, self.update = residual.texture, None


@needs_numba
def test_the_kernel_is_chosen_by_setting_and_environment(candide, layout, monkeypatch, scene):
    warp, residual = scene["warp"], scene["residual"]
    monkeypatch.delenv("GLAAM_KERNEL", raising=False)  # numba is installed: the compiled search
    assert FixedUpdateSearch(candide, _Active(residual), warp, residual=residual).kernel == "compiled"
    assert FixedUpdateSearch(candide, _Active(residual), warp, SearchSettings(kernel="numpy"),
                             residual).kernel == "numpy"
    monkeypatch.setenv("GLAAM_KERNEL", "compiled")
    assert FixedUpdateSearch(candide, _Active(residual), warp, residual=residual).kernel == "compiled"
    monkeypatch.setenv("GLAAM_KERNEL", "numpy")
    assert FixedUpdateSearch(candide, _Active(residual), warp, residual=residual).kernel == "numpy"
    assert FixedUpdateSearch(candide, _Active(residual), warp, SearchSettings(kernel="compiled"),
                             residual).kernel == "compiled"
    monkeypatch.setenv("GLAAM_KERNEL", "fortran")
    with pytest.raises(GlaamError, match="GLAAM_KERNEL"):
        FixedUpdateSearch(candide, _Active(residual), warp, residual=residual)
    with pytest.raises(ValueError):
        FixedUpdateSearch(candide, _Active(residual), warp, SearchSettings(kernel="fast"), residual)


@pytest.mark.slow
def test_bad_kernel_environment_exits_2(clip, monkeypatch, tmp_path, capsys):
    seq, models = clip
    models["gray"].save(tmp_path / "gray.npz")
    monkeypatch.setenv("GLAAM_KERNEL", "fortran")
    assert main(["track", str(seq.directory / "video.avi"), "--model", str(tmp_path / "gray.npz"),
                 "--out", str(tmp_path / "t"), "--backend", "cpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "GLAAM_KERNEL" in err[0]


def test_a_short_video_is_searched_without_loading_numba(monkeypatch):
    """A video shorter than the frames loading numba pays for is searched with NumPy; a long (or
    unbounded) one compiled where numba is installed; GLAAM_KERNEL decides for every video."""
    monkeypatch.delenv("GLAAM_KERNEL", raising=False)
    assert kernel.kernel_for(kernel.COMPILED_FROM_FRAMES - 1) == "numpy"
    long_one = "compiled" if kernel.available() else "numpy"
    assert kernel.kernel_for(kernel.COMPILED_FROM_FRAMES) == kernel.kernel_for(None) == long_one
    monkeypatch.setenv("GLAAM_KERNEL", "numpy")
    assert kernel.kernel_for(None) == "numpy"
    if kernel.available():
        monkeypatch.setenv("GLAAM_KERNEL", "compiled")
        assert kernel.kernel_for(10) == "compiled"
