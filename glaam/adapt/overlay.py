"""A landmark fit drawn on its image: the mesh, the landmarks, and what each is matched to."""

from __future__ import annotations

import cv2
import numpy as np

from glaam.adapt import correspondence as corr
from glaam.adapt.fit import project_model
from glaam.candide.model import CandideModel


def draw_fit(image: np.ndarray, model: CandideModel, params, shape_levels, landmarks=None,
             max_side: int | None = None) -> np.ndarray:
    """The fitted mesh (green) and the landmarks (red, a yellow line to the
    model point each is matched to) drawn on a copy of a BGR image,
    optionally shrunk so its longer side is at most ``max_side`` pixels.

    Convention: ``image`` ``uint8`` ``(h, w, 3)`` BGR; ``params``,
    ``shape_levels`` as in :mod:`glaam.adapt.fit` and ``landmarks``
    ``(68, 2)`` 0-based pixels, both in ``image``'s frame (pixel centres
    at integers).  Returns a new ``uint8`` BGR image.
    """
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
    for i, j in model.edges:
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
