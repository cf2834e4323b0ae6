"""``glaam adapt``: fit CANDIDE-3 to faces annotated with 68 iBUG landmarks.

    glaam adapt INPUT... --out DIR [--overlay] [--candide PATH]

INPUT: landmark files (``.pts``, ``.ljson``), images (their ``.pts`` beside
them) or folders (a 300-W style folder is listed from its ``faces.csv``);
see :func:`glaam.adapt.landmarks.find_faces`.  For each face it writes
``DIR/<face>.adaptation.json`` (:class:`glaam.candide.adaptation.Adaptation`:
image path, pose and action units by name, shape units, and the fit's
residuals under ``fit``) and, with ``--overlay``, ``DIR/<face>.overlay.jpg``
(landmarks and the fitted mesh).  ``<face>`` is the landmark file's stem,
prefixed by its folder's name where two inputs share a stem.  Faces that
cannot be read or fitted are reported on stderr and skipped; the exit
status is 1 if some faces failed, 2 (bad input) if every face did, 0
otherwise.

An image path ``skimage:NAME`` (as in ``assets/astronaut.adaptation.json``,
``skimage:astronaut``) means ``skimage.data.NAME()``; :func:`load_image`
reads both kinds.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from glaam.errors import GlaamError
from glaam.io.cvpath import cv_path

#: The image of ``assets/astronaut.pts``: ``skimage.data.astronaut()``.
SKIMAGE_PREFIX = "skimage:"


def add_parser(subparsers):
    p = subparsers.add_parser(
        "adapt", help="fit CANDIDE-3 (pose, shape and action units) to 68-point iBUG landmarks",
        description="Fit CANDIDE-3 to faces annotated with 68 iBUG landmarks; write one "
                    "<face>.adaptation.json per face (and <face>.overlay.jpg with --overlay).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="landmark files, images or folders")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overlay", action="store_true", help="also write <face>.overlay.jpg")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file (default: see glaam info)")
    p.set_defaults(func=run)


def load_image(path) -> np.ndarray:
    """An image as ``uint8`` BGR ``(h, w, 3)``; ``skimage:NAME`` means ``skimage.data.NAME()``."""
    import cv2

    s = str(path)
    if s.startswith(SKIMAGE_PREFIX):
        try:
            from skimage import data
        except ImportError:
            raise GlaamError(f"{s}: needs scikit-image (pip install 'glaam[demo]')") from None
        name = s[len(SKIMAGE_PREFIX):]
        if not name.isidentifier() or not hasattr(data, name):
            raise GlaamError(f"{s}: skimage.data has no image {name!r}")
        img = np.asarray(getattr(data, name)())
        if img.ndim == 2:
            return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        return cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2BGR)
    img = cv2.imread(cv_path(s), cv2.IMREAD_COLOR)
    if img is None:
        raise GlaamError(f"cannot read image {s}")
    return img


def draw_overlay(image: np.ndarray, model, params, shape_levels, landmarks=None, max_side=None) -> np.ndarray:
    """The fitted mesh (green) and the landmarks (red, a yellow line to the
    model point each is matched to) drawn on a copy of a BGR image,
    optionally shrunk so its longer side is at most ``max_side`` pixels.

    Convention: ``image`` ``uint8`` ``(h, w, 3)`` BGR; ``params``,
    ``shape_levels`` as in :mod:`glaam.adapt.fit` and ``landmarks``
    ``(68, 2)`` 0-based pixels, both in ``image``'s frame (pixel centres
    at integers).  Returns a new ``uint8`` BGR image.
    """
    import cv2

    from glaam.adapt import correspondence as corr
    from glaam.adapt.fit import project_model

    img = image.copy()
    k = 1.0
    if max_side and max(img.shape[:2]) > max_side:
        k = max_side / max(img.shape[:2])
        img = cv2.resize(img, None, fx=k, fy=k, interpolation=cv2.INTER_AREA)
    verts = project_model(model, params, shape_levels)[:, :2]
    # mark sizes follow the face, not the image: 1/200 of the face height
    face = float(np.ptp(verts[:, 1])) * k if np.isfinite(verts).all() else 100.0
    thick = 1 if face < 500 else 2
    # pixel centres are at integers; cv2 draws in the same frame (shift=4 for sub-pixel)
    P = np.round((verts * k) * 16).astype(np.int32)
    edges = set()
    for a, b, c in model.wireframe.faces:
        for i, j in ((a, b), (b, c), (c, a)):
            edges.add((min(i, j), max(i, j)))
    for i, j in sorted(edges):
        cv2.line(img, tuple(P[i]), tuple(P[j]), (60, 220, 60), thick, cv2.LINE_AA, shift=4)
    if landmarks is not None:
        lm = np.asarray(landmarks, float) * k
        r = max(1.0, face / 200)
        idx = corr.ibug_indices()
        mp = corr.selection_matrix(model.n_vertices) @ verts * k
        for (x, y), (u, v) in zip(lm[idx], mp):
            if np.isfinite([x, y]).all():
                cv2.line(img, (round(x * 16), round(y * 16)), (round(u * 16), round(v * 16)),
                         (0, 220, 255), 1, cv2.LINE_AA, shift=4)
        for x, y in lm:
            if np.isfinite([x, y]).all():
                cv2.circle(img, (round(x * 16), round(y * 16)), round(r * 16), (40, 40, 255), -1, cv2.LINE_AA, shift=4)
    return img


def _face_names(faces) -> list[str]:
    stems = [lm.stem for _, lm in faces]
    dup = {s for s in stems if stems.count(s) > 1}
    return [f"{lm.parent.name}_{lm.stem}" if lm.stem in dup else lm.stem for _, lm in faces]


def adapt_face(model, image_path, landmarks_path):
    """Read one face and fit it: ``(FitResult, landmarks (68, 2), BGR image)``."""
    from glaam.adapt.fit import fit_landmarks
    from glaam.adapt.landmarks import read_landmarks

    pts = read_landmarks(landmarks_path)
    img = load_image(image_path)
    result = fit_landmarks(model, pts, image_size=(img.shape[1], img.shape[0]))
    return result, pts, img


def _relative_image(image_path, out_dir: Path) -> str:
    """``image_path`` relative to ``out_dir`` when that needs at most two
    ``..``, else absolute (``skimage:`` names kept as they are)."""
    s = str(image_path)
    if s.startswith(SKIMAGE_PREFIX):
        return s
    absolute = Path(image_path).resolve()
    try:
        rel = os.path.relpath(absolute, out_dir.resolve())
    except ValueError:  # another drive (Windows)
        return str(absolute)
    return rel if Path(rel).parts[:3].count("..") < 3 else str(absolute)


def run(args) -> int:
    import cv2
    from tqdm import tqdm

    from glaam.adapt.landmarks import find_faces
    from glaam.candide.adaptation import Adaptation
    from glaam.candide.locate import load_default_model
    from glaam.io.atomic import atomic_path, output_folder

    model = load_default_model(args.candide)
    listing = find_faces(args.inputs)
    for lm, reason in listing.skipped:
        print(f"glaam adapt: skipping {lm}: {reason}", file=sys.stderr)
    if not listing.faces:
        raise GlaamError("no faces found (need landmark files with their images)")
    out = output_folder(args.out)  # a bad --out: its one-line error before any fit
    failed = 0
    names = _face_names(listing.faces)
    bar = tqdm(list(zip(names, listing.faces)), desc="adapt", unit="face", file=sys.stderr)
    for name, (image_path, lm_path) in bar:
        try:
            result, pts, img = adapt_face(model, image_path, lm_path)
        except GlaamError as exc:
            failed += 1
            tqdm.write(f"glaam adapt: {name}: {exc}", file=sys.stderr)
            continue
        if not result.success:
            failed += 1
            tqdm.write(f"glaam adapt: {name}: fit failed: {result.reason}", file=sys.stderr)
            continue
        fit = dict(result.fit_summary(), landmarks=_relative_image(lm_path, out))
        ad = Adaptation.from_params(model, _relative_image(image_path, out), result.params,
                                    result.shape_levels, image_size=result.image_size, fit=fit)
        ad.save(out / f"{name}.adaptation.json")
        if args.overlay:
            pic = draw_overlay(img, model, result.params, result.shape_levels, pts)
            with atomic_path(out / f"{name}.overlay.jpg") as tmp:
                if not cv2.imwrite(cv_path(tmp), pic, [cv2.IMWRITE_JPEG_QUALITY, 90]):
                    raise GlaamError(f"cannot write {out / (name + '.overlay.jpg')}")
        bar.set_postfix(err=f"{result.inner_error:.3f}")
    n = len(listing.faces)
    if failed == n:
        raise GlaamError(f"none of the {n} face(s) could be adapted (see the messages above)")
    print(f"glaam adapt: {n - failed} of {n} faces adapted into {out}"
          + (f"; {failed} failed" if failed else ""), file=sys.stderr)
    return 1 if failed else 0
