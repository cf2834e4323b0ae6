"""``glaam bench convergence``: how far from the truth the search still converges.

Protocol (a reproducible version of the usual active-model capture-range test):

* A synthetic astronaut sequence (:mod:`glaam.synth`, default 240 frames
  640x480, so every action unit moves) is split: person-specific gray and
  RGB models are trained on its **even** frames (no mirroring), the test
  faces are **odd** frames (never trained on), evenly spread over the video.
* For each parameter group -- ``rx``, ``ry``, ``rz`` (radians), ``tx``,
  ``ty`` (model units along the face's own axes, applied with
  :func:`glaam.candide.pose.compose`), ``scale`` (relative:
  ``scale * (1 + d)``) and the six action units **jointly** (each moved by
  ``d`` with a seeded random sign) -- and each initial displacement ``d``
  of an increasing list, the truth is displaced by ``+d`` and by ``-d`` (for
  the AUs: a sign pattern and its negation).
* From each displaced start, the search (:class:`FixedUpdateSearch`, the
  tracker's settings) runs on the working window cut around the *start*
  (as the tracker would cut it, :func:`glaam.warp.window.working_window`).
* A trial has **converged** when the final median distance between the
  model's vertices and the true vertices is below ``threshold_px`` (default
  1 frame pixel; at 640x480 the face is about 180 px wide, so 1 px is about
  0.6 % of its width).  The frequency of convergence is converged / trials
  per (mode, group, displacement).

Outputs: ``convergence.json`` (all frequencies, with the median final
error, median initial vertex displacement and mean iterations per level)
and ``convergence.png`` (one panel per group, RGB vs gray, plus a panel of
all groups against the initial vertex displacement in pixels).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from glaam.activemodel import ActiveModel
from glaam.bench.machine import machine_description
from glaam.bench.table1 import finite_json, save_figure
from glaam.candide.model import CandideModel
from glaam.candide.pose import compose, pose_points
from glaam.errors import GlaamError
from glaam.io.atomic import atomic_write_text
from glaam.synth import load_sequence
from glaam.synth.astronaut import synthesize_astronaut
from glaam.tracking.search import FixedUpdateSearch
from glaam.training.faces import collect_faces
from glaam.training.sequence import train_on_sequence
from glaam.warp import NormalisedLayout, make_backend
from glaam.warp.window import working_window

GROUPS = ("rx", "ry", "rz", "tx", "ty", "scale", "au")
#: Largest initial displacement per group; levels are ``max * (1..n) / n``.
MAX_DISPLACEMENT = {"rx": 1.0, "ry": 1.0, "rz": 1.0, "tx": 0.5, "ty": 0.5, "scale": 0.5, "au": 1.5}
UNITS = {"rx": "rad", "ry": "rad", "rz": "rad", "tx": "model units", "ty": "model units",
         "scale": "relative", "au": "AU level (all six, random signs)"}
LABELS = {"rx": "rx (pitch)", "ry": "ry (yaw)", "rz": "rz (roll)", "tx": "tx", "ty": "ty",
          "scale": "scale", "au": "action units (jointly)"}
THRESHOLD_PX = 1.0
DEFAULT_FRAMES = 240
DEFAULT_FACES = 30
DEFAULT_LEVELS = 10
MODES = ("rgb", "gray")


def displacements(group: str, levels: int = DEFAULT_LEVELS, maximum: float | None = None) -> np.ndarray:
    """The increasing initial displacements tried for ``group``."""
    if group not in GROUPS:
        raise GlaamError(f"unknown parameter group {group!r}; choose from {', '.join(GROUPS)}")
    if levels < 1:
        raise GlaamError("the number of displacement levels must be at least 1")
    top = MAX_DISPLACEMENT[group] if maximum is None else float(maximum)
    return top * np.arange(1, levels + 1) / levels


def perturbation(group: str, d: float, n_params: int, signs=None) -> np.ndarray:
    """The local update ``dp`` that displaces ``group`` by ``d`` (``signs``: the AUs' pattern)."""
    dp = np.zeros(n_params)
    if group == "au":
        k = n_params - 6
        signs = np.ones(k) if signs is None else np.asarray(signs, float)
        dp[6:] = d * signs
    else:
        dp[GROUPS.index(group)] = d
    return dp


def held_out_indices(n_frames: int, n_faces: int) -> list[int]:
    """``n_faces`` odd frame indices spread evenly over ``[0, n_frames)``."""
    odd = np.arange(1, n_frames, 2)
    if not len(odd):
        raise GlaamError(f"a {n_frames}-frame sequence has no odd (test) frames")
    n = min(n_faces, len(odd))
    return sorted({int(odd[int(round(i))]) for i in np.linspace(0, len(odd) - 1, n)})


def run_convergence(model: CandideModel, frames: dict[int, np.ndarray], truth_params: np.ndarray,
                    truth_landmarks: np.ndarray, actives: dict[str, ActiveModel], backend_name: str = "cpu",
                    groups=GROUPS, levels: int = DEFAULT_LEVELS, threshold_px: float = THRESHOLD_PX,
                    seed: int = 0, progress: bool = False) -> dict:
    """Frequencies of convergence per mode, group and displacement.

    ``frames``: ``{index: BGR frame}`` of the test faces; ``truth_params``
    and ``truth_landmarks`` indexed by frame; ``actives`` ``{mode: model}``.
    """
    groups = tuple(groups)
    for g in groups:
        displacements(g, levels)  # validates
    if not frames:
        raise GlaamError("no test faces")
    if not threshold_px > 0:
        raise GlaamError("the convergence threshold must be a positive number of pixels")
    backend = make_backend(backend_name, NormalisedLayout(model))
    results = {}
    t_start = time.perf_counter()
    n_trials = 0
    bar = None
    total = len(actives) * len(groups) * levels * len(frames) * 2
    if progress:
        bar = tqdm(total=total, unit="search", desc="convergence", disable=None)
    try:
        for mode in MODES:
            if mode not in actives:
                continue
            active = actives[mode]
            search = FixedUpdateSearch(model, active, backend)
            shape_levels = np.asarray(active.shape_levels, float)
            per_group = {}
            for g in groups:
                rng = np.random.default_rng([seed, GROUPS.index(g)])
                ds = displacements(g, levels)
                rows = {"displacement": ds.tolist(), "unit": UNITS[g], "frequency": [], "trials": [],
                        "converged": [], "final_error_px_median": [], "initial_error_px_median": [],
                        "iterations_mean": []}
                for d in ds:
                    ok, finals, initials, iters = 0, [], [], []
                    for i, frame in frames.items():
                        truth = truth_params[i]
                        signs = rng.choice([-1.0, 1.0], active.n_params - 6) if g == "au" else None
                        for sign in (1.0, -1.0):
                            dp = perturbation(g, sign * d, active.n_params, signs)
                            p0 = compose(truth, dp)
                            v0 = pose_points(model.shape(p0[6:], shape_levels), p0)[:, :2]
                            initials.append(float(np.median(np.linalg.norm(v0 - truth_landmarks[i], axis=1))))
                            window = working_window(frame, p0, mode=mode)
                            backend.set_frame(window.image)
                            res = search.run(window.to_window(p0), shape_levels)
                            pf = window.to_frame(res.params)
                            err = float("inf")
                            if np.isfinite(pf).all():
                                v = pose_points(model.shape(pf[6:], shape_levels), pf)[:, :2]
                                err = float(np.median(np.linalg.norm(v - truth_landmarks[i], axis=1)))
                            finals.append(err)
                            iters.append(res.iterations)
                            ok += err < threshold_px
                            n_trials += 1
                            if bar:
                                bar.update()
                    n = len(finals)
                    rows["frequency"].append(ok / n)
                    rows["trials"].append(n)
                    rows["converged"].append(int(ok))
                    med = float(np.median(finals))
                    rows["final_error_px_median"].append(med if np.isfinite(med) else None)
                    rows["initial_error_px_median"].append(float(np.median(initials)))
                    rows["iterations_mean"].append(float(np.mean(iters)))
                rows["capture_90"] = capture_range(rows["displacement"], rows["frequency"], 0.9)
                per_group[g] = rows
            results[mode] = per_group
    finally:
        if bar:
            bar.close()
        backend.close()
    seconds = time.perf_counter() - t_start
    return {
        "experiment": "frequency of convergence against initial displacement",
        "threshold_px": threshold_px,
        "criterion": f"final median vertex error < {threshold_px:g} px (frame pixels) from the truth",
        "backend": backend_name,
        "test_frames": sorted(frames),
        "groups": list(groups),
        "levels": levels,
        "trials_per_level": 2 * len(frames),
        "results": results,
        "searches": n_trials,
        "ms_per_search": 1e3 * seconds / max(n_trials, 1),
    }


def capture_range(ds, freqs, level: float) -> float | None:
    """The largest displacement up to which every frequency is ``>= level`` (None: not even the first)."""
    best = None
    for d, f in zip(ds, freqs):
        if f < level:
            break
        best = float(d)
    return best


def prepare(model: CandideModel, work_dir, n_frames: int = DEFAULT_FRAMES, size=(640, 480), seed: int = 0,
            n_faces: int = DEFAULT_FACES, modes=MODES, train_backend: str = "cpu", progress: bool = False):
    """Synthesize the sequence in ``work_dir``, train on its even frames, read the test faces.

    Returns ``(actives, frames, sequence)``.
    """
    if n_frames < 4:
        raise GlaamError("the convergence sequence needs at least 4 frames (even ones to train, odd to test)")
    if n_faces < 1:
        raise GlaamError("--faces must be at least 1")
    seq_dir = synthesize_astronaut(Path(work_dir), model, n_frames, size, seed, progress)
    seq = load_sequence(seq_dir)
    sources = collect_faces(model, [seq_dir], stride=2).sources  # frames 0, 2, 4, ...
    actives = train_on_sequence(model, seq_dir, modes, backend=train_backend, sources=sources,
                                  progress=progress)
    wanted = set(held_out_indices(len(seq.frames), n_faces))
    frames = {i: f for i, f in enumerate(seq.read_frames(rgb=False)) if i in wanted}
    if len(frames) != len(wanted):
        raise GlaamError(f"{seq.video_path}: could not decode every test frame")
    return actives, frames, seq


def run_experiment(model: CandideModel, out_dir, n_faces: int = DEFAULT_FACES, n_frames: int = DEFAULT_FRAMES,
                   size=(640, 480), groups=GROUPS, levels: int = DEFAULT_LEVELS,
                   threshold_px: float = THRESHOLD_PX, backend: str = "cpu", seed: int = 0,
                   keep_sequence: bool = False, progress: bool = False) -> tuple[dict, list[Path]]:
    """The whole experiment: prepare, run, write ``convergence.json`` and the plot."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="glaam-convergence-") as tmp:
        work = out_dir / "sequence" if keep_sequence else Path(tmp) / "sequence"
        actives, frames, seq = prepare(model, work, n_frames, size, seed, n_faces, progress=progress)
        report = run_convergence(model, frames, seq.params, seq.landmarks, actives, backend, groups,
                                 levels, threshold_px, seed, progress)
    widths = [float(np.ptp(seq.landmarks[i][:, 0])) for i in frames]
    report["sequence"] = {"frames": len(seq.frames), "size": list(size), "seed": seed,
                          "source": "synthetic astronaut (glaam.synth, default motion)",
                          "train": "even frames", "test": "odd frames",
                          "face_width_px_median": float(np.median(widths)),
                          **({"folder": str(work)} if keep_sequence else {})}
    report["models"] = {m: {"components": a.texture.n_components, "faces": a.training.get("faces_used")}
                        for m, a in actives.items()}
    report["machine"] = machine_description()
    return report, write_convergence(report, out_dir)


def write_convergence(report: dict, out_dir) -> list[Path]:
    out_dir = Path(out_dir)
    paths = [out_dir / "convergence.json"]
    try:
        paths.append(plot_convergence(report, out_dir / "convergence.png"))
        report["plots"] = [paths[-1].name]
    except ImportError as exc:
        report["plots"] = []
        report["plots_skipped"] = f"matplotlib is not available ({exc}); pip install matplotlib"

    atomic_write_text(paths[0], json.dumps(finite_json(report), indent=2, allow_nan=False) + "\n")
    return paths


def plot_convergence(report: dict, path) -> Path:
    from matplotlib.figure import Figure


    groups = report["groups"]
    n = len(groups) + 1
    ncols = min(4, n)
    nrows = int(np.ceil(n / ncols))
    fig = Figure(figsize=(3.4 * ncols, 2.9 * nrows))
    style = {"rgb": dict(color="tab:red", marker="o"), "gray": dict(color="0.3", marker="s")}
    axes = [fig.add_subplot(nrows, ncols, k + 1) for k in range(n)]
    for ax, g in zip(axes, groups):
        for mode, per_group in report["results"].items():
            r = per_group[g]
            ax.plot(r["displacement"], r["frequency"], label={"rgb": "RGB", "gray": "gray"}[mode],
                    markersize=3, **style[mode])
        ax.set_title(LABELS[g], fontsize=9)
        ax.set_xlabel(f"initial displacement ({UNITS[g].split(' (')[0]})", fontsize=8)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    ax = axes[len(groups)]
    for mode, per_group in report["results"].items():
        for g in groups:
            r = per_group[g]
            ax.plot(r["initial_error_px_median"], r["frequency"], linewidth=0.8, alpha=0.8,
                    color=style[mode]["color"])
            if mode == "rgb":
                ax.annotate(g, (r["initial_error_px_median"][-1], r["frequency"][-1]), fontsize=6,
                            xytext=(2, 2), textcoords="offset points")
    ax.set_title("all groups (red RGB, gray gray)", fontsize=9)
    ax.set_xlabel("initial median vertex displacement (px)", fontsize=8)
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    for ax in axes[::ncols]:
        ax.set_ylabel("frequency of convergence", fontsize=8)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Convergence (< {report['threshold_px']:g} px median vertex error), "
                 f"{report['trials_per_level']} trials per point", fontsize=10)
    return save_figure(fig, Path(path))


def format_summary(report: dict) -> str:
    """A few lines: per group and mode, the 90 % capture range and the frequency at the largest displacement."""
    lines = [f"convergence: {report['trials_per_level']} trials per displacement, converged = "
             f"{report['criterion']}; {report['searches']} searches, {report['ms_per_search']:.1f} ms each"]
    lines.append(f"{'group':<8} {'unit':<12} " + " ".join(
        f"{MODES_LABEL[m]:>22}" for m in report["results"]))
    for g in report["groups"]:
        cells = []
        for mode, per_group in report["results"].items():
            r = per_group[g]
            cap = r["capture_90"]
            cells.append(f"{'<' + format(r['displacement'][0], 'g') if cap is None else format(cap, '.3g'):>8} "
                         f"(@{r['displacement'][-1]:.3g}: {r['frequency'][-1]:.2f})")
        lines.append(f"{g:<8} {UNITS[g].split(' (')[0]:<12} " + " ".join(f"{c:>22}" for c in cells))
    lines.append("(per mode: largest displacement converging >= 90% of the time, "
                 "and the frequency at the largest displacement tried)")
    return "\n".join(lines)


MODES_LABEL = {"rgb": "RGB", "gray": "gray"}
