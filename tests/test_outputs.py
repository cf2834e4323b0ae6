"""TrackOutputs: the files of a run, their headers and rows, and Ctrl-C safety."""

from __future__ import annotations

import csv
import json
import os

import cv2
import numpy as np
import pytest

from glaam.candide.pose import pose_points
from glaam.fap.encode import read_fap
from glaam.outputs import files
from glaam.outputs.files import FLUSH_FRAMES, PARAMS_HEADER, TrackOutputs
from glaam.tracking.result import FrameResult, TrackInfo

W, H = 160, 120


def _info(model, video="clip one.mp4") -> TrackInfo:
    return TrackInfo(video=video, fps=25.0, frame_size=(W, H), mode="gray", backend="cpu",
                     action_units=tuple(model.action_unit_keys))


def _result(model, index, success=True, reinit=False, jaw=0.0, ms=1.0) -> FrameResult:
    k = model.n_action_units
    if not success:
        return FrameResult(index, index / 25, False, True, 2, float("nan"), None, None, ms_warp=0.2 * ms,
                           ms_delta_p=0.1 * ms, ms_window=0.05 * ms, ms_search=ms / 2, ms_detect=ms / 2,
                           ms_decode=0.5)
    p = np.concatenate([[0.05, -0.1, 0.02, W / 2 + index, H / 2, 40.0], np.zeros(k)])
    p[6] = jaw
    lm = pose_points(model.shape(p[6:]), p)[:, :2]
    return FrameResult(index, index / 25, True, reinit, 4, 0.0123, p, lm,
                       ms_warp=0.4 * ms, ms_delta_p=0.2 * ms, ms_window=0.2 * ms, ms_search=ms, ms_detect=0.0,
                       ms_decode=0.5, confidence=0.875)


def _frame(index):
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :, 1] = 40 + index
    return img


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _hidden(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


def test_all_files_headers_and_rows(candide, tmp_path):
    info = _info(candide)
    results = [
        _result(candide, 0, reinit=True, ms=50.0),  # warm-up frame: excluded from timing
        _result(candide, 1, jaw=0.5),
        _result(candide, 2, success=False),
        _result(candide, 3, jaw=1.0),
    ]
    with TrackOutputs(tmp_path, info, candide, overlay=True) as out:
        for r in results:
            out.write(_frame(r.index), r)
        assert not (tmp_path / "params.csv").exists()  # nothing under final names before close
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "landmarks.csv", "overlay.mp4", "params.csv", "timing.json", "track.fap"]

    rows = _rows(tmp_path / "params.csv")
    assert ",".join(rows[0]) == PARAMS_HEADER + "".join(f",au_{k}" for k in info.action_units)
    assert rows[0][2:4] == ["success", "confidence"]
    assert rows[0][13:] == ["au_jaw_drop", "au_lip_stretcher", "au_lip_corner_depressor",
                            "au_upper_lip_raiser", "au_brow_lowerer", "au_outer_brow_raiser"]
    assert len(rows) == 5 and all(len(r) == len(rows[0]) for r in rows)
    assert rows[1][:6] == ["0", "0.0000", "1", "0.875", "1", "4"]
    assert float(rows[2][7]) == pytest.approx(0.05) and float(rows[2][10]) == pytest.approx(W / 2 + 1)
    assert float(rows[2][13]) == pytest.approx(0.5)
    assert rows[3][2:5] == ["0", "0.000", "1"] and rows[3][6:] == [""] * 13  # failed: no error, no params

    lm = _rows(tmp_path / "landmarks.csv")
    n = candide.n_vertices
    assert lm[0] == ["frame"] + [f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(n)]
    assert len(lm) == 5 and lm[3] == ["2"] + [""] * (2 * n)
    assert float(lm[4][1]) == pytest.approx(results[3].landmarks[0, 0], abs=1e-3)
    assert float(lm[4][1 + n]) == pytest.approx(results[3].landmarks[0, 1], abs=1e-3)

    header, frames = read_fap(tmp_path / "track.fap")
    assert (header.name, header.fps, header.n_frames) == ("clip_one", 25.0, 4)
    assert [f for f, _ in frames] == [0, 1, 2, 3]
    assert frames[2][1] == {}  # failed frame: all-zero mask
    assert frames[1][1][3] > 0 and frames[3][1][3] > frames[1][1][3]  # open_jaw grows with jaw drop
    assert frames[0][1][48] == 5000 and frames[0][1][49] == -10000 and frames[0][1][50] == 2000

    cap = cv2.VideoCapture(os.fspath(tmp_path / "overlay.mp4"))
    assert cap.isOpened()
    got = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        got.append(img)
    assert len(got) == 4 and got[0].shape == (H, W, 3)
    assert np.abs(got[1].astype(int) - _frame(1)).sum() > 1000  # the wireframe and text are drawn

    t = json.loads((tmp_path / "timing.json").read_text())
    for key in ("mode", "backend", "frames", "iterations_per_frame", "ms_per_frame",
                "ms_per_iteration", "ms_delta_p", "ms_warp", "ms_window", "ms_decode", "median"):
        assert key in t
    assert (t["mode"], t["backend"], t["frames"], t["warmup_frames_excluded"]) == ("gray", "cpu", 4, 1)
    assert t["ms_per_frame"] == pytest.approx(1.0)  # search + detection; the 50 ms warm-up is left out
    assert t["ms_per_iteration"] == pytest.approx(0.25)  # per iteration, failed frame included
    assert t["ms_warp"] == pytest.approx(0.1) and t["ms_delta_p"] == pytest.approx(0.05)
    assert t["ms_window"] == pytest.approx((0.2 / 4 + 0.05 / 2 + 0.2 / 4) / 3)  # per iteration, frames 1-3
    assert t["iterations_per_frame"] == pytest.approx((4 + 2 + 4) / 3)
    assert t["median"]["ms_per_frame"] == pytest.approx(1.0)
    assert t["ms_decode"] == pytest.approx(0.5)
    # the rates: decoding alone and tracking alone from those means, overall from the writes' clock
    assert t["fps"]["decode"] == pytest.approx(2000.0) and t["fps"]["track"] == pytest.approx(1000.0)
    assert t["fps"]["overall"] > 0


