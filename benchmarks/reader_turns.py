"""The tracker's time a frame with the reader thread decoding beside it, and with the frames decoded in turn.

    python benchmarks/reader_turns.py VIDEO MODEL.npz [--runs N] [--kernel numpy|compiled]

Tracks ``VIDEO`` with the person model ``MODEL.npz`` (for example a
``command_times.py`` folder's ``CLIP/model.npz``) through
:func:`glaam.tracking.video.track_video` on the CPU backend, ``N`` times each
way, alternating: ``read_ahead=True`` (the reader thread decodes the next
frames while the tracker works, as ``glaam track`` runs; a gray model's windows
convert their crops), the same with the reader converting each whole frame to
gray instead (``Tracker.preparer(convert=True)``, as Table 1 prepares its
frames), and ``read_ahead=False`` (each frame decoded, then tracked).  Prints, per run, the
tracker's median and mean milliseconds a frame (``Tracker.process``, decode
excluded) and the loop's wall seconds.  The two give the same tracks; what
differs is where the time goes: a NumPy search makes a couple of dozen library
calls an iteration, each of which lets the reader thread take the
interpreter's lock, and the tracker then waits for it to hand the lock back.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from glaam.activemodel import load_active_model
    from glaam.candide.locate import load_default_model
    from glaam.tracking.search import SearchSettings
    from glaam.tracking.tracker import Tracker, TrackerSettings
    from glaam.tracking.video import track_video
    from glaam.warp import make_backend
    from glaam.warp.layout import NormalisedLayout

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("video")
    p.add_argument("model")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--kernel", choices=("numpy", "compiled"), default="numpy")
    args = p.parse_args(argv)
    candide = load_default_model()
    active = load_active_model(args.model)
    warp = make_backend("cpu", NormalisedLayout(candide))
    settings = TrackerSettings(search=SearchSettings(kernel=args.kernel))
    class ReaderConverts(Tracker):
        """The tracker whose reader thread converts each whole frame to gray."""

        def preparer(self, convert: bool = True):
            return super().preparer(convert=True)

    ways = {"beside (reader thread)": (Tracker, True), "beside, the reader converting": (ReaderConverts, True),
            "in turn": (Tracker, False)}
    print("| run | decoding | median ms/frame | mean ms/frame | wall s |\n|---:|---|---:|---:|---:|")
    for run in range(1, args.runs + 1):
        for name, (kind, read_ahead) in ways.items():
            tracker = kind(candide, active, warp, settings=settings)
            t0 = time.perf_counter()
            result = track_video(tracker, args.video, read_ahead=read_ahead)
            wall = time.perf_counter() - t0
            ms = result.ms_frame
            print(f"| {run} | {name} | {np.median(ms):.2f} | {ms.mean():.2f} | {wall:.2f} |", flush=True)
    warp.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
