"""The compiled and the NumPy search over many synthetic tracks: the same accuracy, different chains.

Usage: ``.venv/bin/python benchmarks/kernel_seeds.py OUT [--seeds 0,2-36] [--searches numpy,compiled,numpy-f64]``

As ``tests/test_tracker.py::test_tracking_a_synthetic_sequence``: a gray
person model trained on the 90-frame astronaut sequence of seed 1, then
``glaam track --backend cpu`` on the 90-frame sequence of each seed, once
per search, scored against the truth (``glaam.eval.synthetic``).  Searches:
``numpy`` (the reference, ``GLAAM_KERNEL=numpy``), ``compiled`` (the
kernel), ``numpy-f64`` (the reference with its sample positions' product
in float64 before the float32 positions: a change of float order alone).
Prints each track's worst action-unit RMSE and median vertex error, then per
search the means, the tracks above the test's 0.05, and each search's
paired difference from ``numpy`` with its standard error.  Sequences and
the model are kept in ``OUT`` and reused.  Exit status 2 with one line on
a bad argument.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402

SEARCHES = ("numpy", "compiled", "numpy-f64")


def seeds_list(text: str) -> list[int]:
    """``"0,2-4"`` -> ``[0, 2, 3, 4]``."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


@contextlib.contextmanager
def float64_positions():
    """The reference's sample positions with their product in float64, rounded to float32 once."""
    from glaam.candide import projector

    rows = projector.Projector.rows

    def rows64(self, p):
        if self.dtype != np.float32:
            return rows(self, p)
        C = getattr(self, "_C64", None)
        if C is None:
            C = self._C64 = self._C.astype(np.float64)
        rx, ry, rz, tx, ty, s = p[:6].tolist()
        r = projector.rotation_entries(rx, ry, rz)
        M = np.array([[s * r[0], s * r[1], s * r[2], tx], [-s * r[3], -s * r[4], -s * r[5], ty]])
        return (np.multiply.outer(M, np.r_[1.0, p[6:]]).reshape(2, -1) @ C).astype(np.float32)

    projector.Projector.rows = rows64
    try:
        yield
    finally:
        projector.Projector.rows = rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seeds", default="0,2-36", help="tracked sequences' seeds (1 trains; default 0,2-36)")
    ap.add_argument("--searches", default="numpy,compiled,numpy-f64")
    args = ap.parse_args(argv)
    try:
        seeds = seeds_list(args.seeds)
        searches = args.searches.split(",")
    except ValueError:
        print(f"kernel_seeds.py: --seeds must be like 0,2-36, got {args.seeds!r}", file=sys.stderr)
        return 2
    if 1 in seeds or not set(searches) <= set(SEARCHES) or "numpy" not in searches:
        print(f"kernel_seeds.py: seeds other than 1 (it trains), searches among {', '.join(SEARCHES)} "
              "with numpy", file=sys.stderr)
        return 2
    from glaam.candide import load_default_model
    from glaam.cli import main as glaam
    from glaam.eval.synthetic import evaluate_synthetic
    from glaam.training.sequence import train_on_sequence

    args.out.mkdir(parents=True, exist_ok=True)
    quiet = contextlib.redirect_stdout(io.StringIO())
    for seed in [1, *seeds]:
        d = args.out / f"seq{seed}"
        if not (d / "video.avi").is_file():
            with quiet:
                assert glaam(["synth", "--out", str(d), "--frames", "90", "--seed", str(seed)]) == 0
    model = args.out / "model.npz"
    if not model.is_file():
        train_on_sequence(load_default_model(), args.out / "seq1", modes=("gray",), stride=1)["gray"].save(model)
    scores = {s: {} for s in searches}
    print("| seed | " + " | ".join(f"{s}: AU RMSE / px" for s in searches) + " |")
    print("|---:|" + "---:|" * len(searches))
    for seed in seeds:
        for search in searches:
            os.environ["GLAAM_KERNEL"] = "compiled" if search == "compiled" else "numpy"
            track = args.out / f"track-{search}-{seed}"
            with (float64_positions() if search == "numpy-f64" else contextlib.nullcontext()), quiet:
                assert glaam(["track", str(args.out / f"seq{seed}" / "video.avi"), "--model", str(model),
                              "--out", str(track), "--backend", "cpu"]) == 0
            acc = evaluate_synthetic(track, args.out / f"seq{seed}")
            scores[search][seed] = (max(acc["au_rmse"].values()), acc["median_vertex_error_px"], acc["lost"])
        print(f"| {seed} | " + " | ".join(f"{scores[s][seed][0]:.4f} / {scores[s][seed][1]:.3f}" for s in searches)
              + " |", flush=True)
    print()
    ref = np.array([scores["numpy"][s][:2] for s in seeds])
    for search in searches:
        a = np.array([scores[search][s][:2] for s in seeds])
        d = a - ref
        se = d.std(axis=0, ddof=1) / np.sqrt(len(seeds)) if len(seeds) > 1 else np.zeros(2)
        lost = sum(scores[search][s][2] for s in seeds)
        print(f"{search}: {len(seeds)} tracks, AU RMSE mean {a[:, 0].mean():.4f} (range {a[:, 0].min():.4f}-"
              f"{a[:, 0].max():.4f}, above 0.05 on {(a[:, 0] > 0.05).sum()}), median vertex error mean "
              f"{a[:, 1].mean():.3f} px, frames lost {lost}; against numpy: AU RMSE {d[:, 0].mean():+.4f} "
              f"+- {se[0]:.4f}, vertex error {d[:, 1].mean():+.4f} +- {se[1]:.4f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
