"""The default command on altered copies of the shared clips, scored against the clips' own references.

Usage: ``.venv/bin/python benchmarks/altered_clips.py --out DIR [--alter KIND:VALUE]... [--clip GLOB]...``

What a user's video has that the shared clips may not: a smaller or larger face, a
dark, bright, blurred or flat picture, sensor noise, heavy compression, a
camera held at an angle, fewer frames a second.  Each shared clip (``glaam
eval --clips`` names; default: the GRID clips, cap12 and three expressive
ones) is altered into ``DIR/data/<clip>.mp4`` (``mp4v``; ``--codec lossless``:
``<clip>.avi``, HuffYUV), its reference
beside it in ``DIR/data/reference/`` (the rows of the frames kept, numbered
as the altered clip numbers them); ``glaam track`` runs on it with no
options (the person model and all) into ``DIR/tracks/<clip>``; its
landmarks are taken back to the clip's own pixels into
``DIR/<clip>/landmarks.csv``, and ``glaam eval --clips --reuse --data
DIR/data --out DIR`` scores them (``DIR/eval.md``, ``DIR/eval.json``), as
``glaam eval --clips`` scores the clips themselves.

``--alter`` (repeatable: applied in the order given; default ``smaller:0.5``):

- ``copy``: the frames as they are, only written again (``mp4v`` adds its own
  compression: the control for the others);
- ``smaller:F``: frames shrunk by ``F`` (``cv2.INTER_AREA``, even sides);
- ``larger:F``: frames enlarged by ``F`` (``cv2.INTER_CUBIC``, even sides: a camera of
  more pixels, up to 4K and beyond);
- ``darker:F``: every value times ``F`` (an underexposed camera);
- ``brighter:F``: every value times ``F >= 1``, saturating at 255 (an overexposed one);
- ``blurrier:S``: a Gaussian blur of ``S`` pixels (out of focus);
- ``flatter:F``: contrast times ``F`` about the frame's mean (haze, a flat picture);
- ``noisier:S``: Gaussian noise of ``S`` grey levels, seeded by the frame's index;
- ``blockier:Q``: each frame JPEG-compressed at quality ``Q`` (1-100);
- ``rolled:D``: frames turned ``D`` degrees about their centre (the corners black);
- ``mirrored``: frames flipped left to right (a front camera's picture), each vertex's point
  taken back from its mirror partner's;
- ``faster:K``: every ``K``-th frame only, at the clip's rate (the face moves ``K`` times as far
  from frame to frame).

Exit status 2 with one line when the data is missing or ``--alter`` is malformed.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from glaam.errors import GlaamError  # noqa: E402
from glaam.eval.clips import discover_clips  # noqa: E402
from glaam.io.atomic import atomic_path  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "video"
CLIPS = ("grid_*", "cap12_edit", "expressive_vexpress_emo_talk_kara", "expressive_vexpress_emo_talk_mola",
         "expressive_skyreels_2")


@dataclass
class Alteration:
    """``frame(index, bgr) -> bgr`` and ``back(points (n, 2)) -> points`` in the clip's own pixels;
    of the clip's frames every ``every``-th is kept."""

    size: tuple[int, int]
    frame: Callable[[int, np.ndarray], np.ndarray]
    back: Callable[[np.ndarray], np.ndarray]
    every: int = 1


