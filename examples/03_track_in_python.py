"""03: tracking from Python: synthesize a clip, train a person model, track it frame by frame.

    python examples/03_track_in_python.py [--frames 60] [--work DIR]

What ``glaam synth``, ``glaam train`` and ``glaam track`` do, through the
library: :func:`glaam.track` returns a :class:`glaam.tracking.video.TrackResult`
with every frame's parameters (frame pixels), the 113 projected vertices,
success, iterations, error and timings, as arrays.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

import glaam
from glaam.candide.locate import load_default_model
from glaam.detect.detectors import truth_start_detector
from glaam.synth import load_sequence
from glaam.synth.astronaut import synthesize_astronaut
from glaam.training.sequence import train_on_sequence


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
        result = glaam.track(truth.video_path, active, candide=model,
                             detector=truth_start_detector(truth.params[0]))
    tracked = result.success
    errors = np.linalg.norm(result.landmarks[tracked] - truth.landmarks[result.index[tracked]], axis=2)
    print(f"{tracked.sum()} of {result.n_frames} frames tracked on {result.info.backend}: median vertex "
          f"error {np.median(np.median(errors, axis=1)):.2f} px, {result.mean_iterations:.1f} iterations "
          "per frame")


if __name__ == "__main__":
    main()
