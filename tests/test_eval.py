"""The reference-keypoint metric (:mod:`glaam.eval.reference`) and ``glaam eval``.

Fake tracks are built from the real reference CSVs (read in place from
``../shared``): the reference keypoints written at their CANDIDE-3 vertices
of a ``landmarks.csv``, then shifted, jittered or dropped by known amounts.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from glaam.errors import GlaamError
from glaam.eval import reference as ev

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REF_DIR = SHARED / "data" / "video" / "reference"
N_VERTICES = 113


def _need(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"reference keypoints not found: {path} (../shared/data/video/reference is absent)")
    return path


@pytest.fixture(scope="module")
def keypoints():
    return ev.load_keypoints(_need(REF_DIR / "keypoints.csv"))


@pytest.fixture(scope="module", params=["grid_bbaf2n", "cap13_edit2"])
def reference(request, keypoints):
    return ev.load_reference(_need(REF_DIR / f"{request.param}.csv"), keypoints)


def write_track(directory: Path, reference, keypoints, points=None, failed=(), drop=(), blank=(),
                success_words=("1", "0")) -> Path:
    """A fake glaam output folder: ``points`` ``(n, K, 2)`` (default the reference) at the mapped
    vertices, 0 at the others; ``failed`` frames get success=0, ``drop`` frames no row,
    ``blank`` frames empty landmark fields."""
    directory.mkdir(parents=True, exist_ok=True)
    points = reference.points if points is None else points
    verts = [k.vertex for k in keypoints]
    head = ["frame"] + [f"x_{i}" for i in range(N_VERTICES)] + [f"y_{i}" for i in range(N_VERTICES)]
    lm, par = [",".join(head)], ["frame,timestamp,success,reinit,iterations,error"]
    for i, f in enumerate(reference.frames):
        if f in drop:
            continue
        V = np.zeros((N_VERTICES, 2))
        V[verts] = points[i]
        cells = ["" for _ in range(2 * N_VERTICES)] if f in blank else [f"{v:.6f}" for v in V.T.ravel()]
        lm.append(",".join([str(f)] + cells))
        ok = success_words[1] if f in failed or f in blank else success_words[0]
        par.append(f"{f},{f / 25:.3f},{ok},0,3,0.01")
    (directory / "landmarks.csv").write_text("\n".join(lm) + "\n")
    (directory / "params.csv").write_text("\n".join(par) + "\n")
    return directory


def test_keypoints_file_lists_22_vertices(keypoints):
    assert len(keypoints) == 22
    by_name = {k.name: k.vertex for k in keypoints}
    assert (by_name["upper_lip_inner"], by_name["lower_lip_inner"]) == (87, 40)
    assert all(0 <= k.vertex < N_VERTICES for k in keypoints)


def test_reference_itself_scores_zero(tmp_path, reference, keypoints):
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints)), keypoints)
    s = e.summary()
    assert s["frames"] == s["frames_compared"] == reference.found.sum() and s["failed"] == 0
    assert s["median_error"] < 1e-6 and s["p90"] < 1e-6 and s["frac_above_0.10"] == 0
    assert s["lip_r"] == pytest.approx(1.0, abs=1e-6)


def test_constant_offset_is_removed(tmp_path, reference, keypoints):
    shift = np.random.default_rng(0).normal(0, 8, size=(len(keypoints), 2))  # pixels, per keypoint
    track = write_track(tmp_path, reference, keypoints, reference.points + shift)
    e = ev.evaluate(reference, ev.load_track(track), keypoints)
    assert np.nanmax(e.errors) < 1e-6
    np.testing.assert_allclose(e.offsets, shift, atol=1e-5)
    # a signed opening moves by a constant (up to the face's roll): r stays 1
    assert e.lip_r == pytest.approx(1.0, abs=5e-3)
    assert e.lip_r_distance == pytest.approx(1.0, abs=1e-6)  # the offsets removed first


def test_lip_opening_is_signed(tmp_path, reference, keypoints):
    """A mouth opening three times as wide as the reference's: the signed opening stays
    perfectly correlated; the offset-removed distance, re-centred on the reference's mean
    opening, crosses zero on the near-closed frames and folds."""
    names = [k.name for k in keypoints]
    up, lo = names.index("upper_lip_inner"), names.index("lower_lip_inner")
    pts = reference.points.copy()
    pts[:, lo] = pts[:, up] + 3.0 * (pts[:, lo] - pts[:, up])
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints, pts)), keypoints)
    assert e.lip_r == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(e.opening_track[e.compared], 3.0 * e.opening_ref[e.compared], atol=1e-6)
    assert e.lip_r_distance < 0.97


def test_au_proxies_of_the_reference_itself_correlate_exactly(tmp_path, reference, keypoints):
    """The track written at the reference's own points: every proxy series is the reference's."""
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints)), keypoints)
    s = e.summary()
    for k in ev.PROXIES:
        assert s[f"{k}_r"] == pytest.approx(1.0, abs=1e-9), k


def test_au_proxies_follow_their_own_points(tmp_path, reference, keypoints):
    """Brows scaled away from the lids by 1.5x (about the lid): brow r stays ~1 (the proxy is
    linear in the brow-lid gap, the IOD the same); brows moved at random by 0.05 IOD each frame,
    a few times the reference's own brow motion (0.004-0.03 IOD std over the shared clips):
    brow r falls, and the mouth proxies, whose points did not move, stay exactly 1."""
    names = [k.name for k in keypoints]
    brows = [names.index(f"brow_{p}_{s}") for p in ("inner", "top", "outer") for s in "lr"]
    lids = {s: names.index(f"upper_lid_{s}") for s in "lr"}
    pts = reference.points.copy()
    for b in brows:
        lid = lids[names[b][-1]]
        pts[:, b] = pts[:, lid] + 1.5 * (pts[:, b] - pts[:, lid])
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path / "scaled", reference, keypoints, pts)), keypoints)
    assert e.proxy_r["brow_r"] == pytest.approx(1.0, abs=1e-9)
    iod = np.linalg.norm(reference.points[:, names.index("eye_outer_l")]
                         - reference.points[:, names.index("eye_outer_r")], axis=1)
    pts = reference.points.copy()
    noise = np.random.default_rng(3).normal(0.0, 0.05, size=(len(pts), 1))
    pts[:, brows, 1] += noise * iod[:, None]  # the same shift of all six brow points, pixels
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path / "noisy", reference, keypoints, pts)), keypoints)
    assert e.proxy_r["brow_r"] < 0.5
    for k in ("width_r", "corner_r", "upper_lip_r"):
        assert e.proxy_r[k] == pytest.approx(1.0, abs=1e-9), k


def test_face_down_is_the_eye_line_turned_chinwards():
    d = ev.face_down(np.array([[10.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 5.0]]))
    np.testing.assert_allclose(d, [[0.0, 1.0], [1.0, 0.0]])  # level eyes: +y; eye line up: +x


def test_alternating_displacement_gives_exact_error(tmp_path, reference, keypoints):
    """+a, -a pixels in x on alternate frames (zero mean over an even count): e_t = a / IOD_t."""
    n = len(reference.frames) // 2 * 2
    sign = np.where(np.arange(len(reference.frames)) % 2 == 0, 1.0, -1.0)
    a = 3.0
    pts = reference.points + (a * sign)[:, None, None] * np.array([1.0, 0.0])
    drop = set(reference.frames[n:].tolist())  # keep an even number of frames
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints, pts, drop=drop)),
                    keypoints)
    iod = np.linalg.norm(reference.points[:, [k.name for k in keypoints].index("eye_outer_l")]
                         - reference.points[:, [k.name for k in keypoints].index("eye_outer_r")], axis=1)
    np.testing.assert_allclose(e.errors[:n], a / iod[:n], rtol=1e-5)
    assert e.summary()["failed"] == len(drop) and e.summary()["missing_in_track"] == len(drop)


def test_noise_of_known_size(tmp_path, reference, keypoints):
    """Isotropic noise of sigma * IOD_t per coordinate: e_t ~ sigma * sqrt(pi / 2) (Rayleigh mean)."""
    sigma = 0.02
    iod = np.linalg.norm(reference.points[:, [k.name for k in keypoints].index("eye_outer_l")]
                         - reference.points[:, [k.name for k in keypoints].index("eye_outer_r")], axis=1)
    noise = np.random.default_rng(1).normal(0, 1, reference.points.shape) * sigma * iod[:, None, None]
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints,
                                                         reference.points + noise)), keypoints)
    expected = sigma * math.sqrt(math.pi / 2)
    s = e.summary()
    assert s["median_error"] == pytest.approx(expected, rel=0.06)
    assert s["frac_above_0.10"] == 0 and s["p90"] > s["median_error"]


def test_failed_frames_are_counted_as_above(tmp_path, reference, keypoints):
    f = reference.frames
    failed, blank = {int(f[3]), int(f[10])}, {int(f[20])}
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path, reference, keypoints, failed=failed,
                                                         blank=blank, success_words=("true", "false"))),
                    keypoints)
    s = e.summary()
    assert s["failed"] == 3 and s["frames_compared"] == s["frames"] - 3 and s["missing_in_track"] == 0
    assert s["frac_above_0.10"] == pytest.approx(3 / s["frames"])
    assert s["median_error"] < 1e-6  # failures do not enter the median
    assert np.isinf(e.errors[[3, 10, 20]]).all()


def test_track_longer_or_shorter_than_reference(tmp_path, reference, keypoints):
    # shorter: the tracker stopped early; the missing tail counts as failed
    tail = set(reference.frames[-5:].tolist())
    e = ev.evaluate(reference, ev.load_track(write_track(tmp_path / "short", reference, keypoints,
                                                         drop=tail)), keypoints)
    assert e.summary()["failed"] == 5 and e.summary()["median_error"] < 1e-6
    # longer: extra track frames with no reference row are ignored, with a warning
    d = write_track(tmp_path / "long", reference, keypoints)
    with open(d / "landmarks.csv", "a") as fh:
        fh.write(",".join([str(int(reference.frames.max()) + 1)] + ["1"] * 2 * N_VERTICES) + "\n")
    e = ev.evaluate(reference, ev.load_track(d), keypoints)
    assert e.summary()["failed"] == 0 and any("no reference row" in w for w in e.warnings)


def test_landmarks_without_params_are_accepted(tmp_path, reference, keypoints):
    d = write_track(tmp_path, reference, keypoints)
    (d / "params.csv").unlink()
    assert ev.load_track(d).success.all()


@pytest.mark.parametrize("damage", ["header", "number", "fields", "duplicate", "success", "empty"])
def test_malformed_csv_is_a_glaam_error(tmp_path, reference, keypoints, damage):
    d = write_track(tmp_path, reference, keypoints)
    lm = (d / "landmarks.csv").read_text().splitlines()
    par = (d / "params.csv").read_text().splitlines()
    if damage == "header":
        lm[0] = lm[0].replace("x_5", "q_5")
    elif damage == "number":
        lm[2] = lm[2].replace(",", ",abc", 1)
    elif damage == "fields":
        lm[2] = lm[2] + ",1.0"
    elif damage == "duplicate":
        lm[3] = lm[2]
    elif damage == "success":
        par[2] = par[2].replace(",1,", ",maybe,")
    elif damage == "empty":
        lm = []
    (d / "landmarks.csv").write_text("\n".join(lm) + "\n" if lm else "")
    (d / "params.csv").write_text("\n".join(par) + "\n")
    with pytest.raises(GlaamError):
        ev.load_track(d)


def test_malformed_reference_is_a_glaam_error(tmp_path, keypoints):
    bad = tmp_path / "ref.csv"
    bad.write_text("frame,found,chin_x\n0,1,3\n")
    with pytest.raises(GlaamError, match="not a reference"):
        ev.load_reference(bad, keypoints)
    with pytest.raises(GlaamError, match="not found"):
        ev.load_reference(tmp_path / "missing.csv", keypoints)
    (tmp_path / "kp.csv").write_text("name,mediapipe_facemesh_index,candide3_vertex\nchin,152,ten\n")
    with pytest.raises(GlaamError):
        ev.load_keypoints(tmp_path / "kp.csv")


def test_too_few_vertices_is_a_glaam_error(tmp_path, reference, keypoints):
    d = tmp_path / "t"
    d.mkdir()
    (d / "landmarks.csv").write_text("frame,x_0,y_0\n0,1,2\n")
    with pytest.raises(GlaamError, match="vertices"):
        ev.evaluate(reference, ev.load_track(d), keypoints)


def test_pearson_edge_cases():
    assert math.isnan(ev.pearson([1, 1, 1], [1, 2, 3])) and math.isnan(ev.pearson([1, 2], [1, 2]))
    assert ev.pearson([1, 2, 3, 4], [2, 4, 6, 8.5]) > 0.99


def glaam(*args):
    return subprocess.run([sys.executable, "-m", "glaam", *args], capture_output=True, text=True, timeout=120)


def test_cli_eval_track_dirs(tmp_path, keypoints):
    ref = ev.load_reference(_need(REF_DIR / "grid_bbaf2n.csv"), keypoints)
    write_track(tmp_path / "grid_bbaf2n", ref, keypoints, failed={int(ref.frames[0])})
    out = tmp_path / "report"
    r = glaam("eval", str(tmp_path / "grid_bbaf2n"), "--data", str(REF_DIR.parent), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "| clip | frames | failed | median | p90 | >0.10 | lip r | brow r | width r | corner r | upper lip r |" in r.stdout
    assert "| grid_bbaf2n | 75 | 1 |" in r.stdout
    doc = json.loads((out / "eval.json").read_text())
    assert doc["clips"]["grid_bbaf2n"]["failed"] == 1 and (out / "eval.md").is_file()
    assert "IOD" in doc["metric"]
    # 1 failure in 75 frames is 1.3%: passes <= 2%; lip r = 1
    assert all(a["passed"] for a in doc["acceptance"])


def test_cli_eval_missing_reference_is_one_line_error(tmp_path):
    d = tmp_path / "no_such_clip"
    d.mkdir()
    (d / "landmarks.csv").write_text("frame,x_0,y_0\n")
    r = glaam("eval", str(d), "--data", str(tmp_path))
    assert r.returncode == 2 and r.stderr.startswith("glaam: error: reference keypoints")
    r = glaam("eval", str(d), "--reference", str(tmp_path / "nope.csv"))
    assert r.returncode == 2 and "nope.csv" in r.stderr
    r = glaam("eval", "--clips", "--data", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "not found" in r.stderr


@pytest.mark.slow
def test_cli_eval_clips_reuses_tracks_and_reports_failures(tmp_path, keypoints):
    """``--clips`` on a data folder of links to the real references and placeholder videos:
    prepared tracks are reused, a clip the tracker cannot read is an error row and exit 1."""
    data, out = tmp_path / "data", tmp_path / "out"
    (data / "grid").mkdir(parents=True)
    (data / "reference").mkdir()
    for name in ("keypoints", "cap13_edit2", "grid_bbaf2n", "grid_lbax4n"):
        (data / "reference" / f"{name}.csv").symlink_to(_need(REF_DIR / f"{name}.csv"))
    for video in ("cap13_edit2.mp4", "grid/bbaf2n.mpg", "grid/lbax4n.mpg"):
        (data / video).write_bytes(b"")  # never decoded: tracks are reused, or tracking fails
    for name in ("cap13_edit2", "grid_bbaf2n"):
        write_track(out / name, ev.load_reference(REF_DIR / f"{name}.csv", keypoints), keypoints)
    r = glaam("eval", "--clips", "--data", str(data), "--out", str(out), "--reuse", "--clip", "cap*",
              "--clip", "grid_bbaf2n")
    assert r.returncode == 0, r.stderr
    assert "| **all** (pooled) | 840 | 0 |" in r.stdout and "lip_r >= 0.85 on every GRID clip: PASS" in r.stdout
    r = glaam("eval", "--clips", "--data", str(data), "--out", str(out), "--reuse")
    assert r.returncode == 1
    assert "| grid_lbax4n: glaam track exited" in r.stdout
    doc = json.loads((out / "eval.json").read_text())
    assert set(doc["clips"]) == {"cap13_edit2", "grid_bbaf2n"} and "grid_lbax4n" in doc["errors"]
    assert [a["passed"] for a in doc["acceptance"]] == [False, False, False]  # an unevaluated clip fails
    (data / "reference" / "grid_lbax4n.csv").unlink()
    r = glaam("eval", "--clips", "--data", str(data), "--out", str(out), "--reuse")
    assert r.returncode == 2 and "reference keypoints missing" in r.stderr and "grid_lbax4n" in r.stderr
