"""Synthetic sequences: motion, frames, files, the ``glaam synth`` command."""

import json
from pathlib import Path

import numpy as np
import pytest

from glaam.candide.adaptation import Adaptation
from glaam.candide.pose import pose_points
from glaam.cli import main
from glaam.errors import GlaamError
from glaam.synth import load_sequence, synthesize
from glaam.synth import motion as motion_mod
from glaam.synth.sequence import choose_codec, default_background, read_video

ASSET = Path(__file__).resolve().parents[1] / "glaam" / "assets" / "astronaut.adaptation.json"
SIZE = (128, 96)
FRAMES = 12


@pytest.fixture(scope="module")
def face():
    return pytest.importorskip("skimage.data").astronaut()


@pytest.fixture(scope="module")
def adaptation_file(tmp_path_factory):
    """The real astronaut adaptation, or a hand-placed one (eyes y = 102, chin y = 172)."""
    if ASSET.is_file():
        return ASSET
    path = tmp_path_factory.mktemp("adapt") / "astronaut.adaptation.json"
    Adaptation("skimage:astronaut", {"rx": 0.0, "ry": 0.0, "rz": 0.0, "tx": 225.0, "ty": 112.0, "scale": 68.0},
               image_size=(512, 512)).save(path)
    return path


@pytest.fixture(scope="module")
def adaptation(adaptation_file):
    from glaam.candide.adaptation import load_adaptation

    return load_adaptation(adaptation_file)


# ------------------------------------------------------------------ motion

def test_default_motion_stays_in_its_documented_ranges(candide):
    W, H = 640, 480
    p = motion_mod.default_motion(600, (W, H), 147.0, candide.action_unit_keys, seed=3)
    assert p.shape == (600, 12)
    assert np.abs(p[:, :3]).max() <= np.deg2rad(20) + 1e-12
    assert np.abs(p[:, :3]).max(axis=0).min() > np.deg2rad(10)  # every axis really moves
    assert np.all(np.abs(p[:, 5] / 147.0 - 1) <= 0.2 + 1e-12)
    assert p[:, 3].min() > 0 and p[:, 3].max() < W and p[:, 4].min() > 0 and p[:, 4].max() < H
    jaw = p[:, 6]
    assert jaw.min() >= 0 and 0.4 < jaw.max() <= 0.8
    assert np.abs(p[:, 7:]).max() <= 0.6 and p[:, 7:].min() < -0.2 and p[:, 7:].max() > 0.2
    assert (np.count_nonzero(np.abs(p[:, 6:]) > 1e-9, axis=1) <= 1).all()  # one AU at a time
    # frame 0: frontal, centred, neutral
    assert np.allclose(p[0, :3], 0) and np.allclose(p[0, 3:6], [(W - 1) / 2, (H - 1) / 2, 147.0])
    # smooth: at most about 1.5 degrees a frame
    assert np.abs(np.diff(p[:, :3], axis=0)).max() < np.deg2rad(1.5)


def test_default_motion_is_a_function_of_the_seed(candide):
    keys = candide.action_unit_keys
    a = motion_mod.default_motion(50, (320, 240), 70.0, keys, seed=1)
    assert np.array_equal(a, motion_mod.default_motion(50, (320, 240), 70.0, keys, seed=1))
    assert not np.allclose(a, motion_mod.default_motion(50, (320, 240), 70.0, keys, seed=2))


def test_lighting_ramps_slowly():
    gain, offset = motion_mod.lighting(100)
    assert gain[0] == 1 and offset[0] == 0 and gain[-1] == pytest.approx(0.75) and offset[-1] == pytest.approx(20)
    assert np.all(np.diff(gain) <= 0) and np.abs(np.diff(gain)).max() < 0.01


def test_background_is_textured_and_deterministic():
    a = default_background((160, 120), seed=5)
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8 and a.std() > 15
    assert np.array_equal(a, default_background((160, 120), seed=5))
    assert not np.array_equal(a, default_background((160, 120), seed=6))
    assert default_background((160, 120), 5, channels=1).shape == (120, 160)


# ------------------------------------------------------------------ frames

