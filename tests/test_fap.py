"""MPEG-4 FAPs from CANDIDE-3: FAP units, the AU-to-FAP map, head angles, the FAP file."""

from __future__ import annotations

import numpy as np
import pytest

from glaam.candide.model import CandideModel
from glaam.errors import GlaamError
from glaam.fap.encode import (
    HEAD_FAPS,
    N_FAPS,
    TRACKED_FAPS,
    AuToFap,
    FapWriter,
    fap_animation_units,
    fap_deformation,
    fap_units,
    head_angles,
    head_faps,
    read_fap,
)

#: CANDIDE-3 lip vertices (outer and inner contours, Appendix B groups 2 and 8).
LIP_VERTICES = [7, 8, 31, 33, 40, 64, 66] + list(range(79, 90))


@pytest.fixture(scope="module")
def au2fap(candide) -> AuToFap:
    return AuToFap(candide)


def _sigma(model: CandideModel, **levels) -> np.ndarray:
    s = np.zeros(model.n_action_units)
    for k, v in levels.items():
        s[model.action_unit_keys.index(k)] = v
    return s


def test_fap_units_positive_and_plausible(candide):
    u = fap_units(candide)
    assert set(u) == {"MNS", "MW", "ENS", "ES", "IRISD", "AU"}
    assert u["AU"] == 1e-5
    d = {k: v * 1024 for k, v in u.items() if k != "AU"}
    assert all(v > 0 for v in d.values())
    # adult face proportions: pupils ~63 mm apart, mouth ~50 mm wide, eyes
    # ~40 mm above the nose base, nose-to-lips ~15-20 mm, iris ~12 mm
    assert d["ES"] > d["MW"] > d["ENS"] > d["MNS"] > d["IRISD"]
    assert 1.1 < d["ES"] / d["MW"] < 1.5
    assert 0.1 < d["IRISD"] / d["ES"] < 0.25  # CANDIDE: 0.14 (a smallish iris)
    # the face is about 1.2 model units wide: the pupils sit about half of that apart
    assert 0.4 < d["ES"] < 0.8


def test_fap_units_follow_a_person_shape(candide):
    wide = candide.standard_shape.copy()
    wide[:, 0] *= 1.5
    u0, u1 = fap_units(candide), fap_units(candide, wide)
    assert u1["MW"] == pytest.approx(1.5 * u0["MW"]) and u1["MNS"] == pytest.approx(u0["MNS"])
    flat = candide.standard_shape.copy()
    flat[:, 1] = 0
    with pytest.raises(GlaamError, match="MNS"):
        fap_units(candide, flat)


def test_fap_unit_interpretation(candide):
    """``v * FAPU * d``: open_jaw 1024 lowers the chin one MNS; eyelids 512 + 512 close the eye."""
    u = fap_units(candide)
    s = candide.standard_shape
    jaw = fap_deformation(candide, {3: 1024})
    assert jaw[10] == pytest.approx([0, -(s[6, 1] - s[87, 1]), 0])
    eye = fap_deformation(candide, {19: 512, 21: 512})  # close_t_l_eyelid + close_b_l_eyelid
    gap_before = s[21, 1] - s[22, 1]
    gap_after = (s[21, 1] + eye[21, 1]) - (s[22, 1] + eye[22, 1])
    assert abs(gap_after) < 0.05 * gap_before
    # every FAP displacement in the file is a direction (|d| <= ~1), not a distance
    for d in fap_animation_units(candide).values():
        assert np.abs(d.displacements).max() <= 1.0 + 1e-9
    assert u["MNS"] * 1024 == pytest.approx(s[6, 1] - s[87, 1])


def test_jaw_drop_gives_open_jaw_and_reconstructs_the_mouth(candide, au2fap):
    p = np.zeros(6 + candide.n_action_units)
    p[6:] = _sigma(candide, jaw_drop=1.0)
    values = au2fap.fap_values(p)
    assert values[3] > 300  # open_jaw, positive = down
    assert values[5] < 0  # raise_b_midlip: the bottom lip goes down
    assert all(values[f] == 0 for f in (31, 32, 33, 34, 35, 36, 37, 38))  # brows still
    target = candide.shape(p[6:]) - candide.standard_shape
    rec = fap_deformation(candide, values)
    err = rec[LIP_VERTICES] - target[LIP_VERTICES]
    assert np.linalg.norm(err) < 0.1 * np.linalg.norm(target[LIP_VERTICES])
    assert np.abs(err[:, :2]).max() < 1e-3  # in the image plane (x, y) nearly exact


