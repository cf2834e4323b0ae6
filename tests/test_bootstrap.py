"""Bootstrapping a person-specific model from a video (glaam.person.bootstrap, glaam train --from-video)."""

from pathlib import Path

import numpy as np
import pytest

from glaam.cli import main
from glaam.errors import GlaamError
from glaam.person.bootstrap import (
    PLACEMENT_UNITS,
    PLACEMENTS,
    BootstrapSettings,
    FrameFit,
    bootstrap_person_model,
    choose_placement,
    placement_shape,
    read_frames,
    select_frames,
)
from glaam.warp import CpuWarp, NormalisedLayout


def _fits(n, error=lambda i: 0.01, reinit=(), failed=(), jump=()):
    out = []
    for i in range(n):
        p = np.array([0.0, 0.3 * np.sin(i / 5), 0.0, 100.0 + i, 80.0, 50.0, 0.1 * np.cos(i / 3)])
        if i in jump:
            p[3] += 20.0
        out.append(FrameFit(i, i not in failed, i in reinit, error(i), p))
    return out


def test_select_frames_keeps_well_converged_frames_spread_over_the_video():
    fits = _fits(200, error=lambda i: 0.01 + 0.001 * (i % 7), reinit={50, 51}, failed={120}, jump={80})
    kept, n_cand = select_frames(fits, keep=20, yaw_bin=None)
    assert len(kept) == 20 and n_cand > 20
    assert not {50, 51, 80, 79, 81, 120, 119, 121} & set(kept)  # re-inits, jumps and their neighbours
    assert min(np.diff(kept)) >= 3
    assert kept[0] < 20 and kept[-1] > 180  # spread over the whole video
    bound = np.quantile([f.error for f in fits if f.success and not f.reinit], 0.6)
    assert all(fits[i].error <= bound for i in kept)


