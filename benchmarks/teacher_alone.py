"""The landmark teacher as a tracker: dlib's detector and 68-point predictor on every frame, scored
by ``glaam eval``'s metric against the MediaPipe references.

    python benchmarks/teacher_alone.py [--clip NAME]... [--lids corners] [--json OUT.json]

What the person model is measured against: for each shared clip
(``../shared/data/video``, names as ``glaam eval --clips``; ``--clip`` takes
names or shell patterns), :class:`glaam.person.teacher.DlibTeacher` (its predictor
once a face, without the mirrored second prediction) runs on every frame in order (each frame searched around the last face, the whole
frame when that fails) and its iBUG-68 points stand in for the track's
vertices: each reference keypoint is the iBUG point at the same place (the
lids the mean of their two points), put at that keypoint's CANDIDE-3
vertex, so :func:`glaam.eval.reference.evaluate` scores them as it scores a
glaam track (each keypoint's mean offset removed).  A frame without a face
is a failed frame.  ``--lids corners`` takes the upper-lid keypoints from the
eye corners instead (:data:`RIGID_LIDS`): lids that never move, as CANDIDE-3's
stay under the paper's six action units, so the brow proxy (the brows' height
above the upper lids) keeps the brows' motion alone.  Prints the ``glaam eval`` table, dlib's time per frame
(detection and landmarks, decoding excluded) and the counts of the targets.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DATA = REPO.parent / "shared" / "data" / "video"

#: each reference keypoint's iBUG-68 points (0-based), averaged: the same place on the face
IBUG = {
    "chin": (8,), "nose_tip": (30,), "mouth_corner_l": (54,), "mouth_corner_r": (48,),
    "upper_lip_outer": (51,), "lower_lip_outer": (57,), "upper_lip_inner": (62,), "lower_lip_inner": (66,),
    "eye_outer_l": (45,), "eye_inner_l": (42,), "eye_inner_r": (39,), "eye_outer_r": (36,),
    "brow_inner_l": (22,), "brow_top_l": (24,), "brow_outer_l": (26,),
    "brow_inner_r": (21,), "brow_top_r": (19,), "brow_outer_r": (17,),
    "upper_lid_l": (43, 44), "lower_lid_l": (46, 47), "upper_lid_r": (37, 38), "lower_lid_r": (40, 41),
}
#: the upper lids as the midpoints of each eye's corners (``--lids corners``)
RIGID_LIDS = {"upper_lid_l": (42, 45), "upper_lid_r": (36, 39)}


def teacher_track(video: Path, keypoints, teacher, places=IBUG):
    """A :class:`~glaam.eval.reference.Track` of ``teacher`` on every frame of ``video``, and the
    seconds per frame it took."""
    from glaam.eval.reference import Track
    from glaam.io.video import open_video

    n_vertices = 1 + max(k.vertex for k in keypoints)
    frames, rows, found, seconds = [], [], [], 0.0
    teacher.reset()
    with open_video(video) as v:
        for index, _, frame in v:
            t = time.perf_counter()
            points = teacher(frame)
            seconds += time.perf_counter() - t
            row = np.full((n_vertices, 2), np.nan)
            if points is not None:
                for k in keypoints:
                    row[k.vertex] = points[list(places[k.name])].mean(axis=0)
            frames.append(index)
            rows.append(row)
            found.append(points is not None)
    return Track(video, np.array(frames), np.array(rows), np.array(found)), seconds / max(len(frames), 1)


def main(argv=None) -> int:
    from glaam.eval.clips import discover_clips, table
    from glaam.eval.reference import (
        evaluate,
        load_keypoints,
        load_reference,
        pooled_summary,
    )
    from glaam.person.teacher import DlibTeacher

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clip", action="append")
    p.add_argument("--lids", choices=("points", "corners"), default="points",
                   help="the upper lids from dlib's lid points (default) or its eye corners")
    p.add_argument("--json", help="write the per-clip summaries here")
    args = p.parse_args(argv)
    clips = [c for c in discover_clips(DATA) if not args.clip or any(fnmatch.fnmatchcase(c[0], g) for g in args.clip)]
    teacher = DlibTeacher(mirror=False)  # the predictor once a frame, as dlib runs it
    rows, evals, per_frame = [], [], []
    for name, video, ref in clips:
        keypoints = load_keypoints(Path(ref).parent / "keypoints.csv")
        missing = [k.name for k in keypoints if k.name not in IBUG]
        if missing:
            raise SystemExit(f"no iBUG-68 place for reference keypoints {missing}")
        track, s = teacher_track(video, keypoints, teacher, (IBUG | RIGID_LIDS) if args.lids == "corners" else IBUG)
        e = evaluate(load_reference(ref, keypoints), track, keypoints, name)
        evals.append(e)
        rows.append((name, e.summary()))
        per_frame.append(s)
        print(f"{name}: {1e3 * s:.1f} ms a frame", file=sys.stderr, flush=True)
    if len(evals) > 1:
        rows.append(("**all** (pooled)", pooled_summary(evals)))
    print(table(rows, {}))
    summaries = [r for n, r in rows if not n.startswith("**")]
    names = [n for n, _ in rows if not n.startswith("**")]
    brows = [r["brow_r"] for n, r in zip(names, summaries) if n.startswith("expressive")]
    print(f"\nlip r >= 0.85: {sum(r['lip_r'] >= 0.85 for r in summaries)}/{len(summaries)}; "
          f"median <= 0.03: {sum(r['median_error'] <= 0.03 for r in summaries)}/{len(summaries)}; "
          f">0.10 <= 1%: {sum(r['frac_above_0.10'] <= 0.01 for r in summaries)}/{len(summaries)}; "
          f"brow r >= 0.6: {sum(b >= 0.6 for b in brows)}/{len(brows)} expressive; "
          f"dlib {1e3 * float(np.median(per_frame)):.1f} ms a frame (median over clips)")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(zip(names, summaries)), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