def test_synthesize_is_deterministic_and_frames_match_their_size(candide, face, adaptation):
    run = lambda seed: list(synthesize(candide, face, adaptation, 6, SIZE, seed, backend="cpu", noise=2.0))
    a, b, c = run(0), run(0), run(1)
    assert len(a) == 6
    for (fa, pa), (fb, pb) in zip(a, b):
        assert fa.shape == (SIZE[1], SIZE[0], 3) and fa.dtype == np.uint8
        assert np.array_equal(fa, fb) and np.array_equal(pa, pb)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_lighting_and_noise_change_what_they_should(candide, face, adaptation):
    from glaam.render import make_renderer
    from glaam.synth.sequence import texture_vertices

    n = 10
    clean = list(synthesize(candide, face, adaptation, n, SIZE, 0, backend="cpu"))
    lit = list(synthesize(candide, face, adaptation, n, SIZE, 0, backend="cpu", lighting=True))
    noisy = list(synthesize(candide, face, adaptation, n, SIZE, 0, backend="cpu", noise=4.0))
    r = make_renderer("cpu", candide, face, texture_vertices(candide, adaptation), SIZE)
    p_last = clean[-1][1]
    mask = r.render_mask(p_last, adaptation.shape_levels(candide))
    (f0, _), (f1, _) = clean[-1], lit[-1]
    assert np.array_equal(f0[~mask], f1[~mask])  # lighting touches the face only
    expected = np.clip(np.rint(0.75 * f0[mask].astype(float) + 20), 0, 255)
    assert np.abs(f1[mask] - expected).max() <= 1
    assert np.array_equal(lit[0][0], clean[0][0])  # the ramp starts at identity
    d = noisy[3][0].astype(float) - clean[3][0]
    assert 3.0 < d.std() < 5.0 and abs(d.mean()) < 0.5


