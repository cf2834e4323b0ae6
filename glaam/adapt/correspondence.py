"""Which iBUG-68 landmark is which CANDIDE-3 vertex.

The table lists only landmarks that name the same facial feature as a
CANDIDE-3 vertex.  It was built from the CANDIDE-3 report (Appendix A,
vertex descriptions; Appendix B, MPEG-4 feature points, FFPs) and checked
against the geometry of ``candide3.wfm`` and against 300-W markup mapped
into the model frame (see ``benchmarks/adapt_300w.py --correspondence``,
which draws the standard shape with vertex numbers and the median 300-W
landmark positions on it).

Sides: iBUG numbers the face as the viewer sees it (0 is the jaw end on
the image's left, which is the subject's right); CANDIDE's "left" is the
subject's left, model ``+x``, the image's right.  So iBUG's right eye
(36-41, image left) is CANDIDE's right eye (vertices 48-57, ``x < 0``).
The report's Appendix A describes vertices 79-86 with the sides swapped
(vertex 79, "midpoint between FFP 8.4 [right corner] and 8.1", lies at
``x = +0.123``, the subject's left); the file's own FAP units agree with
the coordinates (FAP 55 ``lower_t_lip_lm_o``, left, moves vertex 79), so
this table follows the coordinates, not the descriptions.

Not in the table, for want of a matching vertex: the brow points between
the ends and the top (iBUG 18, 20, 23, 25), the upper nose bridge (27: no
vertex at the sellion; 77/78 are the nose bone's upper *edges*, higher)
and 29, the nostril points 32 and 34, the lower outer lip points next to
the corners (55, 59), and the jaw contour except the ear ends (0, 16:
upper ear-face contact), the jaw corners (4, 12), the chin corners (7, 9)
and the chin (8).  iBUG spaces its other contour points evenly along the
outline; CANDIDE has no vertices there.

Weights: 1 for exactly defined points (corners, tips, lip middles and
cupid's-bow peaks, brow ends and tops); 0.5 for points that iBUG and
CANDIDE both put "between" two defined ones but at different fractions
(lid margins: CANDIDE at 1/4 and 3/4 of the eye, iBUG at about 1/3 and
2/3; lip points halfway to the corner; the nose bump), and for the chin;
0.2 for the other contour points, which are silhouette points that slide
over the face as the head turns.

Convention:
    iBUG indices 0-based (file line order); CANDIDE vertex indices 0-based
    (wfm file order).  A target that is a tuple of vertices is their mean.
    Weights are relative (1 = an exactly defined feature point).
"""

from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np

#: iBUG-68 outer eye corners: the inter-ocular distance (IOD) used to
#: normalise errors (as in 300-W).
IBUG_OUTER_EYE_CORNERS = (36, 45)

#: iBUG-68 regions (0-based, inclusive ranges).
IBUG_REGIONS = {
    "jaw": range(0, 17),
    "brows": range(17, 27),
    "nose": range(27, 36),
    "eyes": range(36, 48),
    "mouth": range(48, 68),
}
#: The "inner" points: brows, eyes, nose and mouth (iBUG 17-67).
IBUG_INNER = tuple(range(17, 68))


@dataclass(frozen=True)
class Entry:
    """One iBUG landmark and the CANDIDE-3 vertex (or mean of vertices) it is."""

    ibug: int
    vertices: tuple[int, ...]
    feature: str
    weight: float = 1.0


def _e(ibug, vertices, feature, weight=1.0):
    v = (vertices,) if isinstance(vertices, int) else tuple(vertices)
    return Entry(ibug, v, feature, weight)


