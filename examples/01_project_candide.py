"""01: the CANDIDE-3 model at a pose, with action units, drawn over a blank frame.

    python examples/01_project_candide.py [--out candide.png]

Eq. (1) of the paper in frame pixels: ``glaam.candide.pose`` documents the
parameter vector ``p = [rx, ry, rz, tx, ty, scale, a_1..a_6]`` (radians;
pixels of the model origin, top-left image origin; pixels per model unit;
action-unit levels).
"""

import argparse

import cv2
import numpy as np

from glaam.candide.locate import load_default_model
from glaam.candide.projector import Projector


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="candide.png")
    args = ap.parse_args(argv)

    model = load_default_model()
    print("action units:", ", ".join(model.action_unit_keys))
    p = np.zeros(6 + model.n_action_units)
    p[:6] = 0.15, -0.35, 0.1, 320.0, 250.0, 160.0  # nod, turn, roll; centre; 160 px per model unit
    p[6 + model.action_unit_keys.index("jaw_drop")] = 0.8  # open the mouth

    vertices = Projector(model)(p)  # (113, 2) frame pixels
    frame = np.full((480, 640, 3), 40, np.uint8)
    segments = np.round(vertices[model.edges] * 16).astype(np.int32)  # 4 fractional bits
    cv2.polylines(frame, segments, False, (90, 230, 255), 1, cv2.LINE_AA, 4)
    cv2.imwrite(args.out, frame)
    print(f"wrote {args.out}: {len(vertices)} vertices, x {vertices[:, 0].min():.0f}..{vertices[:, 0].max():.0f} px")


if __name__ == "__main__":
    main()
