"""Landmark fit accuracy and speed over the 300-W faces (``glaam.adapt``).

    python benchmarks/adapt_300w.py [--data DIR] [--grid PATH] [--correspondence PATH]

Fits CANDIDE-3 to every face of ``../shared/data/faces-300w`` that has an
image (587: AFW and part of HELEN) and prints the median and percentiles of
the inner-point error (median residual of the brow, eye, nose and mouth
landmarks that have a CANDIDE vertex, divided by the inter-ocular distance
between the outer eye corners), the same for a fixed core of 16 exactly
defined points, the fits reported failed, and the time per face.

``--grid PATH`` writes a 4x3 picture of 12 random fits (landmarks red, fitted
mesh green); ``--correspondence PATH`` draws the standard CANDIDE-3 shape with
vertex numbers and, in green, the median 300-W landmark positions of the
near-frontal faces mapped into the fitted model's frame, with a magenta line
from each landmark to the vertex it is matched to (a check by eye of the
table in :mod:`glaam.adapt.correspondence`).  The data are read in place.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "faces-300w"
#: Exactly defined points: brow ends, eye corners, nose tip and base, mouth
#: corners, lip middles (iBUG 0-based).
CORE = (17, 21, 22, 26, 30, 31, 33, 35, 36, 39, 42, 45, 48, 51, 54, 57)


def crop_around(img, pts, out_px=256, margin=0.35):
    """A square crop around the landmarks, resized to ``out_px``; returns
    ``(tile, x0, y0, zoom)`` so that tile pixel = (p - (x0, y0)) * zoom."""
    import cv2

    lo, hi = np.nanmin(pts, 0), np.nanmax(pts, 0)
    c = (lo + hi) / 2
    half = (hi - lo).max() * (0.5 + margin)
    x0, y0 = int(round(c[0] - half)), int(round(c[1] - half * 1.1))
    side = int(round(2 * half))
    pad = side
    padded = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(40, 40, 40))
    sub = padded[y0 + pad:y0 + pad + side, x0 + pad:x0 + pad + side]
    return cv2.resize(sub, (out_px, out_px), interpolation=cv2.INTER_AREA), x0, y0, out_px / side


def write_grid(path, model, faces, results, seed=0, tile=256):
    """12 random fits in a 4x3 grid, saved as JPEG (kept under 300 KB)."""
    import cv2

    from glaam.adapt.landmarks import read_pts
    from glaam.adapt.overlay import draw_fit
    from glaam.io.images import load_image

    rng = np.random.default_rng(seed)
    pick = rng.choice(len(faces), size=min(12, len(faces)), replace=False)
    tiles = []
    for i in pick:
        (img_path, lm), r = faces[i], results[i]
        img, pts = load_image(img_path), read_pts(lm)
        sub, x0, y0, zoom = crop_around(img, pts, tile)
        # crop + resize maps pixel centre x to zoom * (x - x0 + 0.5) - 0.5
        p = r.params.copy()
        p[3:5] = zoom * (p[3:5] - (x0, y0) + 0.5) - 0.5
        p[5] *= zoom
        pic = draw_fit(sub, model, p, r.shape_levels, zoom * (pts - (x0, y0) + 0.5) - 0.5)
        label = f"{Path(lm).stem}  {r.inner_error:.3f} IOD"
        cv2.rectangle(pic, (0, 0), (tile - 1, 19), (0, 0, 0), -1)
        cv2.putText(pic, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(pic)
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.vstack([np.hstack(tiles[j:j + 4]) for j in range(0, len(tiles), 4)])
    for q in (85, 75, 65, 55, 45):
        ok, buf = cv2.imencode(".jpg", grid, [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok and len(buf) < 300_000:
            break
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(buf.tobytes())
    print(f"grid: {path} ({len(buf) // 1024} KB, JPEG quality {q})")


def write_correspondence_picture(path, model, faces, results):
    """The standard shape with vertex numbers and the median 300-W landmarks."""
    import cv2

    from glaam.adapt import correspondence as corr
    from glaam.adapt.landmarks import read_pts
    from glaam.candide.pose import rotation_matrix

    q = []
    for (_, lm), r in zip(faces, results):
        p = r.params
        if not r.success or abs(p[0]) > 0.25 or abs(p[1]) > 0.25:
            continue
        R = rotation_matrix(p[:3])
        M = p[5] * np.array([[R[0, 0], R[0, 1]], [-R[1, 0], -R[1, 1]]])
        q.append(np.linalg.solve(M, (read_pts(lm) - p[3:5]).T).T)  # z = 0 plane, near-frontal only
    mq = np.median(np.array(q), axis=0)
    s = model.standard_shape
    S, W, H, Y0 = 1300, 1800, 2760, 1460
    U = lambda x: int(round(W / 2 + S * x))  # noqa: E731
    V = lambda y: int(round(Y0 - S * y))  # noqa: E731
    im = np.full((H, W, 3), 255, np.uint8)
    for a, b, c in model.wireframe.faces:
        for i, j in ((a, b), (b, c), (c, a)):
            cv2.line(im, (U(s[i, 0]), V(s[i, 1])), (U(s[j, 0]), V(s[j, 1])), (200, 200, 200), 1, cv2.LINE_AA)
    for e in corr.TABLE:
        v = s[list(e.vertices)].mean(0)
        x, y = mq[e.ibug]
        cv2.line(im, (U(x), V(y)), (U(v[0]), V(v[1])), (255, 0, 255), 2, cv2.LINE_AA)
    for i, (x, y, _) in enumerate(s):
        cv2.circle(im, (U(x), V(y)), 4, (0, 0, 255), -1)
        cv2.putText(im, str(i), (U(x) + 5, V(y) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 0, 0), 1, cv2.LINE_AA)
    for i, (x, y) in enumerate(mq):
        cv2.drawMarker(im, (U(x), V(y)), (0, 160, 0), cv2.MARKER_CROSS, 14, 2)
        cv2.putText(im, str(i), (U(x) - 10, V(y) + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 140, 0), 1, cv2.LINE_AA)
    cv2.putText(im, f"CANDIDE-3 standard shape (red, vertex numbers blue); median of {len(q)} near-frontal "
                "300-W faces (green, iBUG 0-based)", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 1)
    cv2.imwrite(str(path), im)
    print(f"correspondence picture: {path} ({len(q)} near-frontal faces)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="a 300-W folder with faces.csv")
    ap.add_argument("--candide", help="CANDIDE-3 model file")
    ap.add_argument("--grid", metavar="PATH", help="write a 12-fit overlay grid (JPEG)")
    ap.add_argument("--correspondence", metavar="PATH", help="write the correspondence check picture (PNG)")
    ap.add_argument("--seed", type=int, default=0, help="which 12 faces the grid shows")
    ap.add_argument("--limit", type=int, help="only the first N faces")
    args = ap.parse_args(argv)

    from glaam.adapt.fit import fit_landmarks
    from glaam.adapt.landmarks import find_faces, read_pts
    from glaam.candide.locate import load_default_model

    if not (args.data / "faces.csv").is_file():
        print(f"no 300-W data at {args.data} (expected faces.csv there)", file=sys.stderr)
        return 2
    model = load_default_model(args.candide)
    listing = find_faces([args.data])
    faces = listing.faces[: args.limit] if args.limit else listing.faces
    points = [read_pts(lm) for _, lm in faces]
    t0 = time.perf_counter()
    results = [fit_landmarks(model, p) for p in points]
    dt = time.perf_counter() - t0

    inner = np.array([r.inner_error for r in results])
    core = np.array([np.nanmedian(r.residuals[list(CORE)]) / r.iod for r in results])
    failed = [(lm, r.reason) for (_, lm), r in zip(faces, results) if not r.success]
    pct = (10, 25, 50, 75, 90, 95, 99)
    print(f"300-W faces with images: {len(faces)} ({len(listing.skipped)} landmark files without image skipped)")
    print("inner-point error / IOD: median {:.4f}  ".format(np.median(inner))
          + "  ".join(f"p{p} {v:.4f}" for p, v in zip(pct, np.percentile(inner, pct)))
          + f"  max {inner.max():.4f}")
    print("core-point error / IOD:  median {:.4f}  ".format(np.median(core))
          + "  ".join(f"p{p} {v:.4f}" for p, v in zip(pct, np.percentile(core, pct)))
          + f"  max {core.max():.4f}")
    print(f"fits reported failed: {len(failed)}")
    for lm, reason in failed[:10]:
        print(f"  {lm}: {reason}")
    print(f"time: {dt:.2f} s for {len(faces)} fits, {1000 * dt / len(faces):.1f} ms per face")
    if args.grid:
        write_grid(args.grid, model, faces, results, seed=args.seed)
    if args.correspondence:
        write_correspondence_picture(args.correspondence, model, faces, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
