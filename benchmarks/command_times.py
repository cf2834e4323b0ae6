"""Run ``glaam track CLIP --adapt`` on every shared clip and record each command's wall and CPU time.

    python benchmarks/command_times.py --out DIR [--clip NAME]... [--tree NAME=CHECKOUT]... [-- TRACK ARGS...]

Writes the tracks as ``glaam eval --clips`` would (``DIR/<clip>``, so
``glaam eval --clips --reuse --out DIR`` then scores them without tracking
again) and ``DIR/times.json``: per clip the command's wall seconds, its CPU
seconds (user + system of the process and its children, from
``os.wait4``), the clip's duration, and the host's one-minute load average
when it started.  On a shared host the wall time grows with the other jobs;
the CPU time much less, so both are kept.

``--tree NAME=CHECKOUT`` (twice or more) compares source trees, e.g. a
``git worktree`` of an older commit against this one: each clip's command
runs once in each checkout (its folder the working directory, so ``python -m
glaam`` imports that checkout's package), the order alternating from clip to
clip so that a host whose speed drifts favours neither; each tree's tracks
and ``times.json`` go to ``DIR/NAME``.  Each checkout's package (without ``--tree``, this
repository's) is byte-compiled first.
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


def run_clip(name: str, video: Path, out: Path, extra: list[str], duration: float, cwd=None) -> dict:
    """One ``glaam track`` command on ``video`` into ``out/<name>``: its times and status."""
    cmd = [sys.executable, "-m", "glaam", "track", str(video), "--adapt", "--out", str(out / name), *extra]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=cwd)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    cpu = usage.ru_utime + usage.ru_stime
    return {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "duration_s": round(duration, 3),
            "load_1min": round(load, 2), "status": os.waitstatus_to_exitcode(status),
            "adapt": next((line for line in err.splitlines() if "person-specific" in line
                           or "warning" in line), "")}


def write_times(out: Path, extra: list[str], times: dict) -> None:
    """``out/times.json`` and the sums on standard output."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "times.json").write_text(json.dumps({"command": ["glaam", "track", "CLIP", "--adapt", *extra],
                                                "clips": times}, indent=2) + "\n")
    wall = sum(t["wall_s"] for t in times.values())
    cpu = sum(t["cpu_s"] for t in times.values())
    dur = sum(t["duration_s"] for t in times.values())
    print(f"{out}: summed over {len(times)} clips: {dur:.1f} s of video, {wall:.1f} s wall ({wall / dur:.3f}x), "
          f"{cpu:.1f} s CPU ({cpu / dur:.3f}x)")


def main(argv=None) -> int:
    from glaam.eval.clips import DEFAULT_DATA, discover_clips
    from glaam.io.video import open_video

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--clip", action="append")
    p.add_argument("--tree", action="append", default=[], metavar="NAME=CHECKOUT",
                   help="compare source trees clip by clip (twice or more)")
    p.add_argument("track_args", nargs=argparse.REMAINDER)
    args = p.parse_args(argv)
    extra = [a for a in args.track_args if a != "--"]
    out = Path(args.out)
    trees = {}
    for spec in args.tree:
        name, sep, folder = spec.partition("=")
        if not sep or not (Path(folder) / "glaam" / "__init__.py").is_file():
            p.error(f"--tree takes NAME=CHECKOUT, a folder holding the glaam package; got {spec!r}")
        trees[name] = Path(folder).resolve()
    if len(trees) == 1:
        p.error("--tree compares two checkouts or more")
    for folder in trees.values() or [REPO]:
        # a checkout without .pyc files, or with sources changed since (a fresh worktree, an edit,
        # $PYTHONDONTWRITEBYTECODE), compiles those modules in every command again, 0.2-0.4 s in
        # all: byte-compiled first, as `make venv` does
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(folder / "glaam")], check=True)
    runs = trees or {"": None}  # no trees: the package this interpreter imports, into DIR itself
    times = {tree: {} for tree in runs}
    clips = [c for c in discover_clips(Path(args.data))
             if not args.clip or any(fnmatch.fnmatchcase(c[0], g) for g in args.clip)]
    for i, (name, video, _) in enumerate(clips):
        with open_video(video) as v:
            duration = (v.n_frames or 0) / v.fps
        order = list(runs) if i % 2 == 0 else list(runs)[::-1]
        for tree in order:
            t = times[tree][name] = run_clip(name, video.resolve(), (out / tree).resolve(), extra, duration,
                                             cwd=runs[tree])
            print(f"{name}{' ' + tree if tree else ''}: {t['wall_s']:.1f} s wall ({t['wall_s'] / duration:.2f}x), "
                  f"{t['cpu_s']:.1f} s CPU ({t['cpu_s'] / duration:.2f}x), load {t['load_1min']:.1f}",
                  file=sys.stderr, flush=True)
    for tree in runs:
        write_times(out / tree, extra, times[tree])
    return 1 if any(t["status"] for per_tree in times.values() for t in per_tree.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
