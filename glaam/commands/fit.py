"""``glaam fit``: fit CANDIDE-3 to faces annotated with 68 iBUG landmarks.

    glaam fit INPUT... --out DIR [--overlay] [--candide PATH]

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

An image path ``skimage:NAME`` (as in ``glaam/assets/astronaut.adaptation.json``,
``skimage:astronaut``) means ``skimage.data.NAME()``
(:func:`glaam.io.images.load_image` reads both kinds).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from glaam.errors import GlaamError
from glaam.io.cvpath import cv_path


def add_parser(subparsers):
    p = subparsers.add_parser(
        "fit", help="fit CANDIDE-3 (pose, shape and action units) to 68-point iBUG landmarks",
        description="Fit CANDIDE-3 to faces annotated with 68 iBUG landmarks; write one "
                    "<face>.adaptation.json per face (and <face>.overlay.jpg with --overlay).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="landmark files, images or folders")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overlay", action="store_true", help="also write <face>.overlay.jpg")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file (default: see glaam info)")
    p.set_defaults(func=run)


def _face_names(faces) -> list[str]:
    stems = [lm.stem for _, lm in faces]
    dup = {s for s in stems if stems.count(s) > 1}
    return [f"{lm.parent.name}_{lm.stem}" if lm.stem in dup else lm.stem for _, lm in faces]


def _relative_image(image_path, out_dir: Path) -> str:
    """``image_path`` relative to ``out_dir`` when that needs at most two
    ``..``, else absolute (``skimage:`` names kept as they are)."""
    from glaam.io.images import SKIMAGE_PREFIX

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

    from glaam.adapt.fit import fit_face
    from glaam.adapt.landmarks import find_faces
    from glaam.adapt.overlay import draw_fit
    from glaam.candide.adaptation import Adaptation
    from glaam.candide.locate import load_default_model
    from glaam.io.atomic import atomic_path, output_folder

    model = load_default_model(args.candide)
    listing = find_faces(args.inputs)
    for lm, reason in listing.skipped:
        print(f"glaam fit: skipping {lm}: {reason}", file=sys.stderr)
    if not listing.faces:
        raise GlaamError("no faces found (need landmark files with their images)")
    out = output_folder(args.out)  # a bad --out: its one-line error before any fit
    failed = 0
    names = _face_names(listing.faces)
    bar = tqdm(list(zip(names, listing.faces)), desc="fit", unit="face", file=sys.stderr)
    for name, (image_path, lm_path) in bar:
        try:
            result, pts, img = fit_face(model, image_path, lm_path)
        except GlaamError as exc:
            failed += 1
            tqdm.write(f"glaam fit: {name}: {exc}", file=sys.stderr)
            continue
        if not result.success:
            failed += 1
            tqdm.write(f"glaam fit: {name}: fit failed: {result.reason}", file=sys.stderr)
            continue
        fit = dict(result.fit_summary(), landmarks=_relative_image(lm_path, out))
        ad = Adaptation.from_params(model, _relative_image(image_path, out), result.params,
                                    result.shape_levels, image_size=result.image_size, fit=fit)
        ad.save(out / f"{name}.adaptation.json")
        if args.overlay:
            pic = draw_fit(img, model, result.params, result.shape_levels, pts)
            with atomic_path(out / f"{name}.overlay.jpg") as tmp:
                if not cv2.imwrite(cv_path(tmp), pic, [cv2.IMWRITE_JPEG_QUALITY, 90]):
                    raise GlaamError(f"cannot write {out / (name + '.overlay.jpg')}")
        bar.set_postfix(err=f"{result.inner_error:.3f}")
    n = len(listing.faces)
    if failed == n:
        raise GlaamError(f"none of the {n} face(s) could be fitted (see the messages above)")
    print(f"glaam fit: {n - failed} of {n} faces fitted into {out}"
          + (f"; {failed} failed" if failed else ""), file=sys.stderr)
    return 1 if failed else 0
