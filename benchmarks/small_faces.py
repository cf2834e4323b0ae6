"""The default command on smaller faces: shared clips shrunk, tracked, scored at full size.

Usage: ``.venv/bin/python benchmarks/small_faces.py --out DIR [--clip GLOB]... [--factor F]``

Each shared clip (``glaam eval --clips`` names; default: the GRID clips,
cap12 and three expressive ones) is shrunk by ``F`` (default 0.5,
``cv2.INTER_AREA``) into ``DIR/videos/<clip>.mp4``; ``glaam track`` runs on
it with no options (the person model and all) into ``DIR/tracks/<clip>``;
its landmarks are taken back to the clip's full-size pixels into
``DIR/<clip>/landmarks.csv``, and ``glaam eval --clips --reuse --out DIR``
scores them against the full-size references, as it scores the clips
themselves (``DIR/eval.md``, ``DIR/eval.json``).  Compare with the clips'
own scores from ``glaam eval --clips``.  Exit status 2 with one line when
the data is missing.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import shutil
import subprocess
import sys
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from glaam.errors import GlaamError  # noqa: E402
from glaam.eval.clips import discover_clips  # noqa: E402
from glaam.io.atomic import atomic_path  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "video"
CLIPS = ("grid_*", "cap12_edit", "expressive_vexpress_emo_talk_kara", "expressive_vexpress_emo_talk_mola",
         "expressive_skyreels_2")


def shrink_video(src: Path, dst: Path, factor: float) -> tuple[int, int]:
    """Write ``src`` shrunk by ``factor`` (even sides) to ``dst``; returns the new ``(width, height)``."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    ok, frame = cap.read()
    if not ok:
        raise GlaamError(f"cannot read {src}")
    h, w = frame.shape[:2]
    size = (int(w * factor) // 2 * 2, int(h * factor) // 2 * 2)
    with atomic_path(dst) as tmp:
        out = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        while ok:
            out.write(cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
            ok, frame = cap.read()
        out.release()
    cap.release()
    return size[0] / w, size[1] / h


def scale_landmarks(src: Path, dst: Path, fx: float, fy: float) -> None:
    """``src``'s landmarks.csv with every x divided by ``fx`` and y by ``fy`` (pixel centres kept)."""
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp, open(tmp, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(head)
        for row in rows[1:]:
            cells = [row[0]]
            for name, v in zip(head[1:], row[1:]):
                k = fx if name.startswith("x") else fy
                cells.append(v if v in ("", "nan") else f"{(float(v) + 0.5) / k - 0.5:.3f}")
            out.writerow(cells)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--clip", action="append", help="a glob of clip names (repeatable)")
    p.add_argument("--factor", type=float, default=0.5)
    p.add_argument("--data", type=Path, default=DATA, help="the shared video folder")
    args = p.parse_args(argv)
    try:
        if not 0.0 < args.factor < 1.0:
            raise GlaamError("--factor must lie in (0, 1)")
        globs = args.clip or list(CLIPS)
        clips = [(n, v) for n, v, _ in discover_clips(args.data) if any(fnmatch.fnmatchcase(n, g) for g in globs)]
        if not clips:
            raise GlaamError(f"no shared clip matches {' '.join(globs)}")
        for name, video in clips:
            small = args.out / "videos" / f"{name}.mp4"
            small.parent.mkdir(parents=True, exist_ok=True)
            fx, fy = shrink_video(video, small, args.factor)
            track = args.out / "tracks" / name
            if track.exists():
                shutil.rmtree(track)
            run = subprocess.run([sys.executable, "-m", "glaam", "track", str(small), "--out", str(track)],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                print(f"{name}: glaam track exited {run.returncode}: {run.stderr.strip()[-200:]}", file=sys.stderr)
                continue
            scale_landmarks(track / "landmarks.csv", args.out / name / "landmarks.csv", fx, fy)
            print(f"{name}: {run.stderr.strip().splitlines()[-1]}", file=sys.stderr, flush=True)
        names = [a for n, _ in clips for a in ("--clip", n)]
        return subprocess.run([sys.executable, "-m", "glaam", "eval", "--clips", "--reuse", "--out", str(args.out),
                               "--data", str(args.data), *names]).returncode
    except GlaamError as e:
        print(f"small_faces.py: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
