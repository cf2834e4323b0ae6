"""Where the time of ``glaam track`` goes, summed over the clips of a ``command_times.py`` folder.

    python benchmarks/time_phases.py DIR

For each clip folder ``DIR/<clip>`` (``benchmarks/command_times.py --out
DIR``): the person model's phases as the teacher recorded them in
``model.npz`` (``training["teacher"]["timings"]``: loading dlib's predictor,
labelling, the landmark fits, training), the tracker's time and the decoding
of the tracked frames (``timing.json``: frames x median ms per frame), and
the rest of the command's wall time (``times.json``): Python's start and
imports, opening the video, the GL context, the face finder's detector,
writing the outputs.  Prints one row per clip and the sums, in seconds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PHASES = ("load", "label", "fit", "train", "track", "decode", "rest")


def phases(clip_dir: Path, wall: float) -> dict[str, float]:
    """Seconds per phase of one command (see the module docstring)."""
    from glaam.activemodel import load_active_model

    out = dict.fromkeys(PHASES, 0.0)
    model = clip_dir / "model.npz"
    if model.is_file():
        for k, v in load_active_model(model).training.get("teacher", {}).get("timings", {}).items():
            if k in out:
                out[k] = float(v)
    timing = json.loads((clip_dir / "timing.json").read_text())
    out["track"] = timing["frames"] * timing["ms_per_frame"] / 1e3
    out["decode"] = timing["frames"] * timing.get("ms_decode", 0.0) / 1e3
    out["rest"] = wall - sum(out[k] for k in PHASES[:-1])
    return out


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    root = Path(args[0])
    times = json.loads((root / "times.json").read_text())["clips"]
    total = dict.fromkeys(PHASES, 0.0)
    wall = cpu = duration = 0.0
    print("| clip | s | " + " | ".join(PHASES) + " | wall | CPU |")
    print("|---|" + "---:|" * (len(PHASES) + 3))
    for name, t in times.items():
        p = phases(root / name, t["wall_s"])
        for k in PHASES:
            total[k] += p[k]
        wall, cpu, duration = wall + t["wall_s"], cpu + t["cpu_s"], duration + t["duration_s"]
        print(f"| {name} | {t['duration_s']:.1f} | " + " | ".join(f"{p[k]:.2f}" for k in PHASES)
              + f" | {t['wall_s']:.1f} | {t['cpu_s']:.1f} |")
    print(f"| **sum** | {duration:.0f} | " + " | ".join(f"{total[k]:.1f}" for k in PHASES)
          + f" | {wall:.0f} ({wall / duration:.2f}x) | {cpu:.0f} ({cpu / duration:.2f}x) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
