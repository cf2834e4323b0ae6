"""``glaam batch``: ``glaam track`` on many videos, on every core or on a Dask cluster.

    glaam batch INPUT... --out DIR [--jobs N] [--dask ADDRESS|local] [--force] [track options]

INPUT: videos, image folders, folders of videos, or glob patterns (quoted).
Writes ``DIR/<name>/`` per input, what ``glaam track`` writes, and
``DIR/summary.csv``.  Exit status: 0 when every input was tracked, 1 when
some failed (their rows say why), 2 for bad usage.
"""

from __future__ import annotations

import os
import sys

from glaam.commands.argtypes import positive_int
from glaam.commands.track import add_track_options, track_options


def add_parser(subparsers):
    p = subparsers.add_parser(
        "batch", help="track many videos in parallel (local cores or a Dask cluster)",
        description="Track every input (videos, image folders, folders of videos, glob patterns) into "
                    "OUT/<name>/ as `glaam track` does, in parallel; OUT/summary.csv has a row per input. "
                    "A rerun skips inputs whose outputs are complete.")
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument("--out", required=True, metavar="DIR", help="the batch folder")
    p.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                   help=f"worker processes (default: the core count, {os.cpu_count()} here)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the jobs on a Dask cluster: a scheduler address (tcp://host:8786), or 'local' "
                        "for a LocalCluster of --jobs workers (needs glaam[cluster])")
    p.add_argument("--force", action="store_true", help="redo inputs whose outputs are complete")
    add_track_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from glaam.pipeline.batch import run_batch

    rows = run_batch(args.inputs, args.out, track_options(args), jobs=args.jobs, dask=args.dask,
                     force=args.force, progress=True)
    failed = [r for r in rows if not r.ok]
    skipped = sum(r.status.startswith("skipped") for r in rows)
    for r in failed:
        print(f"glaam batch: {r.video}: {r.status}{': ' + r.message if r.message else ''}", file=sys.stderr)
    print(f"{args.out}: {len(rows)} inputs, {len(rows) - len(failed) - skipped} tracked, {skipped} already "
          f"complete, {len(failed)} failed; summary in {os.path.join(args.out, 'summary.csv')}")
    return 1 if failed else 0
