"""Side-by-side table of ``glaam eval --clips`` runs, with each command's time against the clip's length.

    python benchmarks/eval_table.py NAME=OUT/eval.json [NAME=OUT/eval.json ...] [--data DIR]

For each clip: lip r, brow r, median error and frames above 0.10 IOD of
every run, the tracker's median milliseconds per frame (``timing.json``),
and the ``glaam track`` command's time over the clip's duration
(frame count / frame rate, from the video itself): wall and CPU seconds from
``times.json`` beside eval.json where ``benchmarks/command_times.py`` wrote
one, else the wall time eval.json records (``track_seconds``: the whole
subprocess, adaptation included); then the sums over all clips and the
count of clips meeting each target.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: (summary key, bound, "min" | "max", clip-name prefix it applies to ("" for all)).
TARGETS = (("lip_r", 0.85, "min", ""), ("median_error", 0.03, "max", ""), ("frac_above_0.10", 0.01, "max", ""),
           ("brow_r", 0.6, "min", "expressive_"))


def durations(data: Path) -> dict[str, float]:
    from glaam.eval.clips import discover_clips
    from glaam.io.video import open_video

    out = {}
    for name, video, _ in discover_clips(data):
        with open_video(video) as v:
            out[name] = (v.n_frames or 0) / v.fps
    return out


def track_ms(summary: dict) -> str:
    """The tracker's median ms per frame (search and detection, decoding not counted) from the
    track's ``timing.json``."""
    path = Path(summary.get("track", "")) / "timing.json"
    if not path.is_file():
        return "—"
    return f"{json.loads(path.read_text())['median']['ms_per_frame']:.2f}"


def fmt(v, kind):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return {"r": f"{v:.2f}", "err": f"{v:.4f}", "pct": f"{100 * v:.1f}%", "x": f"{v:.2f}x"}[kind]


def main(argv=None) -> int:
    from glaam.eval.clips import DEFAULT_DATA

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="NAME=EVAL.json")
    p.add_argument("--data", default=str(DEFAULT_DATA))
    args = p.parse_args(argv)
    runs, cpu = [], {}
    for spec in args.runs:
        name, _, path = spec.partition("=")
        clips = json.loads(Path(path).read_text())["clips"]
        times = Path(path).parent / "times.json"
        if times.is_file():
            for c, t in json.loads(times.read_text())["clips"].items():
                if c in clips:
                    clips[c]["track_seconds"] = t["wall_s"]
                    cpu[(name, c)] = t["cpu_s"]
        runs.append((name, clips))
    dur = durations(Path(args.data))
    clips = [c for c in dur if any(c in r for _, r in runs)]
    head = "| clip | s |" + "".join(f" {n} lip r | {n} brow r | {n} median | {n} >0.10 | {n} ms/frame | {n} time |"
                                    for n, _ in runs)
    print(head)
    print("|---|---:|" + "---:|" * (6 * len(runs)))
    for c in clips:
        cells = []
        for n, r in runs:
            s = r.get(c, {})
            t = s.get("track_seconds")
            took = fmt(t / dur[c] if t else None, "x")
            if (n, c) in cpu:
                took += f" ({fmt(cpu[(n, c)] / dur[c], 'x')} CPU)"
            cells += [fmt(s.get("lip_r"), "r"), fmt(s.get("brow_r"), "r"), fmt(s.get("median_error"), "err"),
                      fmt(s.get("frac_above_0.10"), "pct"), track_ms(s), took]
        print(f"| {c} | {dur[c]:.1f} | " + " | ".join(cells) + " |")
    total = sum(dur[c] for c in clips)
    cells = []
    for n, r in runs:
        t = sum(r[c]["track_seconds"] or 0.0 for c in clips if c in r)
        took = f"{t:.0f} s = {t / total:.2f}x"
        if any(k[0] == n for k in cpu):
            u = sum(cpu.get((n, c), 0.0) for c in clips)
            took += f" ({u:.0f} s = {u / total:.2f}x CPU)"
        cells += ["", "", "", "", "", took]
    print(f"| **sum** | {total:.0f} | " + " | ".join(cells) + " |")
    print()
    for n, r in runs:
        met = []
        for key, bound, sense, prefix in TARGETS:
            concerned = [c for c in clips if c.startswith(prefix) and c in r]
            ok = [c for c in concerned if r[c].get(key) is not None
                  and (r[c][key] >= bound if sense == "min" else r[c][key] <= bound)]
            met.append(f"{key} {'>=' if sense == 'min' else '<='} {bound}: {len(ok)}/{len(concerned)}")
        print(f"- {n}: " + "; ".join(met))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
