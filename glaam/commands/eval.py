"""``glaam eval``: agreement of glaam tracks with the reference keypoints.

    glaam eval TRACK_DIR... [--reference CSV]... [--out DIR] [--check]
    glaam eval --clips [--model MODEL.npz] [--out DIR] [--clip NAME]... [--reuse] [--check]

The first form evaluates existing ``glaam track`` output folders
(``landmarks.csv``, optionally ``params.csv``).  Each needs a reference CSV:
one ``--reference`` for all folders, one per folder in order, or none, and
then ``<data>/reference/<folder name>.csv``.  The second runs
``python -m glaam track CLIP --out OUT/<clip>`` on every clip of the data
folder (default ``../shared/data/video``: ``*.mp4`` there and
``grid/*.mpg``; ``<clip>`` is the reference's name, ``grid_<stem>`` for the
GRID clips) in a subprocess, then evaluates them all.

Prints a markdown table (clip | frames | failed | median | p90 | >0.10 |
lip r | brow r | width r | corner r | upper lip r), with pooled rows, and
the acceptance criteria; with ``--out`` also writes ``eval.md`` and
``eval.json`` there.  The metric is defined in
:mod:`glaam.eval.reference`.  Acceptance is read per clip: every clip's
median <= 0.05 and frames above 0.10 <= 2%, every GRID clip's lip r >= 0.85
(pooled values are shown beside).  Exit status: 1 if a clip could not be
tracked or read (or, with ``--check``, if a criterion fails), else 0.
"""

from __future__ import annotations

import fnmatch
import json
import sys
from pathlib import Path

from glaam.errors import GlaamError


def add_parser(subparsers):
    p = subparsers.add_parser(
        "eval", help="compare glaam tracks with the reference keypoints (error / inter-ocular distance)",
        description="Evaluate glaam track outputs against MediaPipe reference keypoints: mean error of "
                    "the listed vertices over the inter-ocular distance after removing each keypoint's "
                    "mean offset, failures, and the inner-lip opening correlation.")
    p.add_argument("tracks", nargs="*", metavar="TRACK_DIR", help="glaam track output folders")
    p.add_argument("--reference", action="append", metavar="CSV",
                   help="reference CSV (once for all TRACK_DIRs, or once per TRACK_DIR)")
    p.add_argument("--keypoints", metavar="CSV", help="keypoint -> vertex map (default: keypoints.csv "
                   "beside each reference)")
    p.add_argument("--clips", action="store_true", help="track and evaluate every clip of the data folder")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="video data folder with reference/ (default: data/video of the shared data, "
                        "$GLAAM_SHARED or ../shared)")
    p.add_argument("--clip", action="append", metavar="NAME", help="with --clips: only these clips "
                   "(names or shell patterns, e.g. 'grid_*'; repeatable)")
    p.add_argument("--model", metavar="MODEL.npz", help="with --clips: passed to glaam track")
    p.add_argument("--track-args", default="", metavar="ARGS", help="with --clips: more glaam track "
                   "arguments, one string (e.g. '--backend cpu')")
    p.add_argument("--reuse", action="store_true", help="with --clips: keep an existing "
                   "OUT/<clip>/landmarks.csv instead of tracking again")
    p.add_argument("--out", metavar="DIR", help="write eval.md and eval.json here (with --clips also "
                   "the tracks; default glaam-out/eval)")
    p.add_argument("--check", action="store_true", help="exit 1 unless every acceptance criterion holds")
    p.set_defaults(func=run)


def _reference_for(dirs: list[Path], refs: list[str] | None, data: Path) -> list[Path]:
    if refs and len(refs) not in (1, len(dirs)):
        raise GlaamError(f"{len(refs)} --reference for {len(dirs)} TRACK_DIRs: give one, or one per folder")
    if refs:
        out = [Path(r) for r in (refs * len(dirs) if len(refs) == 1 else refs)]
    else:
        out = [data / "reference" / f"{d.resolve().name}.csv" for d in dirs]
    for d, r in zip(dirs, out):
        if not r.is_file():
            raise GlaamError(f"reference keypoints for {d} not found: {r}"
                             + ("" if refs else " (pass --reference CSV)"))
    return out


