"""``glaam bench [VIDEO]``: the paper's Table 1 (iterations and times per frame), measured here.

The paper (Table 1, "Timing results (average over 341 frames)") reports, for
its RGB and grayscale models: iterations per frame, time per frame, time per
iteration and time for computing ``dp``.  This module tracks one video with
an RGB and a grayscale active model on every available warp backend
(``gl``, ``cpu``) and reports the same four rows, one column per
(mode, backend), with the paper's figures beside them.

What is timed (all with :func:`time.perf_counter`, milliseconds):

* *time per frame*: the wall time of :meth:`Tracker.process` -- working
  window, upload, the whole search, re-initialisation and detection when it
  happens -- **excluding decode**, which is reported on its own row.
* *time per iteration*: time per frame divided by iterations per frame, the
  paper's own definition (94.1 / 6.9 = 13.6); for the means this is total
  time over total iterations, for the medians the median of each frame's
  ratio.
* *time for computing dp*: the tracker's ``ms_delta_p`` (residual, error
  and ``dp = U r``, on the CPU in every column) per iteration.  The split of
  an iteration is warp (``ms_warp``), residual + dp (``ms_delta_p``), the
  working windows (``ms_window``: crop, shrink, RGB's channel swap and
  upload, once per start of the search; a gray model's frames arrive gray,
  converted with the decoding) and the rest
  (shot-cut check, steps, plausibility, landmarks, bookkeeping).

The frames are decoded (and a gray model's converted) before they are
tracked, :data:`DECODE_BYTES` of them at a time (Table 1's sequence in one
batch): no decoding runs while a frame is timed, nor between the timed
frames of a batch, on one core too.

Means and medians are over frames ``warmup..N-1``: the first
:data:`WARMUP` frames (shader compilation, first detection, caches) are
left out.  Every column tracks the same frames with its own tracker.

Inputs: by default a synthetic astronaut sequence (:mod:`glaam.synth`,
300 frames 640x480) with person-specific gray and RGB models trained on that
sequence itself (every third frame, no mirroring).  On a synthetic sequence
the tracker starts from the *truth of frame 0* (the detector's first call
returns it; any later re-initialisation uses the colour detector), so the
timings measure tracking, not detection, and the truth gives a landmark
error per column.  A real video is tracked from the default detector with
the models given (``--model-gray``, ``--model-rgb``).

Peer (optional): with ``peer="mediapipe"`` MediaPipe's FaceMesh is timed on
the same frames in the same run (RGB conversion included, decode excluded).
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from glaam.activemodel import ActiveModel
from glaam.bench.machine import machine_description
from glaam.candide.model import CandideModel
from glaam.detect.detectors import default_detector, truth_start_detector
from glaam.errors import BackendUnavailableError, GlaamError
from glaam.io.atomic import atomic_path, atomic_write_text
from glaam.io.video import drawn_ahead, first_frames, open_video
from glaam.tracking.tracker import Tracker
from glaam.tracking.video import track_video
from glaam.warp import NormalisedLayout, make_backend

#: Frames at the start of every column left out of the statistics.
WARMUP = 5
#: Bytes of frames decoded (and prepared) at a time before they are tracked or given to a peer.
#: Decode excluded means no decoding inside a frame's timing (on one core a reader thread beside the
#: tracker takes turns with it, 0.1-0.25 ms a frame here), and none between the timed frames either
#: where memory allows: a decoder run on the same core leaves the caches full of its own code and
#: data, and the frame after it pays for them (``benchmarks/decode_cache.py``).  Table 1's 300
#: frames of 640x480 fit in one batch (370 MB with their gray frames); a longer video is decoded in
#: batches of this size.
DECODE_BYTES = 512 << 20
#: The paper's Table 1 (average over 341 frames).
PAPER = {
    "frames": 341,
    "rgb": {"iterations": 6.9, "ms_frame": 94.1, "ms_iteration": 13.6, "ms_delta_p": 7.2},
    "gray": {"iterations": 6.8, "ms_frame": 69.1, "ms_iteration": 10.2, "ms_delta_p": 5.05},
}
#: Table 1's rows: key, label as the paper writes it.
ROWS = (
    ("iterations", "Iterations per frame"),
    ("ms_frame", "Time per frame (ms)"),
    ("ms_iteration", "Time per iteration (ms)"),
    ("ms_delta_p", "Time for computing Δp (ms)"),
)
MODE_LABEL = {"rgb": "RGB", "gray": "Grayscale"}
MODES = ("rgb", "gray")  # the paper's column order
PEERS = ("mediapipe",)


# ------------------------------------------------------------------ inputs

def guarded_detector(model: CandideModel, required: bool):
    """The tracker's default detector (:func:`glaam.detect.detectors.default_detector`), guarded:
    when it cannot be imported it raises a :class:`GlaamError` if ``required``, else it finds
    nothing (a synthetic sequence's truth gives the first frame's start)."""
    inner = default_detector(model)

    def detect(frame_bgr):
        try:
            return inner(frame_bgr)
        except ImportError as exc:
            if required:
                raise GlaamError(f"the face detector is unavailable ({exc}); a real video needs it "
                                 "for the first frame") from None
            return []

    return detect


# ------------------------------------------------------------------ peers

def peer_unavailable(name: str) -> str | None:
    """Why the peer ``name`` cannot be timed here, or None when it can."""
    if name not in PEERS:
        return f"unknown peer {name!r}; available: {', '.join(PEERS)}"
    try:
        import mediapipe as mp
    except ImportError:
        return ("MediaPipe is not installed, so --peer mediapipe cannot time its FaceMesh "
                "(`make bench-peer` runs it in a venv with mediapipe 0.10.14); Table 1 itself does not need it")
    except Exception as exc:  # a broken install: report it, never crash the benchmark
        return f"MediaPipe cannot be imported ({type(exc).__name__}: {exc})"
    if getattr(getattr(getattr(mp, "solutions", None), "face_mesh", None), "FaceMesh", None) is None:
        return (f"this MediaPipe ({getattr(mp, '__version__', '?')}) has no legacy "
                "mediapipe.solutions.face_mesh.FaceMesh to time (0.10.x has it: `make bench-peer`)")
    return None


def check_peer(name: str | None) -> None:
    """Raise :class:`GlaamError` with the reason when ``name`` is given and cannot run."""
    if name is None:
        return
    reason = peer_unavailable(name)
    if reason:
        raise GlaamError(reason)


def time_mediapipe(video_path, max_frames: int | None = None, warmup: int = WARMUP) -> dict:
    """MediaPipe FaceMesh (video mode, one face, CPU) on the frames of ``video_path``."""
    check_peer("mediapipe")
    import mediapipe as mp  # the optional peer: only in the environment of `make bench-peer`

    times, found = [], []
    mesh = mp.solutions.face_mesh.FaceMesh(static_image_mode=False, max_num_faces=1,
                                           refine_landmarks=False, min_detection_confidence=0.5)
    try:
        with open_video(video_path) as video:
            batch = decode_batch(video.frame_size)
            for _index, _ts, frame in drawn_ahead(first_frames(video, max_frames), batch):
                t0 = time.perf_counter()
                res = mesh.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
                times.append((time.perf_counter() - t0) * 1e3)
                found.append(bool(getattr(res, "multi_face_landmarks", None)))
    finally:
        mesh.close()
    t = np.array(times[warmup:])
    if not len(t):
        raise GlaamError(f"the video has {len(times)} frames, fewer than the {warmup} warm-up frames + 1")
    return {"peer": "mediapipe", "label": "MediaPipe FaceMesh (CPU)",
            "version": getattr(mp, "__version__", None), "frames": len(t),
            "ms_frame_mean": float(t.mean()), "ms_frame_median": float(np.median(t)),
            "found_rate": float(np.mean(found[warmup:]))}


# ------------------------------------------------------------------ tracking

#: how "How it was measured" names each column's search
_SEARCH = {("compiled", "cpu"): "compiled (numba, one call per search)",
           ("compiled", "gl"): "compiled (numba, one call per search, sampling through GL's calls)",
           ("numpy", "cpu"): "the Python loop", ("numpy", "gl"): "the Python loop"}

@dataclass
class Column:
    """The per-frame record of one (mode, backend) run."""

    mode: str
    backend: str
    index: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    ms_frame: list = field(default_factory=list)
    ms_warp: list = field(default_factory=list)
    ms_delta_p: list = field(default_factory=list)
    ms_window: list = field(default_factory=list)
    ms_detect: list = field(default_factory=list)
    ms_verify: list = field(default_factory=list)  # the detector's confirmations of kept tracks
    ms_decode: list = field(default_factory=list)
    success: list = field(default_factory=list)
    reinit: list = field(default_factory=list)
    error_px: list = field(default_factory=list)
    run_means: list = field(default_factory=list)  # mean ms per frame of every run (see run_table1's runs)
    search: str = ""  # the search that ran: "compiled" or "numpy" (FixedUpdateSearch.kernel)

    @property
    def label(self) -> str:
        return f"{MODE_LABEL[self.mode]}, {self.backend}"


def track_column(model: CandideModel, active: ActiveModel, backend_name: str, video_path,
                 detector, max_frames: int | None = None, truth_landmarks=None,
                 progress: bool = False) -> Column:
    """Track ``video_path`` once with ``active`` on ``backend_name``, timing every frame."""
    backend = make_backend(backend_name, NormalisedLayout(model))
    try:
        tracker = Tracker(model, active, backend, detector=detector, shape_levels=active.shape_levels)
        batch = decode_batch(_frame_size(video_path), active.mode)
        result = track_video(tracker, video_path, max_frames=max_frames, decode_batch=batch,
                             progress=progress, desc=f"track {active.mode}/{backend_name}")
    finally:
        backend.close()
    col = Column(active.mode, backend_name, search=tracker.search.kernel)
    for r in result.frames:
        col.index.append(r.index)
        col.iterations.append(int(r.iterations))
        col.ms_frame.append(r.ms_frame)
        for name in ("ms_warp", "ms_delta_p", "ms_window", "ms_detect", "ms_verify", "ms_decode"):
            getattr(col, name).append(float(getattr(r, name)))
        col.success.append(bool(r.success))
        col.reinit.append(bool(r.reinit))
        err = float("nan")
        if truth_landmarks is not None and r.success and r.index < len(truth_landmarks):
            err = float(np.median(np.linalg.norm(r.landmarks - truth_landmarks[r.index], axis=1)))
        col.error_px.append(err)
    return col


def summarise(col: Column, warmup: int = WARMUP) -> dict:
    """Table 1's numbers (means and medians) over the frames after the warm-up."""
    keep = np.asarray(col.index) >= warmup
    if not keep.any():
        raise GlaamError(f"only {len(col.index)} frames tracked; need more than the {warmup} warm-up frames")
    a = {k: np.asarray(getattr(col, k), float)[keep]
         for k in ("iterations", "ms_frame", "ms_warp", "ms_delta_p", "ms_window", "ms_detect", "ms_verify",
                  "ms_decode", "error_px")}
    it = a["iterations"]
    total_it = max(float(it.sum()), 1.0)
    per_it = np.maximum(it, 1.0)
    mean = {
        "iterations": float(it.mean()),
        "ms_frame": float(a["ms_frame"].mean()),
        "ms_iteration": float(a["ms_frame"].sum() / total_it),
        "ms_delta_p": float(a["ms_delta_p"].sum() / total_it),
        "ms_warp": float(a["ms_warp"].sum() / total_it),
        "ms_window": float(a["ms_window"].sum() / total_it),
    }
    mean["ms_other"] = mean["ms_iteration"] - mean["ms_warp"] - mean["ms_delta_p"] - mean["ms_window"]
    median = {
        "iterations": float(np.median(it)),
        "ms_frame": float(np.median(a["ms_frame"])),
        "ms_iteration": float(np.median(a["ms_frame"] / per_it)),
        "ms_delta_p": float(np.median(a["ms_delta_p"] / per_it)),
        "ms_warp": float(np.median(a["ms_warp"] / per_it)),
        "ms_window": float(np.median(a["ms_window"] / per_it)),
    }
    median["ms_other"] = float(np.median((a["ms_frame"] - a["ms_warp"] - a["ms_delta_p"] - a["ms_window"])
                                         / per_it))
    paper = PAPER[col.mode]
    errors = a["error_px"][np.isfinite(a["error_px"])]
    success = np.asarray(col.success)[keep]
    return {
        "mode": col.mode, "backend": col.backend, "label": col.label, "search": col.search,
        "frames": int(keep.sum()),
        "mean": mean, "median": median,
        "ms_frame_p90": float(np.percentile(a["ms_frame"], 90)),
        "fps": float(1e3 / mean["ms_frame"]) if mean["ms_frame"] > 0 else float("inf"),
        "speedup_vs_paper": {
            "ms_frame": paper["ms_frame"] / mean["ms_frame"],
            "ms_iteration": paper["ms_iteration"] / mean["ms_iteration"],
            "ms_delta_p": paper["ms_delta_p"] / mean["ms_delta_p"] if mean["ms_delta_p"] > 0 else None,
        },
        "ms_decode_mean": float(a["ms_decode"].mean()),
        "ms_decode_median": float(np.median(a["ms_decode"])),
        "ms_detect_mean": float(a["ms_detect"].mean()),
        "ms_verify_mean": float(a["ms_verify"].mean()),
        "verify_frames": int((a["ms_verify"] > 0).sum()),
        "success_rate": float(success.mean()),
        "reinit_frames": int(np.asarray(col.reinit)[keep].sum()),
        "landmark_error_px_median": float(np.median(errors)) if len(errors) else None,
        "landmark_error_px_max": float(errors.max()) if len(errors) else None,
        "runs_ms_frame_mean": list(col.run_means) or [mean["ms_frame"]],
    }


