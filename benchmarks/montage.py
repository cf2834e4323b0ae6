"""glaam on a montage with hard cuts, face-free stretches and two faces (:mod:`glaam.eval.montage`).

    python benchmarks/montage.py --model GENERIC.npz [--adapt] [--out DIR] [--backend cpu] [--detector dlib|haar]

Builds :func:`glaam.eval.montage.standard_segments` from ``../shared/data/video``
into ``DIR/montage.mp4`` (default a temporary folder), tracks it with
:func:`glaam.track` as ``glaam track`` would (``--adapt``: a person model
bootstrapped from the montage itself, as ``glaam track --adapt`` does), and
prints the score: false locks (landmarks off every face, or on a face-free
frame) over the frames with landmarks, missed face frames, the frames to
re-acquire a face after each cut, and the verification's share of the
tracking time.  ``--detector`` names the face finder's detector (default:
dlib when installed).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import glaam  # noqa: E402
from glaam.detect.finder import FaceFinder  # noqa: E402
from glaam.eval.montage import score, standard_segments, write_montage  # noqa: E402
from glaam.eval.reference import load_keypoints  # noqa: E402
from glaam.io.paths import shared_dir  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="the generic model")
    ap.add_argument("--adapt", action="store_true", help="bootstrap a person model from the montage first")
    ap.add_argument("--out", type=Path, help="folder for montage.mp4 and the track (default: temporary)")
    ap.add_argument("--backend", default="cpu")
    ap.add_argument("--detector", choices=("dlib", "haar"), help="the face finder's detector")
    args = ap.parse_args(argv)
    video_dir = shared_dir() / "data" / "video"
    if not video_dir.is_dir():
        print(f"{video_dir} missing", file=sys.stderr)
        return 2
    out = args.out or Path(tempfile.mkdtemp(prefix="glaam-montage-"))
    keypoints = load_keypoints(video_dir / "reference" / "keypoints.csv")
    truth = write_montage(standard_segments(video_dir), keypoints, out / "montage.mp4")
    finder = FaceFinder(args.detector) if args.detector else "default"
    result = glaam.track(out / "montage.mp4", model=args.model, adapt=args.adapt, backend=args.backend,
                         out=out / "track", finder=finder)
    s = score(truth, result.landmarks, keypoints)
    frames = result.frames[1:]  # the first frame warms up the detector and the caches
    track_ms = sum(r.ms_search for r in frames)
    s["verify_share_of_tracking"] = sum(r.ms_verify for r in frames) / max(track_ms, 1e-9)
    s["ms_per_frame"] = {k: float(np.mean([getattr(r, k) for r in frames])) for k in ("ms_search", "ms_detect", "ms_verify")}
    print(json.dumps(s, indent=1))
    print(f"false locks {s['false_locks']}/{s['with_landmarks']} ({s['false_lock_frac']:.2%}), "
          f"missed {s['missed']}/{s['face_frames']} ({s['missed_frac']:.2%}), "
          f"re-acquisition {s['reacquire']} frames, verification {s['verify_share_of_tracking']:.1%} "
          f"of the tracking time; track in {out / 'track'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
