"""What writing a tracked frame's outputs costs: ``TrackOutputs`` over synthetic frames.

    python benchmarks/outputs_write.py [--frames N] [--runs R] [--checkout DIR]

Poses CANDIDE-3 at ``N`` random parameter vectors (fixed seed; one frame in
fifty lost), writes them with :class:`glaam.outputs.files.TrackOutputs`
(``params.csv``, ``landmarks.csv``, ``track.fap`` and ``timing.json``, no
overlay) into a temporary folder, ``R`` times, and prints the fastest run's
time per frame, the close included.  ``--checkout DIR`` imports glaam from
another source tree (a ``git worktree`` of another commit) to compare two
versions of the writer on the same frames.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--checkout", type=Path, default=Path(__file__).resolve().parents[1])
    args = ap.parse_args(argv)
    sys.path.insert(0, str(args.checkout.resolve()))
    import numpy as np

    from glaam.candide import load_default_model
    from glaam.candide.pose import pose_points
    from glaam.outputs.files import TrackOutputs
    from glaam.tracking.result import FrameResult, TrackInfo

    model = load_default_model()
    k = model.n_action_units
    info = TrackInfo(video="clip.mp4", fps=25.0, frame_size=(640, 480), mode="gray", backend="cpu",
                     action_units=tuple(model.action_unit_keys))
    rng = np.random.default_rng(0)
    results = []
    for i in range(args.frames):
        p = np.concatenate([rng.normal(0, 0.1, 3), [320 + rng.normal(0, 5), 240 + rng.normal(0, 5), 150.0],
                            rng.normal(0, 0.3, k)])
        lost = i % 50 == 7
        results.append(FrameResult(i, i / 25, not lost, False, 4, 0.0123, None if lost else p,
                                   None if lost else pose_points(model.shape(p[6:]), p)[:, :2], confidence=0.875))
    best = float("inf")
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            with TrackOutputs(out, info, model) as outputs:
                for r in results:
                    outputs.write(None, r)
            best = min(best, time.perf_counter() - t0)
    print(f"{args.checkout}: {best / len(results) * 1e6:.1f} us a frame "
          f"({len(results)} frames, the fastest of {args.runs} runs, closing included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