@pytest.mark.parametrize("key, fap, sign", [
    ("lip_stretcher", 53, +1),  # stretch_l_cornerlip_o: corner to the face's left
    ("lip_corner_depressor", 59, -1),  # raise_l_cornerlip_o: corners go down
    ("upper_lip_raiser", 4, -1),  # lower_t_midlip: the top lip goes up
    ("outer_brow_raiser", 35, +1),  # raise_l_o_eyebrow
    ("brow_lowerer", 31, -1),  # raise_l_i_eyebrow
    ("brow_lowerer", 37, +1),  # squeeze_l_eyebrow
])
def test_each_action_unit_drives_the_expected_fap(candide, au2fap, key, fap, sign):
    p = np.zeros(6 + candide.n_action_units)
    p[6:] = _sigma(candide, **{key: 1.0})
    assert np.sign(au2fap.fap_values(p)[fap]) == sign


def test_au2fap_is_linear_and_limited_to_the_tracked_faps(candide, au2fap):
    assert set(au2fap.faps) <= set(TRACKED_FAPS)
    assert au2fap.matrix.shape == (len(au2fap.faps), candide.n_action_units)
    assert 15 not in au2fap.faps  # shift_jaw: no tracked unit moves the jaw sideways
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, candide.n_action_units))
    assert au2fap.fap_floats(a + 2 * b) == pytest.approx(au2fap.fap_floats(a) + 2 * au2fap.fap_floats(b))
    assert au2fap.mask_faps() == tuple(sorted(au2fap.faps + HEAD_FAPS))
    with pytest.raises(ValueError):
        au2fap.fap_values(np.zeros(5))


def test_head_angles_round_trip(au2fap, candide):
    angles = np.array([0.1234, -0.3, 0.05])
    v = head_faps(angles)
    assert v == {48: 12340, 49: -30000, 50: 5000}
    assert head_angles(v) == pytest.approx(angles, abs=1e-5)
    p = np.concatenate([angles, [200.0, 150.0, 90.0], np.zeros(candide.n_action_units)])
    got = au2fap.fap_values(p)
    assert head_angles(got) == pytest.approx(angles, abs=0.5e-5)
    assert all(got[f] == 0 for f in au2fap.faps)  # neutral face: all zero


def test_fap_file_round_trip(tmp_path):
    path = tmp_path / "out.fap"
    frames = [{3: 120, 48: -500, 49: 7}, None, {5: -3, 60: 1024}, {}]
    with FapWriter(path, "my clip", 25.0) as w:
        for f in frames:
            w.write(f)
        assert not path.exists()  # only at close
    assert not list(tmp_path.glob(".*"))  # no temporary left
    lines = path.read_text().splitlines()
    assert lines[0] == "2.1 my_clip 25 4"
    assert len(lines) == 1 + 2 * 4
    assert all(len(lines[i].split()) == N_FAPS for i in (1, 3, 5, 7))
    assert lines[3] == " ".join(["0"] * N_FAPS) and lines[4] == "1"
    header, got = read_fap(path)
    assert (header.version, header.name, header.fps, header.n_frames) == ("2.1", "my_clip", 25.0, 4)
    assert got == [(0, {3: 120, 48: -500, 49: 7}), (1, {}), (2, {5: -3, 60: 1024}), (3, {})]


def test_fap_writer_drops_a_half_written_frame(tmp_path):
    path = tmp_path / "x.fap"
    w = FapWriter(path, "x", 30)
    w.write({3: 1})
    state = w.state
    w.write({3: 2})
    w.restore(state)  # as if the second frame had been interrupted
    w.write({3: 3})
    w.close()
    header, got = read_fap(path)
    assert header.n_frames == 2 and got == [(0, {3: 1}), (1, {3: 3})]


def test_fap_writer_rejects_high_level_faps(tmp_path):
    w = FapWriter(tmp_path / "x.fap", "x", 25)
    with pytest.raises(ValueError):
        w.write({1: 3})
    w.discard()
    assert not list(tmp_path.iterdir())


def test_read_fap_high_level_and_comments(tmp_path):
    mask = ["0"] * N_FAPS
    mask[0] = mask[1] = mask[47] = "1"
    text = "# made by hand\n2.1 hand 25 1\n" + " ".join(mask) + "\n0 1 2 30 0 3 40 0 0 0 1 -99\n"
    (tmp_path / "h.fap").write_text(text)
    header, got = read_fap(tmp_path / "h.fap")
    assert header.n_frames == 1
    assert got == [(0, {1: (1, 2, 30, 0), 2: (3, 40, 0, 0, 0, 1), 48: -99})]


@pytest.mark.parametrize("text, where", [
    ("", "empty"),
    ("2.1 x 25\n", ":1"),
    ("2.1 x 25 1\n0 1 0\n0\n", ":2"),
    ("2.1 x 25 1\n" + " ".join(["1"] + ["0"] * 67) + "\n", ":2"),
    ("2.1 x 25 1\n" + " ".join(["0", "0", "1"] + ["0"] * 65) + "\n0\n", ":3"),
])
def test_read_fap_errors_name_the_line(tmp_path, text, where):
    path = tmp_path / "bad.fap"
    path.write_text(text)
    with pytest.raises(GlaamError, match=where):
        read_fap(path)
