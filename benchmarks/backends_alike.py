"""Track each clip of a scored folder on both backends with its own person model, and compare the tracks.

    python benchmarks/backends_alike.py DIR --out OUT [--clip NAME]... [--kernel compiled|numpy]

``DIR`` is what ``glaam eval --clips --out DIR`` (or ``benchmarks/command_times.py``)
wrote: per clip a folder with the track's ``model.npz`` (the person model the
command learned) and ``timing.json`` (the video).  Each clip is tracked again
with that model, ``glaam track VIDEO --model MODEL --backend cpu`` and ``--backend
gl``, into ``OUT/<clip>-<backend>``, with the search ``--kernel`` names
(``GLAAM_KERNEL``; default compiled, whose sampling the GL shader reproduces:
``glaam/shaders/frame_sample.glsl``).  Prints per clip whether the two
``params.csv`` are the same bytes, else the first frame where they part, the frames
whose iteration counts differ and the largest difference of an action unit.  Exit status 1 when a command failed, 2
for a folder without tracks.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import json
import os
import subprocess
import sys
from pathlib import Path

BACKENDS = ("cpu", "gl")


def track(video: str, model: Path, backend: str, out: Path, kernel: str) -> int:
    env = {**os.environ, "GLAAM_KERNEL": kernel, "LP_NUM_THREADS": "0"}
    cmd = [sys.executable, "-m", "glaam", "track", video, "--model", str(model), "--backend", backend,
           "--out", str(out)]
    return subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env).returncode


def parting(a: Path, b: Path) -> tuple[int | None, int, float]:
    """Where two ``params.csv`` part: the first frame that differs (None: the same bytes), the
    frames whose iteration counts differ, and the largest difference of an action unit."""
    if a.read_bytes() == b.read_bytes():
        return None, 0, 0.0
    rows = [list(csv.DictReader(f.open())) for f in (a, b)]
    first = next((i for i, (x, y) in enumerate(zip(*rows)) if x != y), min(map(len, rows)))
    steps = sum(x["iterations"] != y["iterations"] for x, y in zip(*rows))
    units = [k for k in rows[0][0] if k.startswith("au_")] if rows[0] else []
    worst = max((abs(float(x[k] or "nan") - float(y[k] or "nan")) for x, y in zip(*rows) for k in units
                 if x[k] and y[k]), default=0.0)
    return first, steps, worst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tracks", type=Path, help="a `glaam eval --clips --out` folder")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--clip", action="append", help="only clips matching this pattern (repeatable)")
    p.add_argument("--kernel", choices=("compiled", "numpy"), default="compiled")
    args = p.parse_args(argv)
    clips = sorted(d for d in args.tracks.iterdir() if (d / "model.npz").is_file() and (d / "timing.json").is_file()) \
        if args.tracks.is_dir() else []
    clips = [d for d in clips if not args.clip or any(fnmatch.fnmatchcase(d.name, g) for g in args.clip)]
    if not clips:
        print(f"backends_alike.py: no clip folders with model.npz and timing.json in {args.tracks}", file=sys.stderr)
        return 2
    failed = same = 0
    print(f"| clip | frames | {' / '.join(BACKENDS)} |")
    print("|---|---:|---|")
    for d in clips:
        video = json.loads((d / "timing.json").read_text())["video"]
        outs = {b: args.out / f"{d.name}-{b}" for b in BACKENDS}
        codes = [track(video, d / "model.npz", b, outs[b], args.kernel) for b in BACKENDS]
        if any(codes):
            failed += 1
            print(f"| {d.name} | — | failed (exit {codes}) |")
            continue
        first, steps, worst = parting(*(outs[b] / "params.csv" for b in BACKENDS))
        frames = sum(1 for _ in (outs["cpu"] / "params.csv").open()) - 1
        same += first is None
        verdict = ("the same bytes" if first is None else
                   f"part at frame {first}; iterations differ on {steps} frames, action units by up to {worst:.3f}")
        print(f"| {d.name} | {frames} | {verdict} |", flush=True)
    print(f"\n{same} of {len(clips)} clips the same bytes on both backends (search: {args.kernel})")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
