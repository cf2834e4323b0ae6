"""Training: mirroring, perturbation, the update matrix's one-step accuracy, GL = CPU."""

from pathlib import Path

import numpy as np
import pytest

from glaam.candide.pose import pose_points
from glaam.cli import main
from glaam.errors import GlaamError
from glaam.training.evaluate import one_step_reduction
from glaam.training.faces import TrainingFace, collect_faces, mirror_face, mirror_partners
from glaam.training.perturbation import PerturbationProtocol, perturbed_params
from glaam.training.trainer import train_active_model
from glaam.warp import CpuWarp, NormalisedLayout

ASSET = Path(__file__).resolve().parents[1] / "glaam" / "assets" / "astronaut.adaptation.json"


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


@pytest.fixture(scope="module")
def sequence(small_sequence):
    """A short astronaut sequence with the default motion (person-specific data)."""
    return small_sequence(64)


@pytest.fixture(scope="module")
def split(candide, sequence):
    faces = collect_faces(candide, [sequence], stride=1).sources
    return faces[0::2], faces[1::4]  # train on even frames, test on frames never trained on


def test_mirror_maps_vertices_onto_their_partners(candide):
    partner = mirror_partners(candide)
    assert np.array_equal(partner[partner], np.arange(candide.n_vertices))
    rng = np.random.default_rng(3)
    p = np.array([0.1, 0.3, -0.2, 200, 150, 80, 0.3, 0.2, -0.1, 0.2, 0.1, -0.2])
    su = rng.uniform(-0.5, 0.5, candide.n_shape_units)
    face = TrainingFace("x", np.zeros((300, 400), np.uint8), p, su)
    mirrored = mirror_face(candide, face)
    v = pose_points(candide.shape(p[6:], su), p)[:, :2]
    w = pose_points(candide.shape(mirrored.params[6:], mirrored.shape_levels), mirrored.params)[:, :2]
    expected = np.column_stack([399 - v[:, 0], v[:, 1]])
    np.testing.assert_allclose(w[partner], expected, atol=1e-9)


def test_perturbed_params_follow_the_paper_protocol():
    proto = PerturbationProtocol()
    assert np.allclose(proto.deltas, np.r_[np.arange(-10, 0), np.arange(1, 11)] / 100)
    p = np.array([0.0, 0.0, 0.0, 100.0, 80.0, 50.0, 0.1])
    rows = perturbed_params(p, proto)
    assert rows.shape == (1 + 7 * 20, 7)
    np.testing.assert_array_equal(rows[0], p)
    # row 1 + k*S + s perturbs parameter k alone
    assert rows[1 + 6 * 20 + 19, 6] == pytest.approx(0.2) and np.allclose(rows[1 + 6 * 20 + 19, :6], p[:6])
    assert rows[1 + 5 * 20, 5] == pytest.approx(50.0 * 0.9)  # scale: relative step


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["gray", "rgb"])
@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_one_step_removes_most_of_a_perturbation(candide, layout, split, mode, backend, request):
    """On held-out synthetic frames, one dp = U r undoes >= 70% of each single perturbation."""
    if backend == "gl":
        from glaam.warp.gl import GlWarp

        warp = GlWarp(layout, request.getfixturevalue("gl"))
    else:
        warp = CpuWarp(layout)
    train, test = split
    active, report = train_active_model(candide, train, mode, warp, components=0.95, mirror=False)
    assert report.faces_used == len(train)
    scores = one_step_reduction(candide, active, warp, test)
    per_param = np.median(scores, axis=(0, 2))
    assert per_param.min() >= 0.7, dict(zip(active.param_names, per_param.round(2)))
    warp.close()