def test_synthesize_refuses_bad_input(candide, face, adaptation):
    # raised by the call itself, before any frame is asked for
    with pytest.raises(GlaamError, match="at least 1"):
        synthesize(candide, face, adaptation, 0, SIZE)
    with pytest.raises(GlaamError, match="noise"):
        synthesize(candide, face, adaptation, 3, SIZE, noise=-1)
    with pytest.raises(GlaamError, match="fitted to a 512x512"):
        synthesize(candide, face[:100], adaptation, 3, SIZE)
    with pytest.raises(GlaamError, match="motion must be"):
        synthesize(candide, face, adaptation, 3, SIZE, motion=np.zeros((2, 12)))
    with pytest.raises(GlaamError, match="background is"):
        synthesize(candide, face, adaptation, 3, SIZE, background=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(GlaamError, match="unknown render backend"):
        synthesize(candide, face, adaptation, 3, SIZE, backend="vulkan")


def test_gl_synthesis_matches_cpu(gl, candide, face, adaptation):
    a = list(synthesize(candide, face, adaptation, 4, SIZE, 0, backend="gl"))
    b = list(synthesize(candide, face, adaptation, 4, SIZE, 0, backend="cpu"))
    for (fa, pa), (fb, pb) in zip(a, b):
        assert np.array_equal(pa, pb)
        assert np.abs(fa.astype(int) - fb).mean() < 0.5  # over the whole frame


# ------------------------------------------------------------------ files and command

def test_the_chosen_codec_is_lossless():
    fourcc, lossless = choose_codec()
    assert lossless, f"no lossless codec in this OpenCV (fell back to {fourcc})"


def synth(out, *extra, adaptation_file=None):
    args = ["synth", "--out", str(out), "--frames", str(FRAMES), "--size", "%dx%d" % SIZE, "--backend", "cpu"]
    if adaptation_file is not None:
        args += ["--adaptation", str(adaptation_file)]
    return main(args + list(extra))


def test_synth_writes_a_readable_sequence_with_its_truth(tmp_path, candide, face, adaptation, adaptation_file):
    out = tmp_path / "seq"
    assert synth(out, "--seed", "4", adaptation_file=adaptation_file) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "sequence.json", "truth.csv", "truth_landmarks.csv", "video.avi"]  # no temporaries left
    seq = load_sequence(out)
    assert seq.meta["frames"] == FRAMES and seq.meta["size"] == list(SIZE) and seq.meta["seed"] == 4
    assert list(seq.frames) == list(range(FRAMES))
    assert seq.keys == ["rx", "ry", "rz", "tx", "ty", "scale", *(f"au_{k}" for k in candide.action_unit_keys)]
    header = (out / "truth_landmarks.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["frame", "x_0"] and header[-1] == "y_112" and len(header) == 227
    # the truth is exactly what synthesize renders, to the last bit
    expected = list(synthesize(candide, face, adaptation, FRAMES, SIZE, 4, backend="cpu"))
    assert np.array_equal(seq.params, np.array([p for _, p in expected]))
    frames = list(seq.read_frames())
    assert len(frames) == FRAMES
    if seq.meta["lossless"]:
        for got, (want, _) in zip(frames, expected):
            assert np.array_equal(got, want)
    # landmarks are the projected model at the truth parameters
    su = adaptation.shape_levels(candide)
    for p, lm in zip(seq.params, seq.landmarks):
        np.testing.assert_array_equal(lm, pose_points(candide.shape(p[6:], su), p)[:, :2])


def test_synth_is_deterministic_given_the_seed(tmp_path, adaptation_file):
    for name in ("a", "b"):
        assert synth(tmp_path / name, "--seed", "9", "--noise", "2", adaptation_file=adaptation_file) == 0
    assert synth(tmp_path / "c", "--seed", "10", adaptation_file=adaptation_file) == 0
    for f in ("truth.csv", "truth_landmarks.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert (tmp_path / "a" / "truth.csv").read_bytes() != (tmp_path / "c" / "truth.csv").read_bytes()
    va, vb = (list(read_video(tmp_path / n / "video.avi")) for n in ("a", "b"))
    assert len(va) == FRAMES and all(np.array_equal(x, y) for x, y in zip(va, vb))


@pytest.mark.skipif(not ASSET.is_file(), reason="glaam/assets/astronaut.adaptation.json missing")
def test_synth_defaults_to_the_astronaut(tmp_path):
    assert synth(tmp_path / "d") == 0
    meta = json.loads((tmp_path / "d" / "sequence.json").read_text())
    assert meta["face"] == "skimage:astronaut" and meta["frames"] == FRAMES


@pytest.mark.parametrize("argv, message", [
    (["--frames", "0"], "--frames"),
    (["--frames", "x"], "--frames"),
    (["--size", "640"], "--size"),
    (["--size", "641x480"], "even"),
    (["--size", "8x8"], "--size"),
    (["--noise", "-1"], "--noise"),
    (["--backend", "vulkan"], "--backend"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "x"), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_missing_inputs_are_one_line_errors(tmp_path, capsys, adaptation_file):
    out = tmp_path / "x"
    assert synth(out, "--face", str(tmp_path / "nope.png"), adaptation_file=adaptation_file) == 2
    err = capsys.readouterr().err
    assert "image not found" in err and "nope.png" in err and err.count("\n") == 1
    assert synth(out, "--face", str(tmp_path / "nope.png")) == 2
    assert "--face needs --adaptation" in capsys.readouterr().err
    assert synth(out, adaptation_file=tmp_path / "none.json") == 2
    assert "adaptation file not found" in capsys.readouterr().err
    bad = tmp_path / "not-an-image.png"
    bad.write_text("hello")
    assert synth(out, "--face", str(bad), adaptation_file=adaptation_file) == 2
    assert "cannot read image" in capsys.readouterr().err
    assert not out.exists()
    assert synth(bad, adaptation_file=adaptation_file) == 2  # --out is a file
    assert "not a folder" in capsys.readouterr().err


def test_load_sequence_rejects_a_folder_without_truth(tmp_path):
    with pytest.raises(GlaamError):
        load_sequence(tmp_path)
    with pytest.raises(GlaamError):
        load_sequence(tmp_path / "missing")


def test_an_interrupted_write_leaves_no_outputs(tmp_path, candide, face, adaptation):
    from glaam.synth import write_sequence

    def frames():
        yield from synthesize(candide, face, adaptation, 3, SIZE, backend="cpu")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_sequence(tmp_path / "out", frames(), candide, size=SIZE)
    assert list((tmp_path / "out").iterdir()) == []


def test_a_gray_face_gives_gray_frames(candide, face, adaptation):
    gray = np.ascontiguousarray(face[..., 1])
    frames = list(synthesize(candide, gray, adaptation, 3, SIZE, backend="cpu", noise=1.0, lighting=True))
    assert all(f.shape == SIZE[::-1] and f.dtype == np.uint8 for f, _ in frames)