def run_table1(model: CandideModel, video_path, actives: dict[str, ActiveModel],
               backends=("gl", "cpu"), max_frames: int | None = None, warmup: int = WARMUP,
               truth=None, peer: str | None = None, source: str | None = None,
               progress: bool = False, runs: int = 1) -> tuple[dict, list[Column]]:
    """Track ``video_path`` per (mode, backend); returns ``(report, columns)``.

    ``truth``: a :class:`~glaam.synth.SyntheticSequence` for that video: the
    tracker then starts from its frame 0 and landmark errors are reported.
    ``runs``: each column is tracked this many times and the run with the
    lowest mean time per frame is reported (tracking is deterministic, so
    only the timings differ; on a shared host the best run is the one the
    fewest other processes disturbed); every run's mean is recorded.
    Backends that cannot be made here are listed under ``unavailable``.
    """
    if runs < 1:
        raise GlaamError(f"runs must be >= 1, got {runs}")
    check_peer(peer)
    load_before = _load_average()
    for mode, active in actives.items():
        if active.mode != mode:
            raise GlaamError(f"the {mode} model is a {active.mode} model")
        active.require_action_units(model, f"the {mode} model")
    if not actives:
        raise GlaamError("Table 1 needs at least one active model (gray or rgb)")
    columns, unavailable = [], []
    for backend in backends:
        if backend not in ("gl", "cpu"):
            raise GlaamError(f"unknown backend {backend!r}; choose gl or cpu")
        for mode in MODES:
            if mode not in actives:
                continue
            tracked = []
            try:
                for _ in range(runs):  # a fresh detector per run: the truth start is used once
                    detector = (guarded_detector(model, required=True) if truth is None else
                                truth_start_detector(truth.params[0], guarded_detector(model, required=False)))
                    tracked.append(track_column(model, actives[mode], backend, video_path, detector, max_frames,
                                                None if truth is None else truth.landmarks, progress))
            except BackendUnavailableError as exc:
                unavailable.append({"backend": backend, "error": str(exc)})
                break
            means = [summarise(c, warmup)["mean"]["ms_frame"] for c in tracked]
            col = tracked[int(np.argmin(means))]
            col.run_means = means
            columns.append(col)
    order = {b: k for k, b in enumerate(backends)}
    columns.sort(key=lambda c: (MODES.index(c.mode), order[c.backend]))  # the paper's order: RGB, then gray
    if not columns:
        raise GlaamError("no backend could run: " + "; ".join(f"{u['backend']}: {u['error']}" for u in unavailable))
    first = columns[0]
    report = {
        "table": "Table 1: timing results",
        "video": str(video_path),
        "source": source or str(video_path),
        "frames_tracked": len(first.index),
        "warmup": warmup,
        "frame_size": _frame_size(video_path),
        "start": ("truth of frame 0 (synthetic sequence); later re-initialisations: colour detector"
                  if truth is not None else "colour detector (first frame and after a loss)"),
        "residual": "cpu (residual, error and dp = U r on the CPU in every column)",
        "models": {m: {"components": a.texture.n_components, "training": a.training} for m, a in actives.items()},
        "paper": PAPER,
        "columns": [summarise(c, warmup) for c in columns],
        "unavailable": unavailable,
        "gray_over_rgb_ms_frame": {},
        "peers": [],
        "machine": machine_description(),
        "load_average": {"before": load_before, "after": _load_average()},
    }
    by = {(c["mode"], c["backend"]): c for c in report["columns"]}
    for b in backends:
        if ("gray", b) in by and ("rgb", b) in by:
            report["gray_over_rgb_ms_frame"][b] = by[("gray", b)]["mean"]["ms_frame"] / by[("rgb", b)]["mean"]["ms_frame"]
    report["gray_over_rgb_ms_frame"]["paper"] = PAPER["gray"]["ms_frame"] / PAPER["rgb"]["ms_frame"]
    if peer == "mediapipe":
        report["peers"].append(time_mediapipe(video_path, max_frames, warmup))
    return report, columns


