"""One tracked frame's path taken apart: ``Tracker.process`` and what it spends outside the search.

Usage: ``.venv/bin/python benchmarks/frame_path.py BENCH_DIR [--frame F] [--repeat N]``

``BENCH_DIR`` is what ``glaam bench --out BENCH_DIR`` wrote (its person models
and its synthetic sequence).  Per column (RGB and gray, gl and cpu, the
search ``glaam bench`` runs: ``GLAAM_KERNEL``), a tracker follows the sequence
up to frame ``F`` as Table 1's does; then ``Tracker.process`` of frame ``F`` is
timed ``N`` times, warm, each time from the same tracker state, and inside it
the working windows (``Tracker.window``: the face's extent, crop, shrink,
RGB's swap), the searches (``FixedUpdateSearch.fit``) and the rest of each
fit (the upload, the texture structure, the change of pixels) as the calls
happen, and the frame's own work outside its fits (shot-cut check,
plausibility, the person range, the verification's bookkeeping, the
result with its landmarks).  Means in µs per frame.  The frame's detector
confirmation (every ``verify_interval`` frames, not on this one) is not in
it.  Three more parts are taken out of the windows, the searches and the rest
of the fits: the windows' block mean (:func:`glaam.warp.window.shrink`), the
searches' evaluations (positions, sampling, residual: the search's own clocks,
``FrameResult.ms_warp + ms_delta_p``) and the windows' upload (the backend's
``set_frame``).

``--loop``: the same parts in Table 1's own loop instead, cold as it finds them:
each column tracks the whole sequence as ``glaam bench`` does
(:func:`glaam.tracking.video.track_video`, its frames decoded before the
timings, :func:`~glaam.bench.table1.decode_batch` at a time, its detector),
with the detector's confirmations of the kept track apart; means
over the frames after Table 1's warm-up, the fastest of ``--runs`` tracks.
Set beside ``benchmarks/iteration_floor.py``'s warm figures, what each part
costs more in the loop than warm is the caches the frames between leave cold.
Exit status 2 with one line on a folder without those files.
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


import numpy as np  # noqa: E402

import glaam.warp.window  # noqa: E402
from glaam.activemodel import load_active_model  # noqa: E402
from glaam.bench.table1 import WARMUP, decode_batch, guarded_detector  # noqa: E402
from glaam.candide import load_default_model  # noqa: E402
from glaam.detect.detectors import truth_start_detector  # noqa: E402
from glaam.errors import GlaamError  # noqa: E402
from glaam.io.video import open_video  # noqa: E402
from glaam.synth.sequence import load_sequence  # noqa: E402
from glaam.tracking.tracker import Tracker  # noqa: E402
from glaam.tracking.video import track_video  # noqa: E402
from glaam.warp import NormalisedLayout, make_backend  # noqa: E402

PARTS = ("window", "of which block mean", "search", "of which evaluations", "rest of the fits",
         "of which upload", "confirmations", "outside the fits")


class Spent:
    """Seconds spent in the tracker's calls that :data:`PARTS` names, as they happen."""

    NAMES = ("fit", "window", "shrink", "search", "upload", "confirm")

    def __init__(self, tracker: Tracker):
        self.seconds = dict.fromkeys(self.NAMES, 0.0)
        tracker._fit = self._timed("fit", tracker._fit)
        tracker.window = self._timed("window", tracker.window)
        tracker.search.fit = self._timed("search", tracker.search.fit)
        tracker.backend.set_frame = self._timed("upload", tracker.backend.set_frame)
        tracker._confirm = self._timed("confirm", tracker._confirm)
        # working_window's own call of the block mean (the module's name is looked up per call)
        self._shrink = glaam.warp.window.shrink
        glaam.warp.window.shrink = self._timed("shrink", self._shrink)

    def _timed(self, name, fn):
        def call(*args):
            t0 = time.perf_counter()
            out = fn(*args)
            self.seconds[name] += time.perf_counter() - t0
            return out
        return call

    def reset(self) -> None:
        self.seconds = dict.fromkeys(self.NAMES, 0.0)

    def close(self) -> None:
        glaam.warp.window.shrink = self._shrink

    def parts(self, frames: int, frame_us: float, evaluations_ms: float) -> dict:
        """µs per frame of each of :data:`PARTS` over ``frames`` frames whose mean time is ``frame_us``;
        ``evaluations_ms`` the searches' clocks over them."""
        us = {k: v / frames * 1e6 for k, v in self.seconds.items()}
        return {"frame": frame_us, "window": us["window"], "of which block mean": us["shrink"],
                "search": us["search"], "of which evaluations": evaluations_ms / frames * 1e3,
                "rest of the fits": us["fit"] - us["window"] - us["search"], "of which upload": us["upload"],
                "confirmations": us["confirm"], "outside the fits": frame_us - us["fit"] - us["confirm"]}


