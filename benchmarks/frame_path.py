"""One tracked frame's path taken apart: ``Tracker.process`` and what it spends outside the search.

Usage: ``.venv/bin/python benchmarks/frame_path.py BENCH_DIR [--frame F] [--repeat N]``

``BENCH_DIR`` is what ``glaam bench --out BENCH_DIR`` wrote (its person models
and its synthetic sequence).  Per column (RGB and gray, gl and cpu, the
search ``glaam bench`` runs: ``GLAAM_KERNEL``), a tracker follows the sequence
up to frame ``F`` as Table 1's does; then ``Tracker.process`` of frame ``F`` is
timed ``N`` times, warm, each time from the same tracker state, and inside it
the working windows (``Tracker.window``: the face's extent, crop, shrink,
RGB's swap), the searches (``FixedUpdateSearch.run``) and the rest of each
fit (the upload, the texture structure, the change of pixels) as the calls
happen, and the frame's own work outside its fits (shot-cut check,
plausibility, the person range, the verification's bookkeeping, the
result with its landmarks).  Means in µs per frame.  The frame's detector
confirmation (every ``verify_interval`` frames, not on this one) is not in
it.  Exit status 2 with one line on a folder without those files.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from itertools import islice
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "0")


from glaam.activemodel import load_active_model  # noqa: E402
from glaam.candide import load_default_model  # noqa: E402
from glaam.detect.detectors import truth_start_detector  # noqa: E402
from glaam.errors import GlaamError  # noqa: E402
from glaam.synth.sequence import load_sequence  # noqa: E402
from glaam.tracking.tracker import Tracker  # noqa: E402
from glaam.warp import NormalisedLayout, make_backend  # noqa: E402

PARTS = ("window", "search", "rest of the fits", "outside the fits")


def time_frame(model, active, backend_name: str, frames, start, index: int, repeat: int) -> dict:
    """Mean µs per ``process`` of frame ``index`` and of its parts (:data:`PARTS`), and its iterations."""
    backend = make_backend(backend_name, NormalisedLayout(model))
    try:
        tracker = Tracker(model, active, backend, detector=truth_start_detector(start, lambda f: []))
        prepare = tracker.preparer()
        prepared = [prepare(f) for f in frames[: index + 1]]
        for i in range(index):
            tracker.process(prepared[i], i, i / 25.0)
        state = {k: copy.copy(v) for k, v in vars(tracker).items() if k.startswith("_") or k == "params"}
        state["_thumb"] = tracker._thumb  # the preparer's change holds for this very thumbnail
        spent = dict.fromkeys(("fit", "window", "search"), 0.0)

        def timed(name, fn):
            def call(*args):
                t0 = time.perf_counter()
                out = fn(*args)
                spent[name] += time.perf_counter() - t0
                return out
            return call

        tracker._fit = timed("fit", tracker._fit)
        tracker.window = timed("window", tracker.window)
        tracker.search.run = timed("search", tracker.search.run)
        total, iterations = 0.0, 0
        for k in range(repeat + 50):
            if k == 50:  # warm-up done
                spent, total = dict.fromkeys(spent, 0.0), 0.0
            vars(tracker).update(state)
            t0 = time.perf_counter()
            result = tracker.process(prepared[index], index, index / 25.0)
            total += time.perf_counter() - t0
            iterations = result.iterations
    finally:
        backend.close()
    us = {k: v / repeat * 1e6 for k, v in spent.items()}
    frame = total / repeat * 1e6
    return {"frame": frame, "window": us["window"], "search": us["search"],
            "rest of the fits": us["fit"] - us["window"] - us["search"], "outside the fits": frame - us["fit"],
            "iterations": iterations}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench_dir", type=Path, help="a `glaam bench --out` folder")
    ap.add_argument("--frame", type=int, default=100, help="frame of the sequence (default 100)")
    ap.add_argument("--repeat", type=int, default=2000, help="calls timed (default 2000)")
    args = ap.parse_args(argv)
    try:
        sequence = load_sequence(args.bench_dir / "sequence")
        if not 1 <= args.frame < len(sequence.params):
            raise GlaamError(f"--frame must be in 1..{len(sequence.params) - 1}")
        frames = list(islice(sequence.read_frames(rgb=False), args.frame + 1))  # BGR, as the tracker's
        model = load_default_model()
        actives = {m: load_active_model(args.bench_dir / "models" / f"person-{m}.npz") for m in ("rgb", "gray")}
    except (OSError, ValueError, KeyError, GlaamError) as exc:
        print(f"frame_path.py: {exc}", file=sys.stderr)
        return 2
    print(f"{args.bench_dir}: frame {args.frame}, mean µs per call over {args.repeat} calls, warm, "
          "from the same tracker state each time")
    print()
    print("| column | iterations | Tracker.process | " + " | ".join(PARTS) + " |")
    print("|---|" + "---:|" * (len(PARTS) + 2))
    for mode in ("rgb", "gray"):
        for backend in ("gl", "cpu"):
            t = time_frame(model, actives[mode], backend, frames, sequence.params[0], args.frame, args.repeat)
            print(f"| {mode} {backend} | {t['iterations']} | {t['frame']:.1f} | "
                  + " | ".join(f"{t[k]:.1f}" for k in PARTS) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
