"""``glaam animate``: FAPs deform and turn the model; frames, side-by-side video, errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from glaam.candide.pose import pose_points
from glaam.cli import main
from glaam.fap.animate import FapAnimator, beside_width, held_values
from glaam.fap.encode import FapWriter, fap_animation_units, fap_deformation, fap_units

SIZE = (64, 48)


@pytest.fixture(scope="module")
def anim(candide):
    with FapAnimator(candide, SIZE, "cpu", texture="skin") as a:
        yield a


def write_fap(path: Path, frames) -> Path:
    with FapWriter(path, "test", 25) as w:
        for values in frames:
            w.write(values)
    return path


def read_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            cap.release()
            return out
        out.append(frame)


def run_cli(capsys, *argv):
    rc = main(["animate", *map(str, argv)])
    err = capsys.readouterr().err.strip()
    return rc, err


def test_open_jaw_lowers_the_chin_by_value_mns_disp(candide, anim):
    unit = fap_animation_units(candide)[3]
    k = list(unit.indices).index(10)
    moved = anim.frame_shape({3: 512}) - candide.standard_shape
    expect = 512 * fap_units(candide)["MNS"] * unit.displacements[k]
    np.testing.assert_allclose(moved[10], expect, atol=1e-12)
    assert moved[10, 1] < 0  # down in model units ...
    assert anim.points({3: 512})[10, 1] > anim.points({})[10, 1]  # ... and in the image
    assert np.abs(np.delete(moved, unit.indices, axis=0)).max() == 0


def test_frame_shape_is_the_fap_deformation(candide, anim):
    rng = np.random.default_rng(0)
    values = {f: int(v) for f, v in zip(anim.faps, rng.integers(-300, 300, len(anim.faps)))}
    np.testing.assert_allclose(anim.frame_shape(values) - candide.standard_shape,
                               fap_deformation(candide, values), atol=1e-12)
    assert {3, 4, 5, 6, 31, 53, 59} <= set(anim.faps) and not {23, 48, 49, 50} & set(anim.faps)


def test_faps_without_a_unit_leave_the_shape_alone(candide, anim):
    shape = anim.frame_shape({1: (1, 2, 3, 4), 23: 500, 48: 1000, 49: 1000, 50: 1000, 66: 9})
    np.testing.assert_array_equal(shape, candide.standard_shape)


def test_head_yaw_rotates_about_the_model_origin(candide, anim):
    p = anim.pose({})
    p[1] = 0.2
    got = anim.points({49: 20000})
    np.testing.assert_allclose(got, pose_points(candide.standard_shape, p), atol=1e-9)
    assert got[5, 0] > anim.points({})[5, 0]  # nose tip to the viewer's right (the face's left)
    np.testing.assert_allclose(anim.pose({48: -5000, 50: 3000})[:3], [-0.05, 0, 0.03])


def test_frontal_pose_centres_the_face_at_60_percent_height(anim):
    v = anim.points({})
    assert np.ptp(v[:, 1]) == pytest.approx(0.6 * SIZE[1])
    assert (v[:, 1].min() + v[:, 1].max()) / 2 == pytest.approx((SIZE[1] - 1) / 2)


def test_missing_faps_hold_their_last_value():
    frames = [(0, {3: 100}), (1, {}), (2, {5: 20, 3: 50})]
    assert list(held_values(frames)) == [{3: 100}, {3: 100}, {3: 50, 5: 20}]


def test_render_draws_a_face_of_the_requested_size(candide, anim):
    img = anim.render({3: 400}, "x")
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    face = anim.renderer.render_mask(anim.pose({3: 400}), anim.frame_shape({3: 400}))
    assert 0.08 < face.mean() < 0.4  # a face 60 % of the height, ~0.6 as wide as tall
    assert img[face].mean() > img[~face].mean() + 40  # skin over the dark backdrop
    wide = FapAnimator(candide, (100, 40), "cpu", texture="skin", wireframe=False).render({})
    assert wide.shape == (40, 100, 3)


def test_gl_renders_like_cpu(request, candide, anim):
    request.getfixturevalue("gl")
    with FapAnimator(candide, SIZE, "gl", texture="skin") as g:
        faps = {3: 300, 49: 10000}
        diff = np.abs(g.render(faps).astype(int) - anim.render(faps).astype(int))
    assert diff.mean() < 3


def test_astronaut_texture(candide):
    pytest.importorskip("skimage.data")
    with FapAnimator(candide, SIZE, "cpu", texture="astronaut") as a:
        assert a.texture == "astronaut"
        assert a.render({}).std() > 10


def test_cli_writes_one_frame_per_fap_frame(tmp_path, capsys):
    fap = write_fap(tmp_path / "t.fap", [{3: 100 * i, 49: 2000 * i} for i in range(4)] + [None])
    out = tmp_path / "o" / "anim.mp4"
    rc, err = run_cli(capsys, fap, "--out", out, "--size", "64x48", "--backend", "cpu", "--texture", "skin")
    assert rc == 0, err
    frames = read_frames(out)
    assert len(frames) == 5 and frames[0].shape == (48, 64, 3)
    assert frames[0].std() > 10
    assert sorted(p.name for p in out.parent.iterdir()) == ["anim.mp4"]  # no temporary left behind


def test_cli_beside_pairs_frames_and_pads_with_black(tmp_path, capsys):
    video = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (80, 60))
    for _ in range(3):
        w.write(np.full((60, 80, 3), 200, np.uint8))
    w.release()
    fap = write_fap(tmp_path / "t.fap", [{3: 50 * i} for i in range(5)])
    out = tmp_path / "side.mp4"
    rc, err = run_cli(capsys, fap, "--out", out, "--beside", video, "--size", "64x48",
                      "--backend", "cpu", "--texture", "skin", "--fps", "10")
    assert rc == 0, err
    frames = read_frames(out)
    vw = beside_width((80, 60), 48)
    assert vw == 64 and len(frames) == 5 and frames[0].shape == (48, vw + 64, 3)
    left = [f[4:-4, 4:vw - 4].mean() for f in frames]
    assert min(left[:3]) > 150 and max(left[3:]) < 20
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(10)
    cap.release()


@pytest.mark.parametrize("case", ["missing", "malformed", "nan", "no_video", "suffix"])
def test_cli_bad_input_is_a_one_line_error(tmp_path, capsys, case):
    fap = write_fap(tmp_path / "t.fap", [{3: 100}, {3: 200}, {3: 300}])
    out, extra = tmp_path / "anim.mp4", []
    out.write_bytes(b"old")
    if case == "missing":
        fap = tmp_path / "nope.fap"
    elif case == "malformed":
        lines = fap.read_text().splitlines()
        fap.write_text("\n".join(lines[:3] + ["1 1 1"] + lines[4:]) + "\n")  # a mask of 3 flags
    elif case == "nan":  # fails on the third frame, after two were written
        fap.write_text(fap.read_text().replace("\n2 300\n", "\n2 nan\n"))
    elif case == "no_video":
        extra = ["--beside", tmp_path / "none.mp4"]
    else:
        out = tmp_path / "anim.gif"
    rc, err = run_cli(capsys, fap, "--out", out, "--size", "32x32", "--backend", "cpu",
                      "--texture", "skin", *extra)
    assert rc == 2
    assert err.startswith("glaam: error: ") and "\n" not in err
    assert {"missing": "not found", "malformed": "mask", "nan": "finite", "no_video": "not found",
            "suffix": "unsupported"}[case] in err
    names = sorted(p.name for p in tmp_path.iterdir())
    assert not [n for n in names if n.startswith(".")]  # no temporary left behind
    if case != "suffix":
        assert out.read_bytes() == b"old"  # an existing output is untouched


def test_cli_empty_fap_file(tmp_path, capsys):
    fap = write_fap(tmp_path / "e.fap", [])
    rc, err = run_cli(capsys, fap, "--out", tmp_path / "a.mp4", "--backend", "cpu", "--texture", "skin")
    assert rc == 2 and "no frames" in err and not (tmp_path / "a.mp4").exists()
