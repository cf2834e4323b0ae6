"""The detector's confirmations of kept tracks as a share of the tracking time, per clip.

    python benchmarks/verify_cost.py --model GENERIC.npz [--adapt] [CLIP ...]

Tracks each clip (default: the shared GRID clips, ``../shared/data/video/grid/*.mpg``)
with :func:`glaam.track` as ``glaam track CLIP --no-adapt --model GENERIC.npz`` does
(``--adapt``: with a person model bootstrapped from the clip, as ``glaam track``
does by default) and prints, per clip, the confirmations made, their mean time
and their share of the tracking time: the sum of ``ms_verify`` over the sum of
``ms_search`` (search, re-initialisations' searches, the checks' bookkeeping),
the first frame left out as in ``timing.json`` (it warms the detector and the
caches up).  Time it pinned (``taskset -c 1``, ``LP_NUM_THREADS=0``) and give
the load beside it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import glaam  # noqa: E402
from glaam.io.paths import shared_dir  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("clips", nargs="*", type=Path, help="videos (default: the shared GRID clips)")
    ap.add_argument("--model", required=True, help="the generic model")
    ap.add_argument("--adapt", action="store_true", help="bootstrap a person model from each clip first")
    ap.add_argument("--backend", default=None, help="warp backend (default: glaam track's)")
    args = ap.parse_args(argv)
    clips = args.clips or sorted((shared_dir() / "data" / "video" / "grid").glob("*.mpg"))
    if not clips:
        print("no clips: name some, or provide the shared data's GRID clips", file=sys.stderr)
        return 2
    shares = []
    for clip in clips:
        result = glaam.track(clip, model=args.model, adapt=args.adapt, backend=args.backend)
        frames = result.frames[1:]
        verify = np.array([r.ms_verify for r in frames])
        share = verify.sum() / max(sum(r.ms_search for r in frames), 1e-9)
        shares.append(share)
        checks = int((verify > 0).sum())
        print(f"{clip.name}: {len(frames) + 1} frames, {checks} confirmations"
              f" ({verify[verify > 0].mean() if checks else 0.0:.2f} ms each), {share:.1%} of the tracking time")
    print(f"share of the tracking time: median {np.median(shares):.1%}, max {max(shares):.1%} over {len(shares)} clips")
    return 0


if __name__ == "__main__":
    sys.exit(main())
