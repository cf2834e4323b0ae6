"""``glaam bench``: Table 1 and the convergence experiment on tiny synthetic data (~15 s)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from glaam.bench import table1
from glaam.bench.convergence import capture_range, displacements, held_out_indices, perturbation
from glaam.cli import main
from glaam.errors import GlaamError


def _gl_available() -> bool:
    from glaam.errors import BackendUnavailableError
    from glaam.gl import get_context

    try:
        get_context()
    except BackendUnavailableError:
        return False
    return True


def _has_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def table1_out(tmp_path_factory, candide):
    """``glaam bench --frames 20 --size 320x240``: synthesize, train gray + RGB, track on every backend."""
    pytest.importorskip("skimage")
    out = tmp_path_factory.mktemp("table1")
    assert main(["bench", "--frames", "20", "--size", "320x240", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_table1_writes_markdown_json_and_plots(table1_out):
    for name in ("table1.md", "table1.json", "table1_frames.csv", "sequence/video.avi",
                 "models/person-gray.npz", "models/person-rgb.npz"):
        assert (table1_out / name).is_file(), name
    report = json.loads((table1_out / "table1.json").read_text())
    if _has_matplotlib():
        assert report["plots"] == ["table1_frame_times.png", "table1_iterations.png", "table1_split.png"]
        for name in report["plots"]:
            assert (table1_out / name).stat().st_size > 1000
    assert report["frames_tracked"] == 20 and report["warmup"] == 5
    assert report["frame_size"] == [320, 240]
    assert report["paper"]["rgb"] == {"iterations": 6.9, "ms_frame": 94.1, "ms_iteration": 13.6, "ms_delta_p": 7.2}
    assert report["paper"]["gray"] == {"iterations": 6.8, "ms_frame": 69.1, "ms_iteration": 10.2, "ms_delta_p": 5.05}
    assert report["machine"]["cpu"] and "gl_renderer" in report["machine"]


@pytest.mark.slow
def test_table1_has_a_column_per_mode_and_available_backend(table1_out):
    report = json.loads((table1_out / "table1.json").read_text())
    backends = ["gl", "cpu"] if _gl_available() else ["cpu"]
    got = [(c["mode"], c["backend"]) for c in report["columns"]]
    assert got == [(m, b) for m in ("rgb", "gray") for b in backends]  # the paper's order: RGB, gray
    assert [u["backend"] for u in report["unavailable"]] == [b for b in ("gl",) if b not in backends]
    for c in report["columns"]:
        assert c["frames"] == 15  # 20 frames less the 5 warm-up frames
        for stat in ("mean", "median"):
            for key, _label in table1.ROWS:
                v = c[stat][key]
                assert math.isfinite(v) and v > 0, (c["label"], stat, key, v)
            assert c[stat]["ms_warp"] > 0 and c[stat]["ms_delta_p"] > 0 and c[stat]["ms_window"] > 0
        # the paper's definition: time per iteration = time per frame / iterations per frame
        assert c["mean"]["ms_iteration"] == pytest.approx(c["mean"]["ms_frame"] / c["mean"]["iterations"])
        split = ("ms_warp", "ms_delta_p", "ms_window", "ms_other")
        assert sum(c["mean"][k] for k in split) == pytest.approx(c["mean"]["ms_iteration"])
        assert c["mean"]["ms_other"] > 0  # each part is timed inside the frame's time
        assert c["speedup_vs_paper"]["ms_frame"] == pytest.approx(
            table1.PAPER[c["mode"]]["ms_frame"] / c["mean"]["ms_frame"])
        assert c["ms_decode_mean"] > 0
        # person-specific models started from the truth track the synthetic face closely
        assert c["success_rate"] == 1.0 and c["landmark_error_px_median"] < 1.0


@pytest.mark.slow
def test_table1_markdown_is_the_papers_layout_with_its_figures(table1_out):
    md = (table1_out / "table1.md").read_text()
    report = json.loads((table1_out / "table1.json").read_text())
    header = next(line for line in md.splitlines() if line.startswith("| Measurement"))
    cells = [c.strip() for c in header.strip("|").split("|")]
    assert cells == ["Measurement", *(c["label"] for c in report["columns"]), "Paper RGB", "Paper Grayscale"]
    for _key, label in table1.ROWS:
        row = next(line for line in md.splitlines() if line.startswith(f"| {label} |"))
        values = [c.strip() for c in row.strip("|").split("|")][1:]
        assert len(values) == len(report["columns"]) + 2
        assert all(float(v) > 0 for v in values)
    for figure in ("6.90", "94.10", "13.60", "7.20", "6.80", "69.10", "10.20", "5.05"):
        assert figure in md
    assert "Speed-up over the paper" in md and "warm-up" in md
    assert "Residual + Δp" in md and "Warp j(p)" in md and "Working window" in md and "Decode per frame" in md
    assert "truth of frame 0" in md


@pytest.mark.slow
def test_frames_csv_has_every_frame_of_every_column(table1_out):
    lines = (table1_out / "table1_frames.csv").read_text().splitlines()
    report = json.loads((table1_out / "table1.json").read_text())
    assert lines[0].startswith("mode,backend,frame,iterations,ms_frame")
    assert len(lines) == 1 + 20 * len(report["columns"])


def test_summary_leaves_out_the_warmup_frames():
    col = table1.Column("gray", "cpu")
    for i in range(8):
        slow = i < 3  # warm-up frames: slow, many iterations
        col.index.append(i)
        col.iterations.append(50 if slow else 4)
        col.ms_frame.append(100.0 if slow else 2.0 + i)
        col.ms_warp.append(1.0)
        col.ms_delta_p.append(0.5)
        col.ms_window.append(0.25)
        col.ms_detect.append(0.0)
        col.ms_verify.append(1.5 if i in (2, 5) else 0.0)  # a confirmation in the warm-up, one after
        col.ms_decode.append(1.0)
        col.success.append(True)
        col.reinit.append(i == 0)
        col.error_px.append(float("nan"))
    s = table1.summarise(col, warmup=3)
    assert s["frames"] == 5 and s["reinit_frames"] == 0
    assert s["verify_frames"] == 1 and s["ms_verify_mean"] == pytest.approx(1.5 / 5)
    assert s["mean"]["iterations"] == 4
    assert s["mean"]["ms_frame"] == pytest.approx(np.mean([5, 6, 7, 8, 9]))
    assert s["mean"]["ms_iteration"] == pytest.approx(35 / 20)
    assert s["mean"]["ms_delta_p"] == pytest.approx(0.125) and s["mean"]["ms_warp"] == pytest.approx(0.25)
    assert s["mean"]["ms_window"] == pytest.approx(0.0625)
    assert s["mean"]["ms_other"] == pytest.approx(35 / 20 - 0.25 - 0.125 - 0.0625)
    assert s["median"]["ms_frame"] == 7 and s["landmark_error_px_median"] is None


def test_mediapipe_peer_missing_is_a_clear_message(tmp_path, capsys):
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("MediaPipe is installed here")
    reason = table1.peer_unavailable("mediapipe")
    assert "MediaPipe is not installed" in reason and "make bench-peer" in reason
    out = tmp_path / "out"
    assert main(["bench", "--peer", "mediapipe", "--frames", "20", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("glaam: error: MediaPipe is not installed")
    assert not out.exists()  # refused before any work


def test_bench_rejects_a_missing_video(tmp_path, capsys):
    assert main(["bench", str(tmp_path / "nope.avi"), "--out", str(tmp_path / "o")]) == 2
    assert "video not found" in capsys.readouterr().err


def test_bench_warp_still_runs(capsys, candide):
    assert main(["bench", "warp", "--repeats", "10"]) == 0
    assert "| cpu | gray |" in capsys.readouterr().out


def test_bench_warp_reports_gl_samples_near_the_cpu_reference(candide, gl):
    from glaam.bench.warp import run_warp_benchmark

    rows = {(r["backend"], r["mode"]): r for r in run_warp_benchmark(candide, repeats=5) if "error" not in r}
    assert rows[("cpu", "gray")]["vs_cpu_levels_mean"] is None  # the reference itself
    for mode in ("gray", "rgb"):
        r = rows[("gl", mode)]
        # float textures: only cv2.remap's 1/32-px rounding of the positions is left
        assert 0 < r["vs_cpu_levels_mean"] <= 0.25 and r["vs_cpu_levels_p99"] <= 1.5


def test_convergence_helpers():
    np.testing.assert_allclose(displacements("ty", 4), [0.125, 0.25, 0.375, 0.5])
    dp = perturbation("au", 0.5, 12, signs=[1, -1, 1, -1, 1, -1])
    np.testing.assert_allclose(dp, [0, 0, 0, 0, 0, 0, 0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    assert perturbation("scale", -0.2, 12)[5] == -0.2
    assert held_out_indices(24, 3) == [1, 13, 23]
    assert all(i % 2 for i in held_out_indices(240, 30))
    assert capture_range([1, 2, 3], [1.0, 0.95, 0.5], 0.9) == 2 and capture_range([1, 2], [0.5, 1], 0.9) is None


@pytest.mark.slow
def test_convergence_writes_frequencies_that_fall_with_displacement(tmp_path, candide):
    pytest.importorskip("skimage")
    out = tmp_path / "conv"
    assert main(["bench", "convergence", "--frames", "24", "--size", "320x240", "--faces", "2",
                 "--levels", "3", "--groups", "ty,scale", "--out", str(out)]) == 0
    report = json.loads((out / "convergence.json").read_text())
    if _has_matplotlib():
        assert (out / "convergence.png").stat().st_size > 1000
    assert set(report["results"]) == {"rgb", "gray"}
    assert report["test_frames"] == [1, 23] and report["trials_per_level"] == 4
    assert report["threshold_px"] == 1.0
    for mode, per_group in report["results"].items():
        assert set(per_group) == {"ty", "scale"}
        smallest = largest = 0.0
        for g, r in per_group.items():
            assert len(r["frequency"]) == len(r["displacement"]) == 3
            assert all(0.0 <= f <= 1.0 for f in r["frequency"])
            assert r["trials"] == [4, 4, 4]
            assert r["displacement"] == sorted(r["displacement"])
            assert r["initial_error_px_median"][0] < r["initial_error_px_median"][-1]
            smallest += r["frequency"][0]
            largest += r["frequency"][-1]
        assert smallest > largest, (mode, per_group)


@pytest.mark.slow
def test_an_unavailable_backend_is_reported_not_fatal(table1_out, candide, monkeypatch):
    import glaam.warp
    from glaam.activemodel import load_active_model
    from glaam.errors import BackendUnavailableError
    from glaam.synth import load_sequence

    real = glaam.warp.make_backend

    def no_gl(name, layout):
        if name == "gl":
            raise BackendUnavailableError("no GL here (test)")
        return real(name, layout)

    monkeypatch.setattr(table1, "make_backend", no_gl)
    seq = load_sequence(table1_out / "sequence")
    actives = {"gray": load_active_model(table1_out / "models" / "person-gray.npz")}
    report, columns = table1.run_table1(candide, seq.video_path, actives, ("gl", "cpu"), max_frames=8,
                                        warmup=2, truth=seq)
    assert [(c["mode"], c["backend"]) for c in report["columns"]] == [("gray", "cpu")]
    assert report["unavailable"] == [{"backend": "gl", "error": "no GL here (test)"}]
    assert report["columns"][0]["frames"] == 6 and len(columns[0].index) == 8
    md = table1.format_table1(report)
    assert "Backend gl unavailable here: no GL here (test)" in md and "Paper Grayscale" in md


@pytest.mark.slow
def test_mediapipe_peer_row_with_a_stand_in_module(table1_out, candide, monkeypatch):
    """The peer code path (no MediaPipe here): a stand-in FaceMesh is timed on the same frames."""
    import sys
    import types

    from glaam.activemodel import load_active_model
    from glaam.synth import load_sequence

    calls = []

    class FaceMesh:
        def __init__(self, **kw):
            self.kw = kw

        def process(self, rgb):
            calls.append(rgb.shape)
            return types.SimpleNamespace(multi_face_landmarks=[object()])

        def close(self):
            pass

    mp = types.ModuleType("mediapipe")
    mp.__version__ = "0.0-test"
    mp.solutions = types.SimpleNamespace(face_mesh=types.SimpleNamespace(FaceMesh=FaceMesh))
    monkeypatch.setitem(sys.modules, "mediapipe", mp)
    assert table1.peer_unavailable("mediapipe") is None
    seq = load_sequence(table1_out / "sequence")
    actives = {"gray": load_active_model(table1_out / "models" / "person-gray.npz")}
    report, _ = table1.run_table1(candide, seq.video_path, actives, ("cpu",), max_frames=8, warmup=2,
                                  truth=seq, peer="mediapipe")
    assert calls == [(240, 320, 3)] * 8
    (peer,) = report["peers"]
    assert peer["frames"] == 6 and peer["found_rate"] == 1.0 and peer["ms_frame_mean"] > 0
    assert "MediaPipe FaceMesh (CPU) 0.0-test" in table1.format_table1(report)


@pytest.mark.slow
def test_best_of_several_runs(table1_out, candide):
    """--runs N: every run tracks the same frames the same way; the fastest is reported."""
    from glaam.activemodel import load_active_model
    from glaam.synth import load_sequence

    seq = load_sequence(table1_out / "sequence")
    actives = {"gray": load_active_model(table1_out / "models" / "person-gray.npz")}
    report, columns = table1.run_table1(candide, seq.video_path, actives, ("cpu",), max_frames=8,
                                        warmup=2, truth=seq, runs=3)
    (col,) = report["columns"]
    assert len(col["runs_ms_frame_mean"]) == 3
    assert col["mean"]["ms_frame"] == pytest.approx(min(col["runs_ms_frame_mean"]))
    single, _ = table1.run_table1(candide, seq.video_path, actives, ("cpu",), max_frames=8, warmup=2, truth=seq)
    assert single["columns"][0]["mean"]["iterations"] == col["mean"]["iterations"]  # deterministic tracking
    assert len(single["columns"][0]["runs_ms_frame_mean"]) == 1
    assert "tracked 3 times" in table1.format_table1(report)
    with pytest.raises(GlaamError):
        table1.run_table1(candide, seq.video_path, actives, ("cpu",), max_frames=8, runs=0)
