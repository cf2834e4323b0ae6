"""How far the faces dlib's detector sees turned are turned: the tracked yaw of each view's faces.

    python benchmarks/detector_views.py DIR [--every N]

``DIR`` holds tracks of the shared clips as ``glaam eval --clips`` or
``benchmarks/command_times.py`` writes them (``DIR/<clip>/params.csv`` and
``timing.json``).  Every ``N``-th frame (default 3) of each clip goes through
the face finder (:class:`glaam.detect.finder.FaceFinder`, dlib's detector);
the most prominent box's :attr:`~glaam.detect.finder.FaceBox.view` (which of
dlib's sub-detectors fired) is paired with the track's yaw on that frame.
Prints, per view, the frames and the yaw's median and 10th and 90th
percentiles: where :data:`glaam.detect.detectors.VIEW_YAW` comes from.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from glaam.detect.finder import VIEW_FRONT, VIEW_LEFT, VIEW_RIGHT, FaceFinder  # noqa: E402
from glaam.errors import GlaamError  # noqa: E402
from glaam.io.video import open_video  # noqa: E402

NAMES = {VIEW_FRONT: "front", VIEW_LEFT: "left", VIEW_RIGHT: "right"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir", type=Path)
    p.add_argument("--every", type=int, default=3)
    args = p.parse_args(argv)
    timings = sorted(args.dir.glob("*/timing.json"))
    if not timings:
        print(f"detector_views.py: no tracks (*/timing.json) in {args.dir}", file=sys.stderr)
        return 2
    finder = FaceFinder("dlib")
    yaws: dict[int, list[float]] = {}
    try:
        for timing in timings:
            video = json.loads(timing.read_text())["video"]
            with open(timing.parent / "params.csv", newline="") as f:
                rows = {int(r["frame"]): r for r in csv.DictReader(f)}
            with open_video(video) as v:
                for index, _, frame in v.frames(every=args.every):
                    row = rows.get(index)
                    if row is None or not row["pose_Ry"]:
                        continue
                    boxes = finder.find(frame)
                    if boxes:
                        yaws.setdefault(boxes[0].view, []).append(float(row["pose_Ry"]))
    except GlaamError as e:
        print(f"detector_views.py: {e}", file=sys.stderr)
        return 2
    print(f"{len(timings)} clips, one frame in {args.every}: the tracked yaw (radians) of the faces each view found")
    print("| view | frames | median | 10th percentile | 90th percentile |")
    print("|---|---:|---:|---:|---:|")
    for view, values in sorted(yaws.items()):
        y = np.asarray(values)
        print(f"| {NAMES.get(view, view)} | {len(y)} | {np.median(y):.2f} | {np.percentile(y, 10):.2f} | "
              f"{np.percentile(y, 90):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