def test_without_overlay_and_subset_of_units(candide, tmp_path):
    info = TrackInfo("v.mp4", 30.0, (W, H), "rgb", "gl", ("jaw_drop",))
    from glaam.candide.model import CandideModel

    sub = CandideModel(candide.wireframe, ("jaw_drop",))
    r = _result(sub, 0, jaw=0.3)
    with TrackOutputs(tmp_path, info, candide, overlay=False) as out:  # model re-selected to info's units
        out.write(None, r)
        with pytest.raises(ValueError):
            out.write(None, _result(candide, 1))  # 12 parameters for a 7-parameter run
    assert not (tmp_path / "overlay.mp4").exists()
    assert _rows(tmp_path / "params.csv")[0][-1] == "au_jaw_drop"
    assert read_fap(tmp_path / "track.fap")[0].n_frames == 1
    assert not _hidden(tmp_path)


def test_run_without_overlay_removes_an_earlier_runs(candide, tmp_path):
    with TrackOutputs(tmp_path, _info(candide), candide, overlay=True) as out:
        out.write(_frame(0), _result(candide, 0))
    assert (tmp_path / "overlay.mp4").stat().st_size > 0
    with TrackOutputs(tmp_path, _info(candide), candide, overlay=False) as out:
        out.write(None, _result(candide, 0))
    assert not (tmp_path / "overlay.mp4").exists()  # it showed a track these files no longer hold


