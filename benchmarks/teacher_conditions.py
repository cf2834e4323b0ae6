"""The landmark teacher on dark, flat, noisy and rolled frames, and the faces its predictor learnt from.

Usage: ``.venv/bin/python benchmarks/teacher_conditions.py [--clip NAME]... [--frames N] [--faces DIR]``

First, the 300-W training faces (``--faces``, default
``../shared/data/faces-300w``: every image with its ``.pts``): the contrast
(standard deviation of the gray values) in the teacher's detector box
(:meth:`glaam.person.teacher.DlibTeacher.detect`) and the roll of the
annotated eye line, as percentiles: where
:data:`glaam.person.teacher.PREDICTOR_CONTRAST` and
:data:`~glaam.person.teacher.MAX_ROLL` come from.

Then, for each shared clip (default: ``expressive_vexpress_emo_talk_kara``,
``grid_bbaf2n``, ``grid_swiz3n``), the teacher labels ``N`` frames
(default 30, every fifth of the clip's first frames) as they are, then
altered as ``benchmarks/altered_clips.py`` alters them (``darker:0.4``,
``flatter:0.5``, ``noisier:8``, ``rolled:20``, ``rolled:30``), once with
dlib's predictor given the faces as they are (``DlibTeacher(contrast=None,
max_roll=None, mirror=False)``) and once as glaam's teacher gives them (a face below
``PREDICTOR_CONTRAST`` stretched to it, one rolled beyond ``MAX_ROLL``
labelled again upright, each averaged with its mirror image).  Each altered frame's points, taken back to the
frame's pixels, are compared with the teacher's points on the frame as it
is: the mean distance over the 68 points in inter-ocular distances (outer
eye corners), the median over frames.  The reference is the teacher's own
labels, not the truth: the table measures what the picture costs the
teacher.  Exit status 2 with one line when the teacher or the data is
missing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from altered_clips import alteration  # noqa: E402
from glaam.adapt.landmarks import read_landmarks  # noqa: E402
from glaam.errors import GlaamError  # noqa: E402
from glaam.eval.clips import discover_clips  # noqa: E402
from glaam.io.video import IMAGE_SUFFIXES, open_video  # noqa: E402
from glaam.person.teacher import MAX_ROLL, PREDICTOR_CONTRAST, DlibTeacher, eye_roll, teacher_available  # noqa: E402

DATA = REPO.parent / "shared" / "data"
CLIPS = ("expressive_vexpress_emo_talk_kara", "grid_bbaf2n", "grid_swiz3n")
ALTERATIONS = (("darker", 0.4), ("flatter", 0.5), ("noisier", 8.0), ("rolled", 20.0), ("rolled", 30.0))


def training_faces(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(contrasts, rolls)`` of the face images under ``folder`` (those with a ``.pts`` file: the
    training faces): the standard deviation of the gray values in the detector's box of each
    face it finds, and the absolute roll (degrees) of every annotated eye line."""
    teacher = DlibTeacher()
    contrasts, rolls = [], []
    for pts in sorted(folder.rglob("*.pts")):
        rolls.append(abs(eye_roll(read_landmarks(pts))))
        image = next((pts.with_suffix(s) for s in IMAGE_SUFFIXES if pts.with_suffix(s).is_file()), None)
        if image is None:
            continue
        teacher.reset()
        found = teacher.detect(cv2.imread(str(image), cv2.IMREAD_COLOR))
        if found is not None:
            contrasts.append(box_contrast(*found))
    return np.array(contrasts), np.array(rolls)


def box_contrast(gray: np.ndarray, box) -> float:
    """The standard deviation of ``gray``'s values in ``box`` ``(x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    h, w = gray.shape
    return float(gray[max(0, y0):max(min(h, y1), 1), max(0, x0):max(min(w, x1), 1)].std())


def label(teacher: DlibTeacher, frames) -> list:
    """``teacher``'s points ``(68, 2)`` (or ``None``) for each frame, in order, from a fresh start."""
    teacher.reset()
    return [teacher(f) for f in frames]


def errors(points, reference, back) -> np.ndarray:
    """Mean point distance in inter-ocular distances, frame by frame, where both found the face;
    ``back`` takes ``points`` into the reference's pixels."""
    return np.array([np.linalg.norm(back(p) - r, axis=1).mean() / np.linalg.norm(r[36] - r[45])
                     for p, r in zip(points, reference) if p is not None and r is not None])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--clip", action="append", help="a shared clip's name (repeatable)")
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--faces", type=Path, default=DATA / "faces-300w", help="the 300-W face images")
    p.add_argument("--data", type=Path, default=DATA / "video", help="the shared video folder")
    args = p.parse_args(argv)
    try:
        if not teacher_available():
            raise GlaamError("the landmark teacher is not installed (pip install 'glaam[teacher]')")
        if not args.faces.is_dir():
            raise GlaamError(f"no face images at {args.faces}")
        clips = {name: video for name, video, _ in discover_clips(args.data)}
        names = args.clip or list(CLIPS)
        missing = [n for n in names if n not in clips]
        if missing:
            raise GlaamError(f"no shared clip named {missing[0]} in {args.data}")
        contrasts, rolls = training_faces(args.faces)
        if not len(contrasts):
            raise GlaamError(f"the teacher found no face in the images of {args.faces}")
        c, r = np.percentile(contrasts, [2, 5, 10, 50]), np.percentile(rolls, [50, 75, 90, 95])
        print(f"{args.faces}: contrast in the detector's box ({len(contrasts)} faces), percentiles "
              f"2 / 5 / 10 / 50: {' / '.join(f'{v:.1f}' for v in c)} (PREDICTOR_CONTRAST {PREDICTOR_CONTRAST:g}); "
              f"roll of the eye line ({len(rolls)} faces), degrees, percentiles 50 / 75 / 90 / 95: "
              f"{' / '.join(f'{v:.1f}' for v in r)} (MAX_ROLL {MAX_ROLL:g})")
        print()
        as_is, glaams = DlibTeacher(contrast=None, max_roll=None, mirror=False), DlibTeacher()
        print("| clip | face contrast (median, detector's box) | alteration | error, as it is | error, glaam's teacher |")
        print("|---|---:|---|---:|---:|")
        for name in names:
            with open_video(clips[name]) as v:
                frames = [f for i, (_, _, f) in zip(range(5 * args.frames), v.frames()) if i % 5 == 0]
            reference = label(as_is, frames)
            size = (frames[0].shape[1], frames[0].shape[0])
            as_is.reset()
            own = np.median([box_contrast(*found) for found in map(as_is.detect, frames) if found is not None])
            for kind, value in ALTERATIONS:
                alter = alteration(kind, value, size)
                altered = [alter.frame(i, f) for i, f in enumerate(frames)]
                e0 = errors(label(as_is, altered), reference, alter.back)
                e1 = errors(label(glaams, altered), reference, alter.back)
                print(f"| {name} | {own:.1f} | {kind}:{value:g} | {np.median(e0):.4f} | {np.median(e1):.4f} |",
                      flush=True)
    except GlaamError as e:
        print(f"teacher_conditions.py: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