def run(args) -> int:
    from glaam.eval.clips import (
        DEFAULT_DATA,
        acceptance,
        acceptance_text,
        discover_clips,
        json_safe,
        table,
        track_clip,
    )
    from glaam.eval.reference import evaluate_files, metric_text, pooled_summary
    from glaam.io.atomic import atomic_write_text

    data = Path(args.data) if args.data else DEFAULT_DATA
    if args.clips == bool(args.tracks):
        raise GlaamError("give TRACK_DIR... or --clips (one of the two)")
    jobs, errors, seconds = [], {}, {}  # jobs: (name, track dir, reference)
    if args.clips:
        out = Path(args.out or "glaam-out/eval")
        clips = [c for c in discover_clips(data)
                 if not args.clip or any(fnmatch.fnmatchcase(c[0], pat) for pat in args.clip)]
        if not clips:
            raise GlaamError(f"no clip in {data} matches {', '.join(args.clip)}")
        missing = [str(ref) for _, _, ref in clips if not ref.is_file()]
        if missing:
            raise GlaamError(f"reference keypoints missing for {len(missing)} clip(s): {', '.join(missing)}")
        for name, video, ref in clips:
            if not (args.reuse and (out / name / "landmarks.csv").is_file()):
                status, seconds[name] = track_clip(video, out / name, args.model, args.track_args)
                if status != 0:
                    errors[name] = f"glaam track exited {status}"
                    continue
            jobs.append((name, out / name, ref))
    else:
        out = Path(args.out) if args.out else None
        dirs = [Path(t) for t in args.tracks]
        for d in dirs:
            if not d.is_dir():
                raise GlaamError(f"not a folder: {d}")
        names = [d.resolve().name for d in dirs]
        if len(set(names)) != len(names):
            names = [str(d) for d in dirs]
        jobs = list(zip(names, dirs, _reference_for(dirs, args.reference, data)))

    evals = {}
    for name, track_dir, ref in jobs:
        try:
            evals[name] = evaluate_files(track_dir, ref, args.keypoints, name)
        except GlaamError as exc:
            if not args.clips:
                raise
            errors[name] = str(exc)
    per_clip = {n: e.summary() for n, e in evals.items()}
    grid = {n for n, _, r in jobs if r.stem.startswith("grid")} | {n for n in errors if n.startswith("grid")}
    pooled = {}
    if len(evals) > 1:
        pooled["all"] = pooled_summary(list(evals.values()))
    grid_evals = [e for n, e in evals.items() if n in grid]
    if 1 < len(grid_evals) < len(evals):
        pooled["GRID"] = pooled_summary(grid_evals)
    rows = list(per_clip.items()) + [(f"**{k}** (pooled)", v) for k, v in pooled.items()]
    acc = acceptance(per_clip, pooled, errors, grid)

    text = table(rows, errors) + "\n\n" + acceptance_text(acc) + "\n"
    for name, e in evals.items():
        for w in e.warnings:
            print(f"glaam eval: warning: {name}: {w}", file=sys.stderr)
    print(text, end="")
    if out is not None:
        doc = {"metric": metric_text(),
               "clips": {n: {**per_clip[n], "track": str(jobs_dir), "reference": str(r),
                             "track_seconds": seconds.get(n),
                             "keypoint_error": dict(zip([k.name for k in evals[n].keypoints],
                                                        evals[n].keypoint_error.tolist())),
                             "offsets_px": dict(zip([k.name for k in evals[n].keypoints],
                                                    evals[n].offsets.tolist())),
                             "warnings": evals[n].warnings}
                         for n, jobs_dir, r in jobs if n in evals},
               "pooled": pooled, "acceptance": acc, "errors": errors}
        atomic_write_text(out / "eval.md", "# glaam eval\n\n" + text)
        atomic_write_text(out / "eval.json", json.dumps(json_safe(doc), indent=2) + "\n")
        print(f"wrote {out / 'eval.md'} and {out / 'eval.json'}", file=sys.stderr)
    if errors:
        for name, msg in errors.items():
            print(f"glaam eval: {name}: {msg}", file=sys.stderr)
        return 1
    return 1 if args.check and any(a["passed"] is False for a in acc) else 0