def test_keyboard_interrupt_leaves_complete_files(candide, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with TrackOutputs(tmp_path, _info(candide), candide, overlay=True) as out:
            for i in range(3):
                out.write(_frame(i), _result(candide, i))
            raise KeyboardInterrupt
    assert not _hidden(tmp_path)
    assert len(_rows(tmp_path / "params.csv")) == 4 and len(_rows(tmp_path / "landmarks.csv")) == 4
    header, frames = read_fap(tmp_path / "track.fap")
    assert header.n_frames == len(frames) == 3
    assert json.loads((tmp_path / "timing.json").read_text())["frames"] == 3
    cap = cv2.VideoCapture(os.fspath(tmp_path / "overlay.mp4"))
    assert cap.isOpened() and cap.read()[0]


def test_interrupt_inside_write_drops_the_partial_frame(candide, tmp_path, monkeypatch):
    out = TrackOutputs(tmp_path, _info(candide), candide, overlay=True)
    out.write(_frame(0), _result(candide, 0))
    out.write(_frame(1), _result(candide, 1))

    def interrupted(frame, result, edges):
        raise KeyboardInterrupt  # inside write(), before the frame is added

    monkeypatch.setattr(files, "draw_overlay", interrupted)
    with pytest.raises(KeyboardInterrupt):
        out.write(_frame(2), _result(candide, 2))
    out.close()
    assert [r[0] for r in _rows(tmp_path / "params.csv")[1:]] == ["0", "1"]
    assert [r[0] for r in _rows(tmp_path / "landmarks.csv")[1:]] == ["0", "1"]
    assert read_fap(tmp_path / "track.fap")[0].n_frames == 2
    assert not _hidden(tmp_path)


def test_interrupted_flush_is_written_again(candide, tmp_path, monkeypatch):
    out = TrackOutputs(tmp_path, _info(candide), candide)
    out.write(None, _result(candide, 0, jaw=0.2))
    out.write(None, _result(candide, 1, jaw=0.4))
    write_rows = out._fap.write_rows

    def interrupted(faps, rows):
        monkeypatch.setattr(out._fap, "write_rows", write_rows)
        raise KeyboardInterrupt  # after both CSVs' rows, before the FAP frames

    monkeypatch.setattr(out._fap, "write_rows", interrupted)
    with pytest.raises(KeyboardInterrupt):
        out.flush()
    out.write(None, _result(candide, 2, jaw=0.6))
    out.close()
    assert [r[0] for r in _rows(tmp_path / "params.csv")[1:]] == ["0", "1", "2"]
    assert [r[0] for r in _rows(tmp_path / "landmarks.csv")[1:]] == ["0", "1", "2"]
    header, frames = read_fap(tmp_path / "track.fap")
    assert header.n_frames == 3 and [f for f, _ in frames] == [0, 1, 2]
    assert not _hidden(tmp_path)


def test_rows_over_several_blocks_read_as_each_frame_formatted_alone(candide, tmp_path):
    results = [_result(candide, i, jaw=0.01 * i, success=i % 7 != 3) for i in range(2 * FLUSH_FRAMES + 5)]
    results[12].landmarks = results[12].landmarks.copy()
    results[12].landmarks[4, 1] = np.nan  # one point off: an empty cell
    results[13].params = results[13].params.copy()
    results[13].params[7] = np.inf
    with TrackOutputs(tmp_path, _info(candide), candide) as out:
        for r in results:
            out.write(None, r)
    params, landmarks = _rows(tmp_path / "params.csv")[1:], _rows(tmp_path / "landmarks.csv")[1:]
    assert len(params) == len(landmarks) == len(results)
    for r, prow, lrow in zip(results, params, landmarks):
        cells = [f"{v:.7g}" if np.isfinite(v) else "" for v in r.params] if r.params is not None else [""] * (6 + candide.n_action_units)
        assert prow == [str(r.index), f"{r.timestamp:.4f}", str(int(r.success)), f"{r.confidence:.3f}",
                        str(int(r.reinit)), str(r.iterations), f"{r.error:.7g}" if np.isfinite(r.error) else "",
                        *cells]
        xy = np.concatenate([r.landmarks[:, 0], r.landmarks[:, 1]]) if r.success else np.full(2 * candide.n_vertices, np.nan)
        assert lrow == [str(r.index), *(f"{v:.3f}" if np.isfinite(v) else "" for v in xy)]
    frames = read_fap(tmp_path / "track.fap")[1]
    assert [bool(v) for _, v in frames] == [r.success and np.isfinite(r.params).all() for r in results]
    au2fap = files.AuToFap(candide)
    assert all(v == au2fap.fap_values(r.params) for r, (_, v) in zip(results, frames) if v)


def test_a_kept_frame_is_a_copy(candide, tmp_path):
    r = _result(candide, 0, jaw=0.25)
    with TrackOutputs(tmp_path, _info(candide), candide) as out:
        out.write(None, r)
        r.params[6] = 0.75  # the tracker may reuse its arrays once write() returns
        r.landmarks[:] = 0.0
    assert _rows(tmp_path / "params.csv")[1][7 + 6] == "0.25"
    assert _rows(tmp_path / "landmarks.csv")[1][1] != "0.000"


def test_single_frame_timing_and_empty_run(candide, tmp_path):
    with TrackOutputs(tmp_path / "one", _info(candide), candide, overlay=True) as out:
        out.write(_frame(0), _result(candide, 0, ms=2.0))
    t = json.loads((tmp_path / "one" / "timing.json").read_text())
    assert t["frames"] == 1 and t["warmup_frames_excluded"] == 0 and t["ms_per_frame"] == pytest.approx(2.0)
    with TrackOutputs(tmp_path / "none", _info(candide), candide, overlay=True):
        pass
    names = sorted(p.name for p in (tmp_path / "none").iterdir())
    assert names == ["landmarks.csv", "params.csv", "timing.json", "track.fap"]  # no frame: no video
    assert read_fap(tmp_path / "none" / "track.fap")[0].n_frames == 0
    assert json.loads((tmp_path / "none" / "timing.json").read_text())["ms_per_frame"] is None


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc to read the resident size")
def test_memory_stays_flat_over_10000_frames(candide, tmp_path):
    ok, lost = _result(candide, 0, jaw=0.2), _result(candide, 1, success=False)
    with TrackOutputs(tmp_path, _info(candide), candide) as out:
        for i in range(10_000):
            r = ok if i % 10 else lost
            r.index = i
            out.write(None, r)
            if i == 1000:
                early = _rss_bytes()
        late = _rss_bytes()
    # 9000 more frames: only the timing floats (6 x 8 bytes a frame) may grow
    assert late - early < 4_000_000
    assert len(_rows(tmp_path / "params.csv")) == 10_001
    assert read_fap(tmp_path / "track.fap")[0].n_frames == 10_000
