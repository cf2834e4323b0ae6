"""How the landmark teacher's points hold up on smaller faces: the same frames shrunk.

Usage: ``.venv/bin/python benchmarks/teacher_scale.py [--clip NAME]... [--frames N] [--factor F]...``

For each shared clip (default: ``grid_bbaf2n``, ``cap12_edit`` and
``expressive_vexpress_emo_talk_kara``), :class:`glaam.person.teacher.DlibTeacher`
labels its first ``N`` frames (default 60) at full resolution; then a fresh
teacher labels the same frames shrunk by each factor (``cv2.INTER_AREA``,
default 0.5 and 0.35), and again those shrunk frames enlarged back to full
size (``cv2.INTER_LINEAR``: what the teacher could get from the pixels the
small frames keep, at the scale it works best at).  Each shrunk frame's
points are taken back to full-resolution pixels and compared with the
full-resolution points: the mean distance over the 68 points, in
inter-ocular distances (outer eye corners), the median over frames; and
the faces found.  The full-resolution labels are the teacher's, not the
truth: the table measures what a smaller face costs, not the teacher's own
error.  Exit status 2 with one line when the teacher or the data is missing.
"""

from __future__ import annotations

import argparse
import sys
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from glaam.errors import GlaamError  # noqa: E402
from teacher_conditions import errors, label  # noqa: E402
from glaam.eval.clips import discover_clips  # noqa: E402
from glaam.io.video import open_video  # noqa: E402
from glaam.person.teacher import DlibTeacher, teacher_available  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "video"
CLIPS = ("grid_bbaf2n", "cap12_edit", "expressive_vexpress_emo_talk_kara")


def back(factor: float):
    """Points in the pixels of frames ``factor`` times the reference's size, taken back to its
    pixels (pixel centres kept)."""
    return lambda p: (p + 0.5) / factor - 0.5


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--clip", action="append", help="a shared clip's name (repeatable)")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--factor", type=float, action="append", help="a shrink factor in (0, 1) (repeatable)")
    p.add_argument("--data", type=Path, default=DATA, help="the shared video folder")
    args = p.parse_args(argv)
    factors = args.factor or [0.5, 0.35]
    try:
        if not teacher_available():
            raise GlaamError("the landmark teacher is not installed (pip install 'glaam[teacher]')")
        if any(not 0.0 < f < 1.0 for f in factors):
            raise GlaamError("--factor must lie in (0, 1)")
        clips = {name: video for name, video, _ in discover_clips(args.data)}
        names = args.clip or list(CLIPS)
        missing = [n for n in names if n not in clips]
        if missing:
            raise GlaamError(f"no shared clip named {missing[0]} in {args.data}")
        print("| clip | face, px wide | factor | found | error, shrunk | error, enlarged back |")
        print("|---|---:|---:|---:|---:|---:|")
        for name in names:
            with open_video(clips[name]) as v:
                frames = [f for _, _, f in islice(v.frames(), args.frames)]
            teacher = DlibTeacher()
            reference = label(teacher, frames)
            width = np.median([np.ptp(r[:, 0]) for r in reference if r is not None])
            h, w = frames[0].shape[:2]
            for f in factors:
                size = (round(w * f), round(h * f))
                small = [cv2.resize(fr, size, interpolation=cv2.INTER_AREA) for fr in frames]
                enlarged = [cv2.resize(sm, (w, h), interpolation=cv2.INTER_LINEAR) for sm in small]
                shrunk = label(teacher, small)
                e_small = errors(shrunk, reference, back(size[0] / w))
                e_back = errors(label(teacher, enlarged), reference, back(1.0))
                found = sum(s is not None for s in shrunk)
                print(f"| {name} | {width * size[0] / w:.0f} | {f:g} | {found}/{len(frames)} | "
                      f"{np.median(e_small):.4f} | {np.median(e_back):.4f} |", flush=True)
    except GlaamError as e:
        print(f"teacher_scale.py: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