def alteration(kind: str, value: float, size: tuple[int, int]) -> Alteration:
    """The alteration ``kind`` of strength ``value`` for frames of ``size`` ``(w, h)``."""
    w, h = size
    same = lambda pts: pts  # noqa: E731
    if kind == "copy":
        return Alteration(size, lambda i, f: f, same)
    if kind == "faster":
        if value < 2 or not float(value).is_integer():
            raise GlaamError("faster:K needs a whole K >= 2")
        return Alteration(size, lambda i, f: f, same, every=int(value))
    if kind == "smaller":
        if not 0.0 < value < 1.0:
            raise GlaamError("smaller:F needs 0 < F < 1")
        small = (int(w * value) // 2 * 2, int(h * value) // 2 * 2)
        k = np.array([small[0] / w, small[1] / h])
        return Alteration(small, lambda i, f: cv2.resize(f, small, interpolation=cv2.INTER_AREA),
                          lambda pts: (pts + 0.5) / k - 0.5)  # pixel centres kept
    if kind == "larger":
        if value <= 1.0:
            raise GlaamError("larger:F needs F > 1")
        big = (int(w * value) // 2 * 2, int(h * value) // 2 * 2)
        k = np.array([big[0] / w, big[1] / h])
        return Alteration(big, lambda i, f: cv2.resize(f, big, interpolation=cv2.INTER_CUBIC),
                          lambda pts: (pts + 0.5) / k - 0.5)
    if kind == "darker":
        if not 0.0 < value <= 1.0:
            raise GlaamError("darker:F needs 0 < F <= 1")
        return Alteration(size, lambda i, f: cv2.convertScaleAbs(f, alpha=value), same)
    if kind == "brighter":
        if value < 1.0:
            raise GlaamError("brighter:F needs F >= 1")
        return Alteration(size, lambda i, f: cv2.convertScaleAbs(f, alpha=value), same)
    if kind == "blurrier":
        if value <= 0.0:
            raise GlaamError("blurrier:S needs S > 0")
        return Alteration(size, lambda i, f: cv2.GaussianBlur(f, (0, 0), value), same)
    if kind == "flatter":
        if not 0.0 < value <= 1.0:
            raise GlaamError("flatter:F needs 0 < F <= 1")

        def flatter(i, f):
            mean = float(f.mean())
            return cv2.convertScaleAbs(f, alpha=value, beta=(1.0 - value) * mean)
        return Alteration(size, flatter, same)
    if kind == "noisier":
        if value <= 0.0:
            raise GlaamError("noisier:S needs S > 0")

        def noisier(i, f):
            noise = np.random.default_rng(i).normal(0.0, value, f.shape)
            return np.clip(f + noise, 0, 255).astype(np.uint8)
        return Alteration(size, noisier, same)
    if kind == "blockier":
        if not 1 <= value <= 100:
            raise GlaamError("blockier:Q needs 1 <= Q <= 100")

        def blockier(i, f):
            ok, data = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, int(value)])
            return cv2.imdecode(data, cv2.IMREAD_COLOR)
        return Alteration(size, blockier, same)
    if kind == "mirrored":
        from glaam.candide import load_default_model
        from glaam.training.faces import mirror_partners

        partners = mirror_partners(load_default_model())  # vertex i of the mirrored face sits where i's partner is

        def unmirror(pts):
            back = pts[partners].copy()
            back[:, 0] = w - 1 - back[:, 0]
            return back
        return Alteration(size, lambda i, f: np.ascontiguousarray(f[:, ::-1]), unmirror)
    if kind == "rolled":
        turn = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), value, 1.0)  # frame pixels, y down
        undo = cv2.invertAffineTransform(turn)
        return Alteration(size, lambda i, f: cv2.warpAffine(f, turn, (w, h), flags=cv2.INTER_LINEAR),
                          lambda pts: pts @ undo[:, :2].T + undo[:, 2])
    raise GlaamError(f"unknown alteration {kind!r} (copy, smaller, larger, darker, brighter, blurrier, flatter, noisier, blockier, rolled, mirrored, faster)")


def parse_alter(text: str) -> tuple[str, float]:
    kind, _, value = text.partition(":")
    if kind in ("copy", "mirrored") and not value:
        return kind, 0.0
    try:
        return kind, float(value)
    except ValueError:
        raise GlaamError(f"--alter must be KIND:VALUE (or copy, mirrored), got {text!r}") from None


def chained(alterations, size: tuple[int, int]) -> Alteration:
    """The alterations ``[(kind, value)]`` one after the other on frames of ``size``."""
    steps = []
    for kind, value in alterations:
        steps.append(alteration(kind, value, size))
        size = steps[-1].size

    def frame(i, f):
        for step in steps:
            f = step.frame(i, f)
        return f

    def back(pts):
        for step in reversed(steps):
            pts = step.back(pts)
        return pts
    return Alteration(size, frame, back, int(np.prod([step.every for step in steps])))


#: ``--codec``: the fourcc each altered copy is written with, and its file's suffix
CODECS = {"mp4v": ("mp4v", ".mp4"), "lossless": ("HFYU", ".avi")}