def _load_average():
    """The 1-minute load average (other processes competing for the cores), or None."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def decode_batch(frame_size, mode: str | None = None) -> int:
    """Frames decoded at a time within :data:`DECODE_BYTES`: each frame's BGR, and for a gray model the
    gray frame prepared beside it (``Tracker.prepare``); at least one.

    Convention: ``frame_size`` ``(W, H)`` pixels; ``mode`` the model's, ``None`` for BGR frames alone.

    >>> decode_batch((640, 480), "gray"), decode_batch((640, 480))
    (436, 582)
    """
    w, h = frame_size
    return max(1, DECODE_BYTES // (w * h * (4 if mode == "gray" else 3)))


def _frame_size(video_path):

    with open_video(video_path) as video:
        return list(video.frame_size)


# ------------------------------------------------------------------ outputs

def _f(x, digits=2) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    return f"{x:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def format_table1(report: dict) -> str:
    """``table1.md``: the paper's layout, measured columns then the paper's."""
    cols = report["columns"]
    paper = report["paper"]
    header = ["Measurement", *(c["label"] for c in cols), "Paper RGB", "Paper Grayscale"]
    rows = []
    digits = {"iterations": 2, "ms_frame": 2, "ms_iteration": 3, "ms_delta_p": 3}
    for key, label in ROWS:
        rows.append([label, *(_f(c["mean"][key], digits[key]) for c in cols),
                     _f(paper["rgb"][key], 2), _f(paper["gray"][key], 2)])
    for key, label in (("ms_frame", "time per frame"), ("ms_iteration", "time per iteration"),
                       ("ms_delta_p", "time for Δp")):
        rows.append([f"Speed-up over the paper, {label} (×)",
                     *(_f(c["speedup_vs_paper"][key], 1) for c in cols), "—", "—"])
    n, w = report["frames_tracked"], report["warmup"]
    size = "x".join(map(str, report["frame_size"]))
    lines = [
        "# Table 1: timing results",
        "",
        f"Video: {report['source']}; {n} frames, {size}. Means over frames {w}..{n - 1} "
        f"(the first {w} frames are warm-up and left out). The paper's columns are its published "
        f"averages over {paper['frames']} frames. Speed-up = the paper's figure / this machine's "
        "(RGB columns against the paper's RGB, grayscale against grayscale).",
        "",
        *_table(header, rows),
        "",
        "## Medians over the same frames",
        "",
        *_table(["Measurement", *(c["label"] for c in cols)],
                [[label, *(_f(c["median"][key], digits[key]) for c in cols)] for key, label in ROWS]
                + [["Time per frame, 90th percentile (ms)", *(_f(c["ms_frame_p90"], 2) for c in cols)]]),
        "",
        "## Time per iteration, split (mean, ms)",
        "",
        *_table(["Part", *(c["label"] for c in cols)], [
            ["Warp j(p) (sample positions from p, remap / shader, readback)", *(_f(c["mean"]["ms_warp"], 3) for c in cols)],
            ["Residual + Δp = U r (CPU)", *(_f(c["mean"]["ms_delta_p"], 3) for c in cols)],
            ["Working window (per start: the face's extent, crop, shrink, RGB's swap, upload)", *(_f(c["mean"]["ms_window"], 3) for c in cols)],
            ["Other (shot-cut check, steps, plausibility, landmarks, bookkeeping)", *(_f(c["mean"]["ms_other"], 3) for c in cols)],
            ["Time per iteration", *(_f(c["mean"]["ms_iteration"], 3) for c in cols)],
        ]),
        "",
        "## Around the search",
        "",
        *_table(["", *(c["label"] for c in cols)], [
            ["Decode per frame, gray conversion included (ms, mean; not in time per frame)", *(_f(c["ms_decode_mean"], 2) for c in cols)],
            ["Detection per frame (ms, mean; in time per frame)", *(_f(c["ms_detect_mean"], 3) for c in cols)],
            ["The detector's confirmations: frames, ms per frame (mean; in time per frame)",
             *(f"{c['verify_frames']}, {_f(c['ms_verify_mean'], 3)}" for c in cols)],
            ["Frames per second (1000 / mean time per frame)", *(_f(c["fps"], 0) for c in cols)],
            ["Frames tracked (success)", *(f"{100 * c['success_rate']:.1f}%" for c in cols)],
            ["Re-initialised frames", *(str(c["reinit_frames"]) for c in cols)],
        ] + ([["Landmark error vs truth (px, median / max)",
                *(f"{_f(c['landmark_error_px_median'], 2)} / {_f(c['landmark_error_px_max'], 2)}" for c in cols)]]
             if any(c["landmark_error_px_median"] is not None for c in cols) else [])),
        "",
    ]
    ratios = report.get("gray_over_rgb_ms_frame", {})
    if len(ratios) > 1:
        lines += ["Grayscale / RGB time per frame: "
                  + ", ".join(f"{b} {r:.2f}" for b, r in ratios.items() if b != "paper")
                  + f" (paper {ratios['paper']:.2f}).", ""]
    for u in report["unavailable"]:
        lines += [f"Backend {u['backend']} unavailable here: {u['error']}", ""]
    if report["peers"]:
        lines += ["## Peers (same frames, same run)", "",
                  *_table(["Peer", "Time per frame (ms, mean)", "median", "face found"],
                          [[p["label"] + (f" {p['version']}" if p.get("version") else ""),
                            _f(p["ms_frame_mean"], 2), _f(p["ms_frame_median"], 2),
                            f"{100 * p['found_rate']:.1f}%"] for p in report["peers"]]), ""]
    m = report["machine"]
    lines += [
        "## How it was measured",
        "",
        f"- Start: {report['start']}.",
        f"- Residual: {report['residual']}.",
        "- Search: " + ", ".join(f"{c['label']} {_SEARCH.get((c.get('search'), c['backend']), '?')}" for c in report["columns"])
        + " (`glaam.tracking.kernel`: compiled where numba is installed; `GLAAM_KERNEL=numpy` runs the NumPy "
        "reference).",
        f"- Time per frame: wall time of `Tracker.process` (time.perf_counter), decode excluded (the frames "
        f"decoded before the timings, {DECODE_BYTES >> 20} MiB of them at a time); "
        "time per iteration = time per frame / iterations (the paper's definition; means: total "
        "time / total iterations); Δp = the tracker's `ms_delta_p` (residual, error, U r) per iteration.",
        "- One iteration = one evaluation of the model at some p (warp + residual + Δp), "
        "step-halving tries included, as `FixedUpdateSearch` counts them.",
        *_runs_line(report),
        f"- Machine: {m.get('cpu')} ({m.get('cores')} cores), GL renderer {m.get('gl_renderer')}, "
        f"LP_NUM_THREADS={m.get('LP_NUM_THREADS')}, Python {m.get('python')}; 1-minute load average "
        f"{report.get('load_average', {}).get('before')} before, {report.get('load_average', {}).get('after')} "
        "after the run (above 0 means other processes shared the cores).",
        "- Paper: 2004-era PC and graphics card, 341 frames; its GPU warp and CPU Δp ran on different chips.",
        "",
    ]
    return "\n".join(lines)


def _runs_line(report: dict) -> list[str]:
    """The best-of-N note, when the columns were tracked more than once."""
    cols = report["columns"]
    if all(len(c.get("runs_ms_frame_mean", [])) <= 1 for c in cols):
        return []
    each = "; ".join(f"{c['label']} " + ", ".join(_f(m, 2) for m in c["runs_ms_frame_mean"]) for c in cols)
    return [f"- Each column was tracked {len(cols[0]['runs_ms_frame_mean'])} times; the table shows the run "
            f"with the lowest mean time per frame. Mean ms per frame of every run: {each}."]


def frames_csv(columns: list[Column]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["mode", "backend", "frame", "iterations", "ms_frame", "ms_warp", "ms_delta_p", "ms_window",
                "ms_detect", "ms_verify", "ms_decode", "success", "reinit", "error_px"])
    for c in columns:
        for row in zip(c.index, c.iterations, c.ms_frame, c.ms_warp, c.ms_delta_p, c.ms_window, c.ms_detect,
                       c.ms_verify, c.ms_decode, c.success, c.reinit, c.error_px):
            i, it, ms, wp, dp, win, det, ver, dec, ok, ri, err = row
            w.writerow([c.mode, c.backend, i, it, f"{ms:.4f}", f"{wp:.4f}", f"{dp:.4f}", f"{win:.4f}", f"{det:.4f}",
                        f"{ver:.4f}", f"{dec:.4f}", int(ok), int(ri), "" if not np.isfinite(err) else f"{err:.4f}"])
    return buf.getvalue()


def save_figure(fig, path: Path) -> Path:
    """Lay out and write ``fig`` to ``path`` (atomically); returns ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path