def test_select_frames_ranks_errors_within_yaw_bins():
    # a turned head fits worse (errors grow with |yaw|): ranked against all frames the
    # turned ones never qualify; ranked within their yaw bin, they do
    # mostly frontal, two turns of 30 frames (as cap12's): a turned frame's error 4x a frontal one's
    yaw = np.where((np.arange(300) // 30) == 3, 0.3, np.where((np.arange(300) // 30) == 7, -0.3, 0.0))
    yaw = yaw + 0.02 * np.sin(np.arange(300))
    fits = _fits(300, error=lambda i: (0.01 + 0.1 * abs(yaw[i])) * (1 + 0.1 * (i % 3)))
    for f, y in zip(fits, yaw):
        f.params[1] = y
    errors = np.array([f.error for f in fits])
    flat, _ = select_frames(fits, keep=30, yaw_bin=None)
    binned, _ = select_frames(fits, keep=30, yaw_bin=0.1)
    assert np.abs(yaw[flat]).max() < 0.15
    assert yaw[binned].min() < -0.2 and yaw[binned].max() > 0.2
    for i in binned:  # each within its own bin's quantile
        same = np.round(yaw / 0.1) == np.round(yaw[i] / 0.1)
        assert errors[i] <= np.quantile(errors[same], 0.6)


def test_select_frames_without_candidates():
    assert select_frames(_fits(10, failed=set(range(10))), keep=5) == ([], 0)
    assert select_frames(_fits(10, reinit=set(range(10))), keep=5) == ([], 0)


def test_placement_shape_offsets_the_mouth_position_and_width_only(candide):
    base = np.linspace(-0.3, 0.3, candide.n_shape_units)
    shape = placement_shape(candide, base, (-1.0, 0.5))
    keys = list(candide.shape_unit_keys)
    moved = np.flatnonzero(shape != base)
    assert PLACEMENT_UNITS == ("mouth_vertical_position", "mouth_width")
    assert sorted(moved) == sorted(keys.index(k) for k in PLACEMENT_UNITS)
    assert shape[keys.index("mouth_vertical_position")] == pytest.approx(base[keys.index("mouth_vertical_position")] - 1)
    assert shape[keys.index("mouth_width")] == pytest.approx(base[keys.index("mouth_width")] + 0.5)
    assert PLACEMENTS[0] == (0.0, 0.0) and len(set(PLACEMENTS)) == len(PLACEMENTS)
    assert np.array_equal(placement_shape(candide, base, (0.0, 0.0)), base)


def _placement_stand_ins(candide, errors, lost, open_errors=None):
    """``train``/``track`` stand-ins: the model is its mouth offset; each offset's track has these
    errors and lost frames (and, if given, these errors on its last three frames, "mouth open")."""
    mouth = list(candide.shape_unit_keys).index("mouth_vertical_position")

    def train(shape_levels):
        return float(shape_levels[mouth])

    def track(offset):
        n_lost = lost.get(offset, 0)
        other = (open_errors or errors)[offset]
        return [FrameFit(i, i >= n_lost, False,
                         (errors[offset] if i < 7 else other) if i >= n_lost else float("nan"), None)
                for i in range(10)]

    return train, track


def test_choose_placement_prefers_fewer_lost_frames_then_a_clearly_lower_mean_error(candide):
    base = np.zeros(candide.n_shape_units)
    three = [(0.0, 0.0), (-1.0, 0.0), (-2.0, 0.0)]
    # -1: lowest error but two frames lost; -2: next lowest, none lost, 33% under the prior's
    train, track = _placement_stand_ins(candide, {0.0: 0.03, -1.0: 0.01, -2.0: 0.02}, {-1.0: 2})
    won, fits, best, tried = choose_placement(candide, train, track, base, three)
    assert won == -2.0 and best.offsets == (-2.0, 0.0) and len(fits) == 10
    assert [(p.offsets[0], p.failed) for p in tried] == [(0.0, 0), (-1.0, 2), (-2.0, 0)]
    assert tried[1].median_error == pytest.approx(0.01) and tried[1].mean_error == pytest.approx(0.01)
    # 5% under the prior is within the margin: the generic shape stays, unless the margin is 0
    train, track = _placement_stand_ins(candide, {0.0: 0.03, -1.0: 0.0285, -2.0: 0.04}, {})
    assert choose_placement(candide, train, track, base, three, margin=0.1)[0] == 0.0
    assert choose_placement(candide, train, track, base, three, margin=0.0)[0] == -1.0
    # the mean, not the median: -2 ties the prior on most frames (the same median) but explains the
    # three "mouth open" frames far better
    train, track = _placement_stand_ins(candide, {0.0: 0.02, -1.0: 0.02, -2.0: 0.02},
                                        {}, open_errors={0.0: 0.08, -1.0: 0.07, -2.0: 0.025})
    won, _, best, tried = choose_placement(candide, train, track, base, three)
    assert won == -2.0 and tried[0].median_error == pytest.approx(tried[2].median_error)
    assert best.mean_error < 0.8 * tried[0].mean_error
    # fewer lost frames than the prior wins whatever the error
    train, track = _placement_stand_ins(candide, {0.0: 0.01, -1.0: 0.05, -2.0: 0.05}, {0.0: 1})
    won, _, best, _ = choose_placement(candide, train, track, base, three)
    assert won == -1.0 and best.failed == 0


@pytest.fixture(scope="module")
def sequence(small_sequence):
    return small_sequence(40)


@pytest.mark.slow
def test_bootstrap_on_a_synthetic_sequence(candide, sequence, tmp_path):
    from glaam.synth.sequence import load_sequence
    from glaam.training.faces import collect_faces
    from glaam.training.trainer import train_active_model

    seq = load_sequence(sequence)
    warp = CpuWarp(NormalisedLayout(candide))
    generic, _ = train_active_model(candide, collect_faces(candide, [sequence], stride=4).sources, "gray",
                                    warp, components=0.95, mirror=False)
    start = seq.params[0].copy()
    person, report = bootstrap_person_model(candide, generic, warp, seq.video_path,
                                            BootstrapSettings(rounds=2, keep=8, components=0),
                                            detector=lambda f: [start])
    assert len(report.rounds) == 2
    for r in report.rounds:
        assert r.frames == 40 and r.found >= 30 and 2 <= len(r.kept) <= 8
    assert person.texture.n_components == 0 and person.mode == "gray"
    assert person.training["bootstrap"]["rounds"][0]["kept"] == report.rounds[0].kept
    # the last round tried every placement and kept the best-scoring one, whose shape the model carries
    assert [p.offsets for p in report.placements] == [tuple(o) for o in PLACEMENTS]
    # the sequence was rendered with the shape the generic model was trained with (its own), so the
    # right placement is no offset, and every other one explains the frames worse
    assert report.placement == (0.0, 0.0)
    assert all(p.mean_error > report.placements[0].mean_error for p in report.placements[1:])
    assert np.allclose(person.shape_levels, placement_shape(candide, generic.shape_levels, report.placement))
    assert person.training["bootstrap"]["placement"] == list(report.placement)
    # the kept frames' fits are close to the truth (the generic model tracks this sequence well)
    kept = report.rounds[-1].kept
    frames = read_frames(seq.video_path, kept)
    assert sorted(frames) == kept
    # the person model round-trips through a file and tracks the sequence
    path = tmp_path / "person.npz"
    person.save(path)
    from glaam.activemodel import load_active_model
    from glaam.person.bootstrap import track_fits

    fits, its = track_fits(seq.video_path, load_active_model(path), candide, warp, detector=lambda f: [start])
    found = [f for f in fits if f.success]
    assert len(found) >= 36 and its <= 10
    err = [np.abs(f.params[3:5] - seq.params[f.index][3:5]).max() / seq.params[f.index][5] for f in found]
    assert np.median(err) < 0.05
    warp.close()


def test_train_from_video_cli_errors(tmp_path, capsys):
    video = tmp_path / "v.avi"
    assert main(["train", "--from-video", str(video), "--out", str(tmp_path / "x.npz")]) != 0
    assert "--model" in capsys.readouterr().err
    assert main(["train", "--from-video", str(video), "--model", str(tmp_path / "g.npz"),
                 "--out", str(tmp_path / "x.npz")]) != 0
    assert "not found" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "x.npz")]) != 0
    assert "INPUT" in capsys.readouterr().err


def test_bootstrap_rejects_bad_arguments(candide):
    with pytest.raises(GlaamError):
        bootstrap_person_model(candide, None, None, Path("nowhere.avi"), BootstrapSettings(rounds=0))
