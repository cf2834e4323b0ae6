"""Table 1's time per iteration taken apart: the tracker's calls timed warm, one by one.

Usage: ``.venv/bin/python benchmarks/iteration_floor.py BENCH_DIR [--frame F] [--repeat N]``

``BENCH_DIR`` is what ``glaam bench --out BENCH_DIR`` wrote: its person
models (``models/person-<mode>.npz``), its synthetic sequence with the truth
(``sequence/``) and ``table1.json``.  On frame ``F`` of that sequence, at its
true parameters, every call a tracked frame makes is timed alone, warm (each
``N`` times, median):

- per iteration: the sample positions from ``p`` (``PersonGeometry.samples.rows``),
  the backend's ``sample_at`` (sampling and, on gl, the readback), the CPU
  residual with its error and ``dp``, and a step's bookkeeping (``compose``
  and the lip contact); in a column whose search was compiled
  (``table1.json``'s ``search``, :mod:`glaam.tracking.kernel`) instead one
  compiled evaluation through :meth:`CompiledSearch.evaluate
  <glaam.tracking.kernel.CompiledSearch.evaluate>` (the kernel's steps cost
  well under a microsecond; on gl its sampling is ``sample.comp``'s GL
  calls, made from the compiled code);
- per frame: the working window (the face's extent, crop, shrink, and for
  RGB the channel swap: ``Tracker.window``) and its upload (``set_frame``);
  and the detector's confirmations of the kept track
  (``FaceFinder.confirm`` of the fit's box), each spread over the frames at
  the column's rate (``table1.json``'s ``verify_frames``: every
  ``verify_interval`` frames and after an error jump).
  The window is cut from the frame as Table 1 prepares it (``Tracker.prepare``:
  a gray model's frame converted whole, before the timings), so the gray
  conversion is in neither sum.

Their sum per iteration, the per-frame calls spread over Table 1's
iterations per frame, is what an iteration would cost if the search loop
added nothing and every call found its data in the cache.  The table sets it
beside the per-iteration target (:data:`TARGETS`) and Table 1's measured
mean: the difference is the search loop's own Python and the caches the
decoder leaves cold (``benchmarks/decode_cache.py``).

A second table times the library calls inside those (NumPy, OpenCV,
moderngl, through glaam's few-line wrappers where it has them: ``to_mode``,
``shrink``, the gl ``sample_at``) on the same data: the positions
product, the sampling (``cv2.remap`` on cpu), the residual's matrix product, the
channel swap of the shrunk window (rgb; gray: none), the block mean, the
frame's copy for the backend (cpu: its conversion to float; gl: the texture
write of its 8-bit texels, RGBA for colour), and a confirmation's conversion of its crop to
gray, its resize and the detector's run (dlib's, at the column's rate); in a compiled column the
kernel's own evaluation called bare (:meth:`CompiledSearch.bare_evaluation
<glaam.tracking.kernel.CompiledSearch.bare_evaluation>`: positions, sampling (on gl the GL calls
of ``sample.comp``), residual), which is the only call the compiled search makes per iteration, and per
frame the compiled work a fit adds to its evaluations (:meth:`CompiledSearch.bare_fit_work
<glaam.tracking.kernel.CompiledSearch.bare_fit_work>`: the window's rect from the vertices' extent, on gl
the sampling's bindings, the texture structure of the sample it ends on, the landmarks; each part called
bare, as the evaluation is, once a frame: one fit a frame, the fewest); the NumPy columns' floors leave
that work out (there it is a dozen small NumPy calls).  Their sum per iteration is what a search loop
compiled around the same libraries could reach.  For the gl columns a third table times ``sample_at``
against the same call with the sampling left out of its kernel (``DISPATCH_ONLY`` in
``glaam/shaders/sample.comp``): what is left is llvmpipe's dispatch and the round trip.

``--track R``: each column's Table 1 time per frame measured again in this run, just before its
calls are timed: the sequence tracked ``R`` times as ``glaam bench`` tracks it
(:func:`glaam.bench.table1.track_column`, its frames decoded before the timings), the fastest
kept, in place of ``table1.json``'s figures, which were measured minutes before the calls, while
this host's speed drifts by more than the floor's margin.  Exit status 2 with one line on a
folder without those files.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from itertools import islice
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "0")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glaam.activemodel import load_active_model  # noqa: E402
from glaam.bench.table1 import guarded_detector, summarise, track_column  # noqa: E402
from glaam.candide import load_default_model  # noqa: E402
from glaam.candide.pose import compose  # noqa: E402
from glaam.detect.detectors import params_box, truth_start_detector  # noqa: E402
from glaam.errors import GlaamError  # noqa: E402
from glaam.io.images import to_mode  # noqa: E402
from glaam.synth.sequence import load_sequence  # noqa: E402
from glaam.texture import CpuResidual  # noqa: E402
from glaam.tracking import kernel  # noqa: E402
from glaam.tracking.search import SearchSettings  # noqa: E402
from glaam.tracking.timing import time_calls  # noqa: E402
from glaam.tracking.tracker import Tracker, TrackerSettings  # noqa: E402
from glaam.warp import NormalisedLayout, make_backend  # noqa: E402
from glaam.warp.base import unit_floats  # noqa: E402
from glaam.warp.window import WORKING_SCALE, shrink  # noqa: E402

#: the project's per-iteration targets on llvmpipe, ms: (mode, backend) -> target
TARGETS = {("gray", "gl"): 0.06, ("gray", "cpu"): 0.08, ("rgb", "gl"): 0.08, ("rgb", "cpu"): 0.13}


def median_us(fn, repeat: int) -> float:
    return float(np.median(time_calls(fn, repeat, warmup=50)) * 1e6)


#: the per-iteration entries of time_column's dicts (the others are per frame)
PER_ITERATION = ("positions", "sample_at", "residual", "step", "evaluation",
                 "sampling", "matrix product", "kernel evaluation")


def time_column(model, active, backend_name: str, frame: np.ndarray, p: np.ndarray, repeat: int,
                search: str = "numpy", confirmations: float = 0.0):
    """``(calls, library, dispatch)``: median µs of each of the tracker's calls, of the library calls
    inside them, and the gl dispatch timings (None on cpu); ``search`` as ``table1.json`` names it;
    ``confirmations`` the detector's confirmations per frame (their entries are per frame at that rate)."""
    backend = make_backend(backend_name, NormalisedLayout(model))
    try:
        residual = CpuResidual(active.texture, active.update)
        settings = TrackerSettings(search=SearchSettings(kernel=search))
        tracker = Tracker(model, active, backend, detector=lambda f: [], residual=residual, settings=settings)
        image = tracker.prepare(frame).image  # as Table 1 prepares its frames
        image_shape = image.shape
        window = tracker.window(image, p)
        backend.set_frame(window.image)
        q = window.to_window(p)
        geometry = tracker.search.geometry(tracker.shape_levels)
        xy = geometry.samples.rows(q)
        sampled = backend.sample_at(xy)
        dp, _ = residual(*sampled)
        calls = {
            "positions": median_us(lambda: geometry.samples.rows(q), repeat),
            "sample_at": median_us(lambda: backend.sample_at(xy), repeat),
            "residual": median_us(lambda: residual(*sampled), repeat),
            "step": median_us(lambda: geometry.lips.project(compose(q, 0.5 * dp)), repeat),
            "window": median_us(lambda: tracker.window(image, p), repeat),
            "upload": median_us(lambda: backend.set_frame(window.image), repeat),
        }
        confirm = confirmation_us(tracker.finder, frame, p, max(1, repeat // 20)) if confirmations else None

        # the same data through the bare calls: the crop the window shrank (whole blocks), its
        # conversion, the block mean, the float frame; a product of the Projector's shapes
        n = round(1.0 / window.factor)
        small = window.image
        h, w = small.shape[:2]
        crop = image[window.y0 : window.y0 + n * h, window.x0 : window.x0 + n * w]
        gray = active.mode == "gray"
        floats = small.astype(np.float32)
        rng = np.random.default_rng(0)
        coefficients = rng.normal(size=(2, 4 * (1 + model.n_action_units))).astype(np.float32)
        points = rng.normal(size=(xy.shape[1], coefficients.shape[1])).astype(np.float32)  # points as rows
        j = sampled[0].reshape(-1)
        if backend_name == "cpu":
            def sample():
                return cv2.remap(floats, xy[0:1], xy[1:2], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

            frame_copy = ("to float", lambda: unit_floats(small))  # CpuWarp's float frame
        else:
            def sample():  # moderngl's write, dispatch and read, and two small NumPy steps
                return backend.sample_at(xy)

            texture = backend._frame_tex

            def upload():  # set_frame's: the 8-bit texels (RGBA for colour) into the frame texture
                texture.write(small if gray else cv2.cvtColor(small, cv2.COLOR_RGB2RGBA))

            frame_copy = ("texture write", upload)
        library = {
            "positions": median_us(lambda: np.ascontiguousarray((points @ coefficients.T).T), repeat),
            "sampling": median_us(sample, repeat),
            "matrix product": median_us(lambda: residual.matrix @ j, repeat),
            "conversion": 0.0 if gray else median_us(lambda: to_mode(small, "rgb"), repeat),
            "block mean": median_us(lambda: shrink(crop, n), repeat),
            frame_copy[0]: median_us(frame_copy[1], repeat),
        }
        if confirm is not None:
            calls["confirmation"] = confirm[0] * confirmations
            library["detector"] = confirm[1] * confirmations
        if search == "compiled":  # one compiled evaluation per iteration replaces the per-iteration calls
            compiled = tracker.search.compiled(tracker.shape_levels)
            image = backend.image if backend_name == "cpu" else None  # cpu: the uint8 window; gl: its texture
            calls = {"evaluation": median_us(lambda: compiled.evaluate(image, q), repeat),
                     **{k: calls[k] for k in ("window", "upload", "confirmation") if k in calls}}
            bare = compiled.bare_evaluation(image, q)
            compiled.evaluate(image, q)  # the sample whose structure the fit's work measures
            s = tracker.settings
            fit_work = compiled.bare_fit_work(p, s.window_margin, image_shape, WORKING_SCALE, s.window_size_step)
            library = {"kernel evaluation": median_us(bare, repeat),
                       **{k: library[k] for k in ("conversion", "block mean", "texture write", "detector")
                          if k in library},
                       "kernel per fit": median_us(fit_work, repeat)}
        return calls, library, (dispatch_only_us(model, backend, window.image, xy, repeat)
                                if backend_name == "gl" else None)
    finally:
        backend.close()


def tracked_again(model, active, backend_name: str, sequence, runs: int) -> dict:
    """A Table 1 column's summary (:func:`~glaam.bench.table1.summarise`) of the fastest of ``runs``
    tracks of ``sequence`` from its truth at frame 0, as ``glaam bench`` tracks it."""
    best = None
    for _ in range(runs):
        detector = truth_start_detector(sequence.params[0], guarded_detector(model, required=False))
        col = summarise(track_column(model, active, backend_name, sequence.video_path, detector))
        if best is None or col["mean"]["ms_frame"] < best["mean"]["ms_frame"]:
            best = col
    return best


def confirmation_us(finder, frame_bgr: np.ndarray, p: np.ndarray, repeat: int) -> tuple[float, float]:
    """Median µs of the tracker's confirmation of the fit at ``p`` (``FaceFinder.confirm``), and the
    sum of the library calls inside it: the crop's conversion to gray, its resize (through the
    finder's ``_scaled``), the detector's run (through its few-line wrapper)."""
    fit_box = params_box(p, finder.method)
    x0, y0, x1, y1, factor = finder._crop_region(frame_bgr.shape, fit_box.center, fit_box.w)
    crop = frame_bgr[y0:y1, x0:x1]
    gray = np.ascontiguousarray(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY))
    scaled = finder._scaled(gray, factor)
    library = (median_us(lambda: cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), repeat)
               + median_us(lambda: finder._scaled(gray, factor), repeat)
               + median_us(lambda: finder._detect(scaled), repeat))
    return median_us(lambda: finder.confirm(frame_bgr, fit_box), repeat), library


def dispatch_only_us(model, backend, image, xy, repeat: int, blocks: int = 20) -> tuple[float, float]:
    """Median µs of the gl ``sample_at``, and of the same with ``sample.comp``'s sampling left out.

    The two differ by a few µs and the host's speed drifts by more within
    seconds, so they are timed in alternating blocks of ``repeat / blocks`` calls.
    """
    from glaam.warp.gl import GlWarp

    bare = GlWarp(NormalisedLayout(model), ctx=backend.ctx, sampler_defines="#define DISPATCH_ONLY")
    try:
        bare.set_frame(image)
        times = {"full": [], "bare": []}
        for _ in range(blocks):
            for name, warp in (("full", backend), ("bare", bare)):
                times[name].extend(time_calls(lambda: warp.sample_at(xy), max(1, repeat // blocks), warmup=10))
        return float(np.median(times["full"]) * 1e6), float(np.median(times["bare"]) * 1e6)
    finally:
        bare.close()


def table(title: str, rows: list[tuple[str, dict, float]], report_columns) -> None:
    """One table per set of parts (the compiled columns time other calls than the NumPy ones).

    Per iteration = the per-iteration parts + the per-frame ones / iterations; per frame = that
    times the iterations, beside Table 1's mean time per frame and its ratio to this floor.
    """
    groups: dict[tuple, list] = {}
    for row, col in zip(rows, report_columns):
        groups.setdefault(tuple(row[1]), []).append((row, col))
    for names, members in groups.items():
        print(title)
        detector = next((k for k in ("confirmation", "detector") if k in names), None)
        print("| column | " + " | ".join(names) + " | per iteration (ms) | Table 1 mean (ms) | target (ms) "
              "| per frame (ms) | Table 1 per frame (ms) | Table 1 / floor |"
              + (" the same, confirmations left out |" if detector else ""))
        print("|---|" + "---:|" * (len(names) + 6 + bool(detector)))
        for (label, us, iterations), col in members:
            per_frame = sum(v for k, v in us.items() if k not in PER_ITERATION)
            per_iteration = (sum(v for k, v in us.items() if k in PER_ITERATION) + per_frame / iterations) / 1e3
            cells = " | ".join(f"{us[k]:.1f}" for k in names)
            measured = col["mean"]["ms_frame"]
            floor = per_iteration * iterations
            without = ""
            if detector:  # both sides without the confirmations: Table 1's own time of them, the floor's entry
                without = f" {(measured - col['ms_verify_mean']) / (floor - us[detector] / 1e3):.2f} |"
            print(f"| {label} | {cells} | {per_iteration:.3f} | {col['mean']['ms_iteration']:.3f} | "
                  f"{TARGETS[(col['mode'], col['backend'])]:.2f} | {floor:.3f} | "
                  f"{measured:.3f} | {measured / floor:.2f} |{without}")
        print()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench_dir", type=Path, help="a `glaam bench --out` folder")
    ap.add_argument("--frame", type=int, default=100, help="frame of the sequence (default 100)")
    ap.add_argument("--repeat", type=int, default=2000, help="calls timed per part (default 2000)")
    ap.add_argument("--track", type=int, default=0, metavar="R",
                    help="track each column R times in this run, before its calls, for its Table 1 time "
                         "(default 0: table1.json's)")
    args = ap.parse_args(argv)
    try:
        if args.track < 0:
            raise GlaamError("--track must be >= 0")
        report = json.loads((args.bench_dir / "table1.json").read_text(encoding="utf-8"))
        sequence = load_sequence(args.bench_dir / "sequence")
        if not 0 <= args.frame < len(sequence.params):
            raise GlaamError(f"--frame must be in 0..{len(sequence.params) - 1}")
        p = sequence.params[args.frame]
        frame = next(islice(sequence.read_frames(rgb=False), args.frame, None))  # BGR, as the tracker's
        model = load_default_model()
        actives = {m: load_active_model(args.bench_dir / "models" / f"person-{m}.npz") for m in ("rgb", "gray")}
    except (OSError, ValueError, KeyError, StopIteration, GlaamError) as exc:
        print(f"iteration_floor.py: {exc}", file=sys.stderr)
        return 2

    print(f"{args.bench_dir}: frame {args.frame}, median µs per call over {args.repeat} calls, warm; "
          "per iteration = the per-iteration calls + the per-frame ones / Table 1's iterations per frame"
          + (f"; Table 1's figures from the fastest of {args.track} tracks per column, in this run, before its "
             "calls" if args.track else ""))
    print()
    columns = []
    calls, library, bare = [], [], []
    for col in report["columns"]:
        if args.track:
            col = tracked_again(model, actives[col["mode"]], col["backend"], sequence, args.track)
        columns.append(col)
        active, iterations = actives[col["mode"]], col["mean"]["iterations"]
        search = col.get("search") or "numpy"
        if search == "compiled" and not kernel.available():
            print(f"iteration_floor.py: {col['label']} ran the compiled search; install numba (glaam[fast])",
                  file=sys.stderr)
            return 2
        rate = col.get("verify_frames", 0) / max(col["frames"], 1)  # confirmations per frame
        mine, theirs, dispatch = time_column(model, active, col["backend"], frame, p, args.repeat, search, rate)
        calls.append((col["label"], mine, iterations))
        library.append((col["label"], theirs, iterations))
        if dispatch is not None:
            bare.append((col["label"], *dispatch))
    table("The tracker's calls (per iteration: positions, sample_at, residual, step; compiled: the "
          "evaluation; per frame: window, upload, the confirmations at the column's rate)", calls, columns)
    table("The library calls inside them (per iteration: positions, sampling, matrix product, or the bare "
          "kernel evaluation; per frame: the rest)", library, columns)
    if bare:
        print("The gl sampling without its samples (sample.comp with DISPATCH_ONLY: the positions' write, "
              "the same dispatch, the read), both timed in alternating blocks")
        print("| column | sample_at (µs) | without the samples (µs) |")
        print("|---|---:|---:|")
        for label, sampling, dispatch in bare:
            print(f"| {label} | {sampling:.1f} | {dispatch:.1f} |")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
