"""What decoding a frame costs the tracking that follows it: the same search, timed cold and warm.

    python benchmarks/decode_cache.py [VIDEO] [--mode gray|rgb] [--backend cpu|gl] [--frames N]

A decoder on the same core as the tracker (``glaam track`` on one core, its
reader thread taking turns with the tracker) leaves the caches full of its
own code and data for the frame after it; Table 1 decodes its frames before
the timings so that none of its frames pays it.  This script measures what
it costs: for every decoded frame it runs one fixed piece of tracking work
(the working window and the search of frame 0 of a synthetic sequence from
its true parameters: the same instructions and data every time, whatever
frame was decoded) right after ``read()`` (cold), then once more at once
(warm), and prints the medians and their difference.

Without VIDEO it decodes the synthetic sequence itself (``glaam synth``, 640x480);
the model is trained on that sequence as in ``glaam bench``.  Pin it to one
core (``taskset -c 1``) as the Table 1 run is.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", nargs="?", help="video to decode (default: the synthetic sequence)")
    ap.add_argument("--mode", choices=("gray", "rgb"), default="gray")
    ap.add_argument("--backend", choices=("cpu", "gl"), default="cpu")
    ap.add_argument("--frames", type=int, default=200, help="frames decoded (default 200)")
    args = ap.parse_args(argv)

    from glaam.candide import load_default_model
    from glaam.io.video import open_video
    from glaam.synth.astronaut import synthesize_astronaut
    from glaam.synth.sequence import load_sequence
    from glaam.tracking.tracker import Tracker
    from glaam.training.sequence import train_on_sequence
    from glaam.warp import NormalisedLayout, make_backend

    model = load_default_model()
    with tempfile.TemporaryDirectory() as tmp:
        seq_dir = synthesize_astronaut(Path(tmp) / "seq", model, n_frames=max(args.frames, 30))
        active = train_on_sequence(model, seq_dir, modes=(args.mode,))[args.mode]
        seq = load_sequence(seq_dir)
        with open_video(seq.video_path) as v:
            _, _, frame0 = next(iter(v))
        p0 = np.asarray(seq.params[0], float)
        shape_levels = np.asarray(active.shape_levels, float)
        backend = make_backend(args.backend, NormalisedLayout(model))
        tracker = Tracker(model, active, backend, detector=lambda frame: [], shape_levels=shape_levels)

        def work() -> float:  # what Tracker._fit does for one start, minus the bookkeeping
            t0 = time.perf_counter()
            window = tracker.window(frame0, p0)
            backend.set_frame(window.image)
            tracker.search.run(window.to_window(p0), shape_levels)
            return (time.perf_counter() - t0) * 1e3

        cold, warm = [], []
        source = args.video or seq.video_path
        with open_video(source) as v:
            for index, _, _frame in v:
                if index >= args.frames:
                    break
                c = work()
                w = work()
                if index >= 5:
                    cold.append(c)
                    warm.append(w)
        backend.close()
    cold, warm = np.array(cold), np.array(warm)
    name = args.video or "the synthetic sequence"
    print(f"{len(cold)} frames of {name} decoded; the same window + search ({args.mode}, {args.backend}) after each:")
    print(f"  right after decode: median {np.median(cold):.3f} ms, mean {cold.mean():.3f}")
    print(f"  again at once:      median {np.median(warm):.3f} ms, mean {warm.mean():.3f}")
    print(f"  cost of the decode to the work after it: {np.median(cold - warm):.3f} ms per frame (median)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
