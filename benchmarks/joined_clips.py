"""The default command on shared clips joined into one longer video, scored against their joined references.

Usage: ``.venv/bin/python benchmarks/joined_clips.py --out DIR [--clip NAME]... [-- TRACK ARGS...]``

The shared clips are short; a user's video often runs for minutes.  The
clips named (default ``cap12_edit`` and ``cap13_edit2``: one man, 53 and
31 s, 2102 frames together) are written one after the other into
``DIR/data/joined.mp4`` (``mp4v``, the first clip's size and rate; clips of
another size are resized to it), their references into
``DIR/data/reference/joined.csv`` (frames numbered on), and ``glaam eval
--clips --data DIR/data --out DIR`` runs ``glaam track`` on the joined
video with ``TRACK ARGS`` (e.g. ``--adapt-frames 1500``: the person model
learnt from the first 1500 frames only) and scores it (``DIR/eval.md``).
Exit status 2 with one line when the data is missing.
"""

from __future__ import annotations

import argparse
import csv
import shlex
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
CLIPS = ("cap12_edit", "cap13_edit2")


def join(clips, video: Path, reference: Path) -> int:
    """Write ``clips`` ``[(video, reference csv)]`` one after the other; returns the frames written."""
    writer, size, frames, rows = None, None, 0, []
    with atomic_path(video) as tmp:
        for src, ref in clips:
            cap = cv2.VideoCapture(str(src))
            ok, frame = cap.read()
            if not ok:
                raise GlaamError(f"cannot read {src}")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), cap.get(cv2.CAP_PROP_FPS) or 25.0,
                                         size)
            scale = (size[0] / frame.shape[1], size[1] / frame.shape[0])
            start = frames
            while ok:
                writer.write(frame if scale == (1.0, 1.0) else cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
                frames += 1
                ok, frame = cap.read()
            cap.release()
            with open(ref, newline="") as f:
                table = list(csv.reader(f))
            head = table[0]
            for row in table[1:]:
                cells = [str(start + int(row[0])), row[1]]
                for name, v in zip(head[2:], row[2:]):
                    k = scale[0] if name.endswith("_x") else scale[1]
                    cells.append(v if v in ("", "nan") else f"{(float(v) + 0.5) * k - 0.5:.3f}")
                rows.append(cells)
        writer.release()
    with atomic_path(reference) as tmp, open(tmp, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(head)
        out.writerows(rows)
    return frames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--clip", action="append", help="a shared clip's name (repeatable, in order)")
    p.add_argument("--data", type=Path, default=DATA, help="the shared video folder")
    p.add_argument("track_args", nargs=argparse.REMAINDER)
    args = p.parse_args(argv)
    extra = args.track_args[1:] if args.track_args[:1] == ["--"] else args.track_args
    try:
        found = {name: (video, ref) for name, video, ref in discover_clips(args.data)}
        names = args.clip or list(CLIPS)
        missing = [n for n in names if n not in found]
        if missing:
            raise GlaamError(f"no shared clip named {missing[0]} in {args.data}")
        data = args.out / "data"
        (data / "reference").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(args.data / "reference" / "keypoints.csv", data / "reference" / "keypoints.csv")
        frames = join([found[n] for n in names], data / "joined.mp4", data / "reference" / "joined.csv")
        print(f"joined {' + '.join(names)}: {frames} frames", file=sys.stderr, flush=True)
        return subprocess.run([sys.executable, "-m", "glaam", "eval", "--clips", "--data", str(data),
                               "--out", str(args.out), "--track-args", shlex.join(extra)]).returncode
    except GlaamError as e:
        print(f"joined_clips.py: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