@pytest.mark.slow
def test_gl_and_cpu_training_predict_the_same_updates(candide, layout, split, gl):
    from glaam.texture.residual import CpuResidual
    from glaam.training.trainer import warp_face
    from glaam.warp.gl import GlWarp

    train, test = split
    cpu, glw = CpuWarp(layout), GlWarp(layout, gl)
    a_cpu, _ = train_active_model(candide, train, "gray", cpu, components=0.95, mirror=False)
    a_gl, _ = train_active_model(candide, train, "gray", glw, components=0.95, mirror=False)
    # the same residuals (CPU warps of perturbed test faces) through both models
    rng = np.random.default_rng(0)
    rel = []
    for src in test:
        face = src.load("gray")
        dps = rng.uniform(-0.08, 0.08, (6, a_cpu.n_params))
        from glaam.candide.pose import compose

        tex, valid = warp_face(candide, cpu, face, lambda p: compose(p, dps))
        for model_a, model_b in [(a_cpu, a_gl)]:
            ra, rb = CpuResidual(model_a.texture, model_a.update), CpuResidual(model_b.texture, model_b.update)
            for t, v in zip(tex, valid):
                da, db = ra(t, v)[0], rb(t, v)[0]
                rel.append(np.linalg.norm(da - db) / np.linalg.norm(da))
    assert np.median(rel) <= 0.05, np.median(rel)
    glw.close()


def test_model_file_round_trips_exactly(candide, layout, split, tmp_path):
    from glaam.activemodel import load_active_model

    train, _ = split
    active, _ = train_active_model(candide, train[:8], "rgb", CpuWarp(layout), components=5, mirror=False)
    path = tmp_path / "m.npz"
    active.save(path)
    back = load_active_model(path)
    for name in ("mean", "components", "variances"):
        np.testing.assert_array_equal(getattr(back.texture, name), getattr(active.texture, name))
    np.testing.assert_array_equal(back.update, active.update)
    np.testing.assert_array_equal(back.gradient, active.gradient)
    np.testing.assert_array_equal(back.shape_levels, active.shape_levels)
    assert back.param_names == active.param_names and back.mode == "rgb"
    assert back.protocol == active.protocol and back.training == active.training


def test_a_person_model_records_its_labels_range(candide, layout, split, sequence):
    """With ``record_range``, a person model keeps its training labels' action-unit range (what the
    tracker holds its fits within); a model with mirrored faces (many people's) or without the
    flag keeps none, and the tracker then bounds nothing."""
    from glaam.synth.sequence import load_sequence
    from glaam.tracking.tracker import Plausibility, action_unit_bounds

    train, _ = split
    truth = load_sequence(sequence).params[0::2][:8, 6:]  # the labels of train[:8]
    person, _ = train_active_model(candide, train[:8], "gray", CpuWarp(layout), components=3, mirror=False,
                                   record_range=True)
    low, high = (np.array(v) for v in person.training["action_unit_range"])
    np.testing.assert_allclose(low, truth.min(axis=0), atol=5e-5)  # 4 decimals
    np.testing.assert_allclose(high, truth.max(axis=0), atol=5e-5)
    assert person.is_person_model and (high > low).any()
    bounds = action_unit_bounds(person, Plausibility())
    assert bounds is not None and (bounds[0] <= low).all() and (bounds[1] >= high).all()
    for kwargs in ({"mirror": True, "record_range": True}, {"mirror": False}):
        other, _ = train_active_model(candide, train[:8], "gray", CpuWarp(layout), components=3, **kwargs)
        assert "action_unit_range" not in other.training and action_unit_bounds(other, Plausibility()) is None


def test_glaam_train_records_a_person_models_range(sequence, tmp_path):
    """``glaam train`` of one person's labelled frames (a synthetic sequence: not mirrored) records
    the range; mirrored (``--mirror yes``: many people's faces) it does not."""
    from glaam.activemodel import load_active_model

    for mirror, recorded in (("auto", True), ("yes", False)):
        path = tmp_path / f"{mirror}.npz"
        assert main(["train", str(sequence), "--out", str(path), "--components", "3", "--stride", "8",
                     "--mirror", mirror, "--backend", "cpu"]) == 0
        assert ("action_unit_range" in load_active_model(path).training) == recorded


