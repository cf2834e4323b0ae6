"""The mouth on chosen frames of a clip: the reference's inner-lip points beside a track's.

Usage::

    python benchmarks/lip_frames.py CLIP --frames 2,27,48,70 [--track DIR] [--out lips.jpg]

``CLIP`` is a clip name of ``glaam eval --clips`` (``grid_swiz3n``, ``cap12_edit``...),
read in place from ``../shared/data/video``.  Each tile is the mouth,
enlarged 4x, with the reference's inner-lip keypoints (green) and outer
lip and mouth corners (red); with ``--track`` (a ``glaam track --out``
directory) also the tracked vertices 87 and 40 (blue), shifted by their
mean offset from the reference over the clip, as the evaluation does.
Each tile is labelled with the frame and the signed inner-lip openings
(:func:`glaam.eval.reference.signed_opening`, pixels): ``ref`` and, with
a track, ``mesh``.  It is how to check by eye what a low lip r means.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DATA = REPO.parent / "shared" / "data" / "video"
ZOOM = 4
HALF = (40, 30)  # tile half-size (x, y), frame pixels


def main(argv=None) -> int:
    from glaam.eval.clips import discover_clips
    from glaam.eval.reference import (
        IOD_KEYPOINTS,
        evaluate,
        face_down,
        load_keypoints,
        load_reference,
        load_track,
        signed_opening,
    )

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("clip")
    ap.add_argument("--frames", required=True, help="comma-separated frame indexes")
    ap.add_argument("--track", default=None, help="a glaam track --out directory of this clip")
    ap.add_argument("--out", default="lips.jpg")
    args = ap.parse_args(argv)
    try:
        frames = [int(f) for f in args.frames.split(",")]
    except ValueError:
        print(f"lip_frames.py: --frames takes comma-separated integers, got {args.frames!r}", file=sys.stderr)
        return 2
    clip = {name: (video, ref) for name, video, ref in discover_clips(DATA)}.get(args.clip)
    if clip is None:
        print(f"lip_frames.py: no clip {args.clip} under {DATA}", file=sys.stderr)
        return 2
    keypoints = load_keypoints(DATA / "reference" / "keypoints.csv")
    names = [k.name for k in keypoints]
    reference = load_reference(clip[1], keypoints)
    track = load_track(args.track) if args.track else None
    ev = evaluate(reference, track, keypoints) if track else None
    track_row = {int(f): i for i, f in enumerate(track.frames)} if track else {}
    row = {int(f): i for i, f in enumerate(reference.frames)}
    inner = [names.index("upper_lip_inner"), names.index("lower_lip_inner")]
    outer = [names.index(n) for n in ("upper_lip_outer", "lower_lip_outer", "mouth_corner_l", "mouth_corner_r")]
    R = reference.points
    down = face_down(R[:, names.index(IOD_KEYPOINTS[0])], R[:, names.index(IOD_KEYPOINTS[1])])
    opening_ref = signed_opening(R[:, inner[0]], R[:, inner[1]], down)
    tiles = []
    cap = cv2.VideoCapture(str(clip[0]))
    index = 0
    while len(tiles) < len(frames):
        ok, frame = cap.read()
        if not ok:
            break
        i = row.get(index)
        if index in frames and i is not None and reference.found[i] and np.isfinite(opening_ref[i]):
            pts = reference.points[i]
            c = np.round(pts[inner[0]]).astype(int)
            x0, y0 = c[0] - HALF[0], c[1] - HALF[1]
            padded = cv2.copyMakeBorder(frame, HALF[1], HALF[1], HALF[0], HALF[0], cv2.BORDER_REPLICATE)
            tile = cv2.resize(padded[y0 + HALF[1]: y0 + 3 * HALF[1], x0 + HALF[0]: x0 + 3 * HALF[0]], None,
                              fx=ZOOM, fy=ZOOM, interpolation=cv2.INTER_CUBIC)

            def mark(p, colour):
                q = (np.asarray(p) - (x0, y0) + 0.5) * ZOOM
                cv2.circle(tile, (int(q[0]), int(q[1])), 4, colour, -1, cv2.LINE_AA)

            for k in outer:
                mark(pts[k], (0, 0, 255))
            for k in inner:
                mark(pts[k], (0, 255, 0))
            label = f"{index}: ref {opening_ref[i]:.1f}"
            if ev is not None and ev.compared[i]:
                for k in inner:  # moved by the keypoint's mean offset, as the evaluation compares them
                    mark(track.landmarks[track_row[index], keypoints[k].vertex] - ev.offsets[k], (255, 0, 0))
                label += f" mesh {ev.opening_track[i]:.1f}"
            cv2.putText(tile, label, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 2, cv2.LINE_AA)
            tiles.append(tile)
        index += 1
    if not tiles:
        print(f"lip_frames.py: none of frames {args.frames} in {clip[0]} has a reference face", file=sys.stderr)
        return 2
    cols = min(3, len(tiles))
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % cols)
    sheet = np.vstack([np.hstack(tiles[k:k + cols]) for k in range(0, len(tiles), cols)])
    tmp = Path(args.out).with_name(Path(args.out).stem + ".part" + Path(args.out).suffix)
    if not cv2.imwrite(str(tmp), sheet):
        print(f"lip_frames.py: cannot write {args.out}", file=sys.stderr)
        return 2
    tmp.replace(args.out)
    print(f"wrote {args.out} ({len(frames)} frames of {args.clip})")
    return 0


if __name__ == "__main__":
    from glaam.errors import GlaamError

    try:
        sys.exit(main())
    except GlaamError as e:
        print(f"lip_frames.py: {e}", file=sys.stderr)
        sys.exit(2)