def plot_table1(report: dict, columns: list[Column], out_dir) -> list[Path]:
    """Per-frame time histogram, iterations over the video, and the split of an iteration
    (matplotlib's Agg canvas, no pyplot state).  Returns the files written."""
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    warmup = report["warmup"]
    paths = []

    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.add_subplot()
    kept = [np.asarray(c.ms_frame)[np.asarray(c.index) >= warmup] for c in columns]
    hi = max(float(np.percentile(k, 99)) for k in kept)
    lo = min(float(k.min()) for k in kept)
    bins = np.linspace(lo, max(hi, lo * 1.01 + 1e-6), 50)
    for c, k in zip(columns, kept):
        ax.hist(np.clip(k, bins[0], bins[-1]), bins=bins, histtype="step", linewidth=1.5,
                label=f"{c.label} (mean {k.mean():.2f}, median {np.median(k):.2f})")
    ax.set_xlabel("time per frame (ms, decode excluded; top 1% clipped into the last bin)")
    ax.set_ylabel("frames")
    ax.set_title(f"Per-frame tracking time, frames {warmup}..{report['frames_tracked'] - 1}")
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out_dir / "table1_frame_times.png"))

    fig = Figure(figsize=(8.5, 4.5))
    ax = fig.add_subplot()
    for c in columns:
        ax.plot(c.index, c.iterations, linewidth=1.0, label=f"{c.label} (mean {np.mean(np.asarray(c.iterations)[np.asarray(c.index) >= warmup]):.2f})")
    for mode in MODES:
        ax.axhline(PAPER[mode]["iterations"], linestyle=":", color="gray", linewidth=1)
    ax.axvspan(-0.5, warmup - 0.5, color="0.9", label="warm-up (left out)")
    ax.set_xlabel("frame")
    ax.set_ylabel("iterations")
    ax.set_title("Iterations per frame (dotted: the paper's means, 6.9 RGB / 6.8 gray)")
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out_dir / "table1_iterations.png"))

    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.add_subplot()
    cols = report["columns"]
    x = np.arange(len(cols))
    bottom = np.zeros(len(cols))
    for key, label in (("ms_warp", "warp"), ("ms_delta_p", "residual + Δp"), ("ms_window", "working window"),
                       ("ms_other", "other")):
        v = np.array([max(c["mean"][key], 0.0) for c in cols])
        ax.bar(x, v, bottom=bottom, label=label)
        bottom += v
    ax.set_xticks(x, [c["label"] for c in cols])
    ax.set_ylabel("ms per iteration (mean)")
    ax.set_title("Split of an iteration")
    ax.legend()
    paths.append(save_figure(fig, out_dir / "table1_split.png"))
    return paths


def write_table1(report: dict, columns: list[Column], out_dir) -> list[Path]:
    """Write ``table1.md``, ``table1.json``, ``table1_frames.csv`` and the plots into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        plots = plot_table1(report, columns, out_dir)
        report["plots"] = [p.name for p in plots]
    except ImportError as exc:
        plots = []
        report["plots"] = []
        report["plots_skipped"] = f"matplotlib is not available ({exc}); pip install matplotlib"
    written = [out_dir / "table1.md", out_dir / "table1.json", out_dir / "table1_frames.csv"]
    atomic_write_text(written[0], format_table1(report))
    atomic_write_text(written[1], json.dumps(finite_json(report), indent=2, allow_nan=False) + "\n")
    atomic_write_text(written[2], frames_csv(columns))
    return written + plots


def finite_json(x):
    """``x`` with NumPy scalars and arrays made plain, and NaN / infinity as None (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return finite_json(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x