def test_threads_train_the_model_one_thread_trains(candide, layout, split, monkeypatch):
    """Faces warped in several threads are summed in their order: the same model, bit for bit
    (sums in one order), as one thread makes; a bad GLAAM_THREADS is a clear error."""
    train, _ = split
    models = {}
    for threads in ("1", "3"):
        monkeypatch.setenv("GLAAM_THREADS", threads)
        models[threads], report = train_active_model(candide, train[:12], "gray", CpuWarp(layout), components=4,
                                                     mirror=True)
        assert report.faces_used == 24
    np.testing.assert_array_equal(models["3"].update, models["1"].update)
    np.testing.assert_array_equal(models["3"].texture.mean, models["1"].texture.mean)
    np.testing.assert_array_equal(models["3"].shape_levels, models["1"].shape_levels)
    monkeypatch.setenv("GLAAM_THREADS", "many")
    with pytest.raises(GlaamError, match="GLAAM_THREADS"):
        train_active_model(candide, train[:4], "gray", CpuWarp(layout), components=2, mirror=False)


def test_bad_model_files_give_clear_errors(candide, layout, split, tmp_path):
    import json
    import zipfile

    from glaam.activemodel import load_active_model

    train, _ = split
    active, _ = train_active_model(candide, train[:4], "gray", CpuWarp(layout), components=3, mirror=False)
    good = tmp_path / "good.npz"
    active.save(good)
    data = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "text.npz").write_text("not a model")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    future = tmp_path / "future.npz"
    with zipfile.ZipFile(good) as z:
        arrays = {n[:-4]: np.load(z.open(n), allow_pickle=False) for n in z.namelist()}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 99
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(future, **arrays)
    for name, words in [("trunc.npz", "truncated"), ("text.npz", "not an .npz archive"), ("other.npz", "missing"),
                        ("future.npz", "version 99"), ("absent.npz", "not found")]:
        with pytest.raises(GlaamError, match=words):
            load_active_model(tmp_path / name)


def test_bad_training_inputs(candide, tmp_path, shared_dir, capsys):
    faces = shared_dir / "data" / "faces-300w" / "afw"
    # a .pts whose image is missing: reported and skipped, the others train
    (tmp_path / "orphan_1.pts").write_text("\n".join("10 20" for _ in range(68)) + "\n")
    listing = collect_faces(candide, [tmp_path / "orphan_1.pts", faces / "1051618982_1.pts"])
    assert len(listing.sources) == 1 and "orphan_1.pts" in listing.skipped[0][0]
    # 67 points: the face is skipped with the reader's error
    bad = tmp_path / "short"
    bad.mkdir()
    lines = (faces / "1051618982_1.pts").read_text().splitlines()
    (bad / "face_1.pts").write_text("\n".join(lines[:67]) + "\n")
    (bad / "face.jpg").write_bytes((faces / "1051618982_1.jpg").read_bytes())
    (bad / "broken_1.pts").write_text("\n".join(lines) + "\n")
    (bad / "broken.jpg").write_bytes(b"this is not a jpeg")
    out = tmp_path / "m.npz"
    assert main(["train", str(bad), "--out", str(out), "--backend", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "68" in err and "cannot decode image" in err and "usable training faces" in err
    assert not out.exists()
    # an empty folder: one clear error
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", str(empty), "--out", str(out), "--backend", "cpu"]) == 2
    assert "no training faces" in capsys.readouterr().err


def test_sample_points_are_made_once_a_shape_and_few_are_kept(candide, layout):
    """Training's projectors: one per person shape, reused for every face of it, and only the
    last ``KEPT`` shapes' kept (a generic model's faces each have their own)."""
    from glaam.training.trainer import SamplePoints

    points = SamplePoints(candide, layout)
    rng = np.random.default_rng(8)
    shapes = [rng.uniform(-0.5, 0.5, candide.n_shape_units) for _ in range(SamplePoints.KEPT + 3)]
    first = points(shapes[0])
    assert points(shapes[0].copy()) is first and first.n_points == layout.n_pixels
    for s in shapes[1:]:
        points(s)
    assert len(points._made) == SamplePoints.KEPT
    assert points(shapes[-1]) is points(shapes[-1]) and points(shapes[0]) is not first
