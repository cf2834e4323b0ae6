"""Run ``glaam track CLIP --adapt`` on every shared clip and record each command's wall and CPU time.

    python benchmarks/command_times.py --out DIR [--clip NAME]... [-- TRACK ARGS...]

Writes the tracks as ``glaam eval --clips`` would (``DIR/<clip>``, so
``glaam eval --clips --reuse --out DIR`` then scores them without tracking
again) and ``DIR/times.json``: per clip the command's wall seconds, its CPU
seconds (user + system of the process and its children, from
``os.wait4``), the clip's duration, and the host's one-minute load average
when it started.  On a shared host the wall time grows with the other jobs;
the CPU time much less, so both are kept.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main(argv=None) -> int:
    from glaam.eval.clips import DEFAULT_DATA, discover_clips
    from glaam.io.video import open_video

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--clip", action="append")
    p.add_argument("track_args", nargs=argparse.REMAINDER)
    args = p.parse_args(argv)
    extra = [a for a in args.track_args if a != "--"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    times = {}
    for name, video, _ in discover_clips(Path(args.data)):
        if args.clip and not any(fnmatch.fnmatchcase(name, g) for g in args.clip):
            continue
        with open_video(video) as v:
            duration = (v.n_frames or 0) / v.fps
        cmd = [sys.executable, "-m", "glaam", "track", str(video), "--adapt", "--out", str(out / name), *extra]
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        err = proc.stderr.read()
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        cpu = usage.ru_utime + usage.ru_stime
        times[name] = {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "duration_s": round(duration, 3),
                       "load_1min": round(load, 2), "status": os.waitstatus_to_exitcode(status),
                       "adapt": next((line for line in err.splitlines() if "person-specific" in line
                                      or "warning" in line), "")}
        print(f"{name}: {wall:.1f} s wall ({wall / duration:.2f}x), {cpu:.1f} s CPU ({cpu / duration:.2f}x), "
              f"load {load:.1f}", file=sys.stderr, flush=True)
    (out / "times.json").write_text(json.dumps({"command": ["glaam", "track", "CLIP", "--adapt", *extra],
                                                "clips": times}, indent=2) + "\n")
    wall = sum(t["wall_s"] for t in times.values())
    cpu = sum(t["cpu_s"] for t in times.values())
    dur = sum(t["duration_s"] for t in times.values())
    print(f"summed over {len(times)} clips: {dur:.1f} s of video, {wall:.1f} s wall ({wall / dur:.3f}x), "
          f"{cpu:.1f} s CPU ({cpu / dur:.3f}x)")
    return 1 if any(t["status"] for t in times.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
