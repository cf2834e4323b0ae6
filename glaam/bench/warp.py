"""``glaam bench warp``: microseconds per warp, GL and CPU, gray and RGB, side by side.

The frame is a 640x480 photo (a 300-W face when ../shared is there, else the
scikit-image astronaut, else noise) with the model at a typical tracking pose
(face about 180 px wide).  Per backend and mode: the frame is uploaded once,
then ``repeats`` warps are timed one by one; medians (and 90th percentiles)
are reported, warm-up excluded.  Two per-warp figures: ``warp`` from the
projected vertices, and ``sample_at`` from the sample positions the search
computes straight from ``p`` (what one search iteration pays for sampling).
A backend other than the CPU reference also reports how far its samples are
from the reference's, in gray levels, at eight sub-pixel shifts of that pose.
"""

from __future__ import annotations

import cv2
import numpy as np

from glaam.candide.model import CandideModel
from glaam.candide.pose import pose_points
from glaam.candide.projector import PersonGeometry
from glaam.errors import BackendUnavailableError
from glaam.io.images import to_mode
from glaam.io.paths import shared_dir
from glaam.tracking.timing import time_calls
from glaam.warp import BACKENDS, NormalisedLayout, make_backend

SIZE = (640, 480)


def benchmark_frame(size=SIZE) -> tuple[np.ndarray, str]:
    """A BGR test frame of ``size`` and where it came from."""
    shared = shared_dir() / "data" / "faces-300w" / "afw" / "134212_1.jpg"
    img = cv2.imread(str(shared)) if shared.is_file() else None
    source = str(shared)
    if img is None:
        try:
            from skimage import data

            img, source = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR), "skimage astronaut"
        except ImportError:
            img = np.random.default_rng(0).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
            source = "noise"
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA), source


def typical_params(model: CandideModel, size=SIZE) -> np.ndarray:
    p = np.zeros(6 + model.n_action_units)
    p[:3] = (0.08, -0.15, 0.05)
    p[3:6] = (size[0] / 2, size[1] / 2, 150.0)
    p[6] = 0.2
    return p


def typical_vertices(model: CandideModel, size=SIZE) -> np.ndarray:
    p = typical_params(model, size)
    return pose_points(model.shape(p[6:]), p)[:, :2]


def run_warp_benchmark(model: CandideModel, repeats: int = 2000) -> list[dict]:
    """One row per (backend, mode): median/p90 µs per warp and per frame upload."""
    layout = NormalisedLayout(model)
    frame, _ = benchmark_frame()
    verts = typical_vertices(model)
    positions = PersonGeometry(model, layout).samples.rows(typical_params(model))
    # the agreement check: the typical pose moved by sub-pixel steps, so samples fall between texels
    shifts = np.random.default_rng(0).uniform(-0.5, 0.5, (8, 2, 1)).astype(np.float32)
    reference = make_backend("cpu", layout)
    rows = []
    for name in BACKENDS:
        try:
            backend = make_backend(name, layout)
        except BackendUnavailableError as exc:
            rows.append({"backend": name, "error": str(exc)})
            continue
        for mode in ("gray", "rgb"):
            img = to_mode(frame, mode)
            upload = time_calls(lambda: backend.set_frame(img), max(repeats // 10, 20), warmup=5)
            backend.set_frame(img)
            warp = time_calls(lambda: backend.warp(verts), repeats)
            sample = time_calls(lambda: backend.sample_at(positions), repeats) if backend.samples_positions else None
            levels = None
            if name != "cpu" and backend.samples_positions:
                reference.set_frame(img)
                levels = _levels_apart(backend, reference, [positions + d for d in shifts])
            rows.append({
                "backend": name, "mode": mode, "frame": f"{SIZE[0]}x{SIZE[1]}",
                "warp_us_median": float(np.median(warp) * 1e6),
                "warp_us_p90": float(np.percentile(warp, 90) * 1e6),
                "sample_at_us_median": None if sample is None else float(np.median(sample) * 1e6),
                "upload_us_median": float(np.median(upload) * 1e6),
                "vs_cpu_levels_mean": None if levels is None else float(levels.mean()),
                "vs_cpu_levels_p99": None if levels is None else float(np.percentile(levels, 99)),
                "repeats": repeats,
            })
        backend.close()
    reference.close()
    return rows


def _levels_apart(backend, reference, positions) -> np.ndarray:
    """``|backend - reference|`` in gray levels (1/255) over the valid samples at each ``(2, N)`` of ``positions``."""
    out = []
    for xy in positions:
        (a, valid), (b, _) = backend.sample_at(xy), reference.sample_at(xy)
        out.append((np.abs(a - b)[valid] * 255).ravel())
    return np.concatenate(out)


def format_rows(rows: list[dict]) -> str:
    lines = ["| backend | mode | warp median (µs) | warp p90 (µs) | sample_at median (µs) "
             "| frame upload median (µs) | sample_at vs cpu, mean / p99 (gray levels) |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['backend']} | unavailable: {r['error']} | | | | | |")
        else:
            sample = "—" if r["sample_at_us_median"] is None else f"{r['sample_at_us_median']:.1f}"
            apart = ("—" if r["vs_cpu_levels_mean"] is None
                     else f"{r['vs_cpu_levels_mean']:.3f} / {r['vs_cpu_levels_p99']:.3f}")
            lines.append(f"| {r['backend']} | {r['mode']} | {r['warp_us_median']:.1f} | "
                         f"{r['warp_us_p90']:.1f} | {sample} | {r['upload_us_median']:.1f} | {apart} |")
    return "\n".join(lines)