#: The correspondence table (see the module docstring).
TABLE: tuple[Entry, ...] = (
    # --- jaw contour (silhouette points: low weight)
    _e(8, 10, "bottom of the chin (FFP 2.1)", 0.5),
    _e(7, 65, "chin right corner (FFP 2.12)", 0.2),
    _e(9, 32, "chin left corner (FFP 2.11)", 0.2),
    _e(4, 63, "right corner of jaw bone (FFP 2.14)", 0.2),
    _e(12, 30, "left corner of jaw bone (FFP 2.13)", 0.2),
    _e(0, 62, "upper contact point between right ear and face (FFP 10.10)", 0.2),
    _e(16, 29, "upper contact point between left ear and face (FFP 10.9)", 0.2),
    # --- eyebrows (iBUG 17-21 subject's right, 22-26 subject's left)
    _e(17, 48, "outer corner of right eyebrow (FFP 4.6)"),
    _e(19, 49, "uppermost point of right eyebrow (FFP 4.4)"),
    _e(21, 50, "inner corner of right eyebrow (FFP 4.2)"),
    _e(22, 17, "inner corner of left eyebrow (FFP 4.1)"),
    _e(24, 16, "uppermost point of left eyebrow (FFP 4.3)"),
    _e(26, 15, "outer corner of left eyebrow (FFP 4.5)"),
    # --- nose
    _e(28, 94, "middle lower edge of nose bone, nose bump (FFP 9.12)", 0.5),
    _e(30, 5, "nose tip (FFP 9.3)"),
    _e(31, 112, "bottom right edge of nose (FFP 9.4)"),
    _e(33, 6, "bottom middle edge of nose (FFP 9.15)"),
    _e(35, 111, "bottom left edge of nose (FFP 9.5)"),
    # --- right eye (iBUG 36-41): corners and lid margins
    _e(36, 53, "outer corner of right eye (FFP 3.12)"),
    _e(37, 98, "right upper lid margin, outer half (outer lower edge of upper eyelid)", 0.5),
    _e(38, 106, "right upper lid margin, inner half (inner lower edge of upper eyelid)", 0.5),
    _e(39, 56, "inner corner of right eye (FFP 3.8)"),
    _e(40, 108, "right lower lid margin, inner half (inner upper edge of lower eyelid)", 0.5),
    _e(41, 100, "right lower lid margin, outer half (outer upper edge of lower eyelid)", 0.5),
    # --- left eye (iBUG 42-47)
    _e(42, 23, "inner corner of left eye (FFP 3.11)"),
    _e(43, 105, "left upper lid margin, inner half (inner lower edge of upper eyelid)", 0.5),
    _e(44, 97, "left upper lid margin, outer half (outer lower edge of upper eyelid)", 0.5),
    _e(45, 20, "outer corner of left eye (FFP 3.7)"),
    _e(46, 99, "left lower lid margin, outer half (outer upper edge of lower eyelid)", 0.5),
    _e(47, 107, "left lower lid margin, inner half (inner upper edge of lower eyelid)", 0.5),
    # --- outer lip contour (48 right corner, clockwise on the image)
    _e(48, 64, "right corner of outer lip contour (FFP 8.4)"),
    _e(49, 80, "outer upper lip, halfway right corner to middle (FFP 8.6 in App. A)", 0.5),
    _e(50, 66, "uppermost point of right outer lip contour (FFP 8.9)"),
    _e(51, 7, "middle point of outer upper lip contour (FFP 8.1)"),
    _e(52, 33, "uppermost point of left outer lip contour (FFP 8.10)"),
    _e(53, 79, "outer upper lip, halfway left corner to middle (FFP 8.5 in App. A)", 0.5),
    _e(54, 31, "left corner of outer lip contour (FFP 8.3)"),
    _e(56, 85, "outer lower lip, halfway left corner to middle (FFP 8.7 in App. A)", 0.5),
    _e(57, 8, "middle point of outer lower lip contour (FFP 8.2)"),
    _e(58, 86, "outer lower lip, halfway right corner to middle (FFP 8.8 in App. A)", 0.5),
    # --- inner lip contour
    _e(60, 89, "right corner of inner lip contour (FFP 2.5)"),
    _e(61, 82, "inner upper lip, halfway right corner to middle (FFP 2.7 in App. A)", 0.5),
    _e(62, 87, "middle point of inner upper lip contour (FFP 2.2)"),
    _e(63, 81, "inner upper lip, halfway left corner to middle (FFP 2.6 in App. A)", 0.5),
    _e(64, 88, "left corner of inner lip contour (FFP 2.4)"),
    _e(65, 83, "inner lower lip, halfway left corner to middle (FFP 2.8 in App. A)", 0.5),
    _e(66, 40, "middle point of inner lower lip contour (FFP 2.3)"),
    _e(67, 84, "inner lower lip, halfway right corner to middle (FFP 2.9 in App. A)", 0.5),
)


def ibug_indices(table=TABLE) -> np.ndarray:
    """``int64`` ``(m,)``: the iBUG index of each entry."""
    return np.array([e.ibug for e in table], dtype=np.int64)


def weights(table=TABLE) -> np.ndarray:
    """``float64`` ``(m,)``: the relative weight of each entry."""
    return np.array([e.weight for e in table], dtype=np.float64)


@functools.lru_cache(maxsize=8)
def selection_matrix(n_vertices: int, table=TABLE) -> np.ndarray:
    """``float64`` ``(m, n_vertices)``: row ``k`` averages entry ``k``'s vertices,
    so ``A @ shape`` gives the model points matching the landmarks.  Made once per
    ``(n_vertices, table)`` (every landmark fit uses it) and read-only."""
    A = np.zeros((len(table), n_vertices))
    for k, e in enumerate(table):
        A[k, list(e.vertices)] = 1.0 / len(e.vertices)
    A.flags.writeable = False
    return A