def alter_video(src: Path, dst: Path, alterations, fourcc: str = "mp4v") -> Alteration:
    """Write ``src`` altered by ``alterations`` ``[(kind, value)]`` (in order) to ``dst`` with the
    codec ``fourcc``; returns the alteration (for its ``back``)."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    ok, frame = cap.read()
    if not ok:
        raise GlaamError(f"cannot read {src}")
    alter = chained(alterations, (frame.shape[1], frame.shape[0]))
    with atomic_path(dst) as tmp:
        out = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), fps, alter.size)
        index = 0
        while ok:
            if index % alter.every == 0:
                out.write(alter.frame(index, frame))
            ok, frame = cap.read()
            index += 1
        out.release()
    cap.release()
    return alter


def reference_kept(src: Path, dst: Path, every: int) -> None:
    """``src``'s reference rows for the frames an alteration keeping every ``every``-th frame
    kept, numbered as the altered video numbers them."""
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp, open(tmp, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(rows[0])
        for row in rows[1:]:
            if int(row[0]) % every == 0:
                out.writerow([str(int(row[0]) // every)] + row[1:])


def landmarks_back(src: Path, dst: Path, back: Callable[[np.ndarray], np.ndarray]) -> None:
    """``src``'s landmarks.csv (columns ``frame, x_0 .. x_n, y_0 .. y_n``) with every point mapped by ``back``."""
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    xs = [k for k, name in enumerate(head) if name.startswith("x_")]
    ys = [head.index("y_" + head[k][2:]) for k in xs]
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp, open(tmp, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(head)
        for row in rows[1:]:
            value = lambda v: float(v) if v not in ("", "nan") else np.nan  # noqa: E731
            points = back(np.array([[value(row[a]), value(row[b])] for a, b in zip(xs, ys)]))
            cells = list(row)
            for (a, b), (x, y) in zip(zip(xs, ys), points):
                cells[a], cells[b] = ("", "") if not np.isfinite(x) else (f"{x:.3f}", f"{y:.3f}")
            out.writerow(cells)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--alter", action="append", help="KIND:VALUE (repeatable, applied in order; "
                   "default smaller:0.5)")
    p.add_argument("--clip", action="append", help="a glob of clip names (repeatable)")
    p.add_argument("--codec", choices=tuple(CODECS), default="mp4v",
                   help="mp4v (default: lossy, as most video is) or lossless (HuffYUV in .avi)")
    p.add_argument("--data", type=Path, default=DATA, help="the shared video folder")
    args = p.parse_args(argv)
    try:
        alterations = [parse_alter(a) for a in args.alter or ["smaller:0.5"]]
        chained(alterations, (2, 2))  # a malformed --alter: its error before any work
        globs = args.clip or list(CLIPS)
        clips = [c for c in discover_clips(args.data) if any(fnmatch.fnmatchcase(c[0], g) for g in globs)]
        if not clips:
            raise GlaamError(f"no shared clip matches {' '.join(globs)}")
        # the altered clips and their references as a data folder of their own, for glaam eval
        data = args.out / "data"
        (data / "reference").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(args.data / "reference" / "keypoints.csv", data / "reference" / "keypoints.csv")
        for name, video, reference in clips:
            fourcc, suffix = CODECS[args.codec]
            altered = data / f"{name}{suffix}"
            alter = alter_video(video, altered, alterations, fourcc)
            reference_kept(reference, data / "reference" / f"{name}.csv", alter.every)
            track = args.out / "tracks" / name
            if track.exists():
                shutil.rmtree(track)
            run = subprocess.run([sys.executable, "-m", "glaam", "track", str(altered), "--out", str(track)],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                print(f"{name}: glaam track exited {run.returncode}: {run.stderr.strip()[-200:]}", file=sys.stderr)
                continue
            landmarks_back(track / "landmarks.csv", args.out / name / "landmarks.csv", alter.back)
            print(f"{name}: {run.stderr.strip().splitlines()[-1]}", file=sys.stderr, flush=True)
        names = [a for n, _, _ in clips for a in ("--clip", n)]
        return subprocess.run([sys.executable, "-m", "glaam", "eval", "--clips", "--reuse", "--out", str(args.out),
                               "--data", str(data), *names]).returncode
    except GlaamError as e:
        print(f"altered_clips.py: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
