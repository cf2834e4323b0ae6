"""03: tracking from Python: synthesize a clip, train a person model, track it frame by frame.

    python examples/03_track_in_python.py [--frames 60] [--work DIR]

What ``glaam synth``, ``glaam train`` and ``glaam track`` do, through the
library: :class:`glaam.tracking.tracker.Tracker` takes OpenCV BGR frames and
returns a :class:`glaam.tracking.result.FrameResult` per frame (parameters in
frame pixels, the 113 projected vertices, iterations, error, timings).
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from glaam.detect.detectors import truth_start_detector
from glaam.synth.astronaut import synthesize_astronaut
from glaam.training.sequence import train_on_sequence
from glaam.candide.locate import load_default_model
from glaam.io.video import open_video
from glaam.synth import load_sequence
from glaam.tracking.tracker import Tracker
from glaam.warp import NormalisedLayout, make_backend


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--work", default=None, help="folder for the sequences (default: a temporary one)")
    args = ap.parse_args(argv)

    model = load_default_model()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        train_dir = synthesize_astronaut(work / "train", model, args.frames, seed=1)
        test_dir = synthesize_astronaut(work / "test", model, args.frames, seed=0)
        active = train_on_sequence(model, train_dir, modes=("gray",))["gray"]
        print(f"trained: {active.texture.n_components} eigentextures, U {active.update.shape}")

        truth = load_sequence(test_dir)
        backend = make_backend(None, NormalisedLayout(model))  # GL when it works, else the CPU
        tracker = Tracker(model, active, backend, detector=truth_start_detector(truth.params[0]),
                          shape_levels=active.shape_levels)
        errors, iterations = [], []
        with open_video(truth.video_path) as video:
            for index, timestamp, frame in video:
                r = tracker.process(frame, index, timestamp)
                iterations.append(r.iterations)
                if r.success:
                    errors.append(np.median(np.linalg.norm(r.landmarks - truth.landmarks[index], axis=1)))
        backend.close()
    print(f"{len(errors)} of {len(iterations)} frames tracked on {backend.name}: median vertex error "
          f"{np.median(errors):.2f} px, {np.mean(iterations):.1f} iterations per frame")


if __name__ == "__main__":
    main()