def time_frame(model, active, backend_name: str, frames, start, index: int, repeat: int) -> dict:
    """Mean µs per ``process`` of frame ``index`` and of its parts (:data:`PARTS`), and its iterations."""
    backend = make_backend(backend_name, NormalisedLayout(model))
    spent = None
    try:
        tracker = Tracker(model, active, backend, detector=truth_start_detector(start, lambda f: []))
        prepare = tracker.preparer()
        prepared = [prepare(f) for f in frames[: index + 1]]
        for i in range(index):
            tracker.process(prepared[i], i, i / 25.0)
        state = {k: copy.copy(v) for k, v in vars(tracker).items() if k.startswith("_") or k == "params"}
        state["_thumb"] = tracker._thumb  # the preparer's change holds for this very thumbnail
        spent = Spent(tracker)
        total, evaluations = 0.0, 0.0
        for k in range(repeat + 50):
            if k == 50:  # warm-up done
                spent.reset()
                total, evaluations = 0.0, 0.0
            vars(tracker).update(state)
            t0 = time.perf_counter()
            result = tracker.process(prepared[index], index, index / 25.0)
            total += time.perf_counter() - t0
            evaluations += result.ms_warp + result.ms_delta_p
        return {**spent.parts(repeat, total / repeat * 1e6, evaluations), "iterations": result.iterations}
    finally:
        if spent is not None:
            spent.close()
        backend.close()


def time_loop(model, active, backend_name: str, sequence, runs: int) -> dict:
    """:data:`PARTS` in µs per frame as Table 1's loop meets them (``--loop``), and the iterations per
    frame: the fastest of ``runs`` tracks of ``sequence``, frames from Table 1's warm-up on."""
    best = None
    for _ in range(runs):
        backend = make_backend(backend_name, NormalisedLayout(model))
        spent = None
        try:
            detector = truth_start_detector(sequence.params[0], guarded_detector(model, required=False))
            tracker = Tracker(model, active, backend, detector=detector, shape_levels=active.shape_levels)
            spent = Spent(tracker)
            timed = []

            def measured(_frame, result, spent=spent, timed=timed):
                if result.index == WARMUP - 1:  # the next frame is the first Table 1 averages
                    spent.reset()
                elif result.index >= WARMUP:
                    timed.append(result)

            with open_video(sequence.video_path) as video:
                batch = decode_batch(video.frame_size, active.mode)
            track_video(tracker, sequence.video_path, decode_batch=batch, on_frame=measured)
            frame_us = float(np.mean([r.ms_frame for r in timed])) * 1e3
            parts = spent.parts(len(timed), frame_us, sum(r.ms_warp + r.ms_delta_p for r in timed))
            parts["iterations"] = float(np.mean([r.iterations for r in timed]))
        finally:
            if spent is not None:
                spent.close()
            backend.close()
        if best is None or parts["frame"] < best["frame"]:
            best = parts
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench_dir", type=Path, help="a `glaam bench --out` folder")
    ap.add_argument("--frame", type=int, default=100, help="frame of the sequence (default 100)")
    ap.add_argument("--repeat", type=int, default=2000, help="calls timed (default 2000)")
    ap.add_argument("--loop", action="store_true", help="the parts in Table 1's loop over the whole sequence")
    ap.add_argument("--runs", type=int, default=3, help="--loop: tracks per column, the fastest kept (default 3)")
    args = ap.parse_args(argv)
    try:
        if args.runs < 1:
            raise GlaamError("--runs must be >= 1")
        sequence = load_sequence(args.bench_dir / "sequence")
        if not 1 <= args.frame < len(sequence.params):
            raise GlaamError(f"--frame must be in 1..{len(sequence.params) - 1}")
        frames = [] if args.loop else list(islice(sequence.read_frames(rgb=False), args.frame + 1))  # BGR
        model = load_default_model()
        actives = {m: load_active_model(args.bench_dir / "models" / f"person-{m}.npz") for m in ("rgb", "gray")}
    except (OSError, ValueError, KeyError, GlaamError) as exc:
        print(f"frame_path.py: {exc}", file=sys.stderr)
        return 2
    if args.loop:
        print(f"{args.bench_dir}: Table 1's loop over the sequence, mean µs per frame over frames {WARMUP}.., "
              f"the fastest of {args.runs} tracks per column")
    else:
        print(f"{args.bench_dir}: frame {args.frame}, mean µs per call over {args.repeat} calls, warm, "
              "from the same tracker state each time")
    print()
    print("| column | iterations | Tracker.process | " + " | ".join(PARTS) + " |")
    print("|---|" + "---:|" * (len(PARTS) + 2))
    for mode in ("rgb", "gray"):
        for backend in ("gl", "cpu"):
            if args.loop:
                t = time_loop(model, actives[mode], backend, sequence, args.runs)
            else:
                t = time_frame(model, actives[mode], backend, frames, sequence.params[0], args.frame, args.repeat)
            print(f"| {mode} {backend} | {t['iterations']:.2f} | {t['frame']:.1f} | "
                  + " | ".join(f"{t[k]:.1f}" for k in PARTS) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
