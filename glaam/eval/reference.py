"""Agreement of a glaam track with reference keypoints (MediaPipe FaceMesh).

The reference files (``../shared/data/video/reference/``) are another
tracker's output, not ground truth, and its points sit a few pixels from
where CANDIDE-3 puts the "same" point (chin, brows).  The metric therefore
removes each keypoint's mean offset over the clip before measuring.

Convention:
    Frames: 0-based video frame indices, as the ``frame`` column of both the
    reference and glaam's ``landmarks.csv``; the two are aligned by that
    number, never by row.  Points: frame pixels, origin top-left, ``(x, y)``.
    Shapes: ``K`` keypoints (the rows of ``keypoints.csv``; 22 there),
    ``n`` reference frames, ``V`` model vertices (113 for CANDIDE-3).

Metric (per clip):
    A reference frame is *evaluated* when it found a face with all K
    keypoints finite and a positive inter-ocular distance
    ``IOD_t = |eye_outer_l - eye_outer_r|`` (reference, pixels); other
    reference frames, and track frames with no reference row, are left
    out (counted as ``reference_missing`` / warned about).  The track
    *fails* on an evaluated frame when it has no row for it, its row lacks
    any of the K mapped vertices, or ``params.csv`` says ``success`` = 0.
    The other evaluated frames are *compared*.  With ``d_tk = T_tk - R_tk``
    (tracked vertex minus reference keypoint) and ``m_k`` the mean of
    ``d_tk`` over the compared frames (pixels, one 2-vector per keypoint)::

        e_t = mean_k |d_tk - m_k| / IOD_t        (Euclidean norm)

    ``median_error`` and ``p90`` are over compared frames only;
    ``frac_above_0.10`` counts failed frames as ``e_t = inf``, over all
    evaluated frames.  ``lip_r`` is Pearson's r over compared frames between
    the tracked and the reference inner-lip opening, each the *signed*
    distance ``(lower - upper) . n_t`` from the upper inner-lip point to the
    lower one (CANDIDE-3 vertices 87 and 40; the reference's
    upper_lip_inner and lower_lip_inner) along the face's vertical ``n_t``,
    the reference eye line turned by 90 degrees (pixels).  A constant offset
    of a point shifts a signed opening by a constant, so r needs no offset
    removal, and a near-closed mouth cannot fold it.  ``lip_r_distance``
    (also reported) correlates the unsigned distance
    ``|(T_87 - m_87) - (T_40 - m_40)|`` with the reference's: a mouth held
    open by a constant amount, re-centred that way, crosses zero on the
    closed frames and folds.

    Action-unit proxies: ``brow_r``, ``width_r``, ``corner_r`` and
    ``upper_lip_r`` are Pearson's r over compared frames between one
    geometric proxy of an action unit measured on the tracked vertices (the
    keypoints' CANDIDE-3 vertices in ``landmarks.csv``, as for ``lip_r``) and
    the same proxy on the reference keypoints (:func:`au_proxies`).  Each
    series is measured in its own face frame: origin at the midpoint of the
    outer eye corners, x along the eye line, y chin-wards, unit the
    inter-ocular distance of that frame.  ``brow_r``: the brows' height
    above the upper lids (mean of inner, top and outer brow point minus the
    upper lid point, both sides; brow raiser and lowerer); ``width_r``: the
    mouth corners' distance (lip stretcher); ``corner_r``: the mouth
    corners' height below the nose tip (lip corner depressor);
    ``upper_lip_r``: the outer upper lip's height below the nose tip (upper
    lip raiser).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glaam.errors import GlaamError
from glaam.numerics import median

#: Keypoint names the metric needs beyond the list itself.
IOD_KEYPOINTS = ("eye_outer_l", "eye_outer_r")
LIP_KEYPOINTS = ("upper_lip_inner", "lower_lip_inner")
#: Keypoint names the action-unit proxies need (:func:`au_proxies`).
PROXY_KEYPOINTS = ("brow_inner_l", "brow_top_l", "brow_outer_l", "brow_inner_r", "brow_top_r", "brow_outer_r",
                   "upper_lid_l", "upper_lid_r", "mouth_corner_l", "mouth_corner_r", "nose_tip",
                   "upper_lip_outer")
#: The proxies' names, in :func:`au_proxies` order, as they appear in a summary (``<name>_r``).
PROXIES = ("brow", "width", "corner", "upper_lip")
THRESHOLD = 0.10
TRUE_WORDS, FALSE_WORDS = {"1", "true", "yes"}, {"0", "false", "no"}


@dataclass(frozen=True)
class Keypoint:
    name: str
    mediapipe_index: int
    vertex: int  # CANDIDE-3 vertex index (0-based)


@dataclass
class Reference:
    """A reference CSV: ``frames`` ``(n,)``, ``found`` ``(n,)``, ``points`` ``(n, K, 2)`` (NaN where empty)."""

    path: Path
    frames: np.ndarray
    found: np.ndarray
    points: np.ndarray


@dataclass
class Track:
    """glaam output: ``frames`` ``(m,)``, ``landmarks`` ``(m, V, 2)`` (NaN where empty), ``success`` ``(m,)``."""

    path: Path
    frames: np.ndarray
    landmarks: np.ndarray
    success: np.ndarray  # from params.csv where it lists the frame, else True


def _rows(path: Path):
    """``(header, [(line number, fields)...])`` of a CSV file; GlaamError if unreadable or empty."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = [(i, r) for i, r in enumerate(csv.reader(f), start=1) if r]
    except OSError as exc:
        raise GlaamError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise GlaamError(f"{path}: not a CSV text file ({exc})") from None
    if not rows:
        raise GlaamError(f"{path}: empty file (expected a header line)")
    return [c.strip() for c in rows[0][1]], rows[1:]


def _number(text: str, path: Path, line: int, column: str) -> float:
    """A float from a CSV field; an empty field is NaN."""
    text = text.strip()
    if not text:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise GlaamError(f"{path}:{line}: column {column}: not a number: {text!r}") from None


def _frame(text: str, path: Path, line: int) -> int:
    value = _number(text, path, line, "frame")
    if not (math.isfinite(value) and value == int(value) and value >= 0):
        raise GlaamError(f"{path}:{line}: frame must be a non-negative integer, got {text!r}")
    return int(value)


def _table(path: Path, header: list[str], rows, columns: list[str]):
    """Frames ``(r,)`` and the named numeric columns ``(r, len(columns))`` of parsed rows."""
    index = [header.index(c) for c in columns]
    frames, values, seen = [], [], set()
    for line, row in rows:
        if len(row) != len(header):
            raise GlaamError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
        f = _frame(row[0], path, line)
        if f in seen:
            raise GlaamError(f"{path}:{line}: frame {f} appears twice")
        seen.add(f)
        frames.append(f)
        values.append([_number(row[i], path, line, c) for i, c in zip(index, columns)])
    return np.array(frames, dtype=np.int64), np.array(values, dtype=float).reshape(len(frames), len(columns))


def load_keypoints(path) -> list[Keypoint]:
    """``keypoints.csv`` (``name,mediapipe_facemesh_index,candide3_vertex``), in file order."""
    path = Path(path)
    header, rows = _rows(path)
    need = ["name", "mediapipe_facemesh_index", "candide3_vertex"]
    if any(c not in header for c in need):
        raise GlaamError(f"{path}: expected columns {','.join(need)}, found {','.join(header)}")
    col = {c: header.index(c) for c in need}
    out = []
    for line, row in rows:
        if len(row) != len(header):
            raise GlaamError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
        try:
            kp = Keypoint(row[col["name"]].strip(), int(row[col["mediapipe_facemesh_index"]]),
                          int(row[col["candide3_vertex"]]))
        except ValueError:
            raise GlaamError(f"{path}:{line}: indices must be integers: {row}") from None
        if not kp.name or kp.vertex < 0:
            raise GlaamError(f"{path}:{line}: bad keypoint {row}")
        out.append(kp)
    names = [k.name for k in out]
    missing = [n for n in IOD_KEYPOINTS + LIP_KEYPOINTS if n not in names]
    if len(set(names)) != len(names) or missing:
        raise GlaamError(f"{path}: keypoint names must be unique and include {', '.join(missing or names)}")
    return out


def load_reference(path, keypoints: list[Keypoint]) -> Reference:
    """A reference CSV (``frame,found,NAME_x,NAME_y...``) for the given keypoints."""
    path = Path(path)
    if not path.is_file():
        raise GlaamError(f"reference keypoints not found: {path}")
    header, rows = _rows(path)
    columns = ["found"] + [f"{k.name}_{a}" for k in keypoints for a in "xy"]
    missing = [c for c in columns if c not in header]
    if header[:1] != ["frame"] or missing:
        raise GlaamError(f"{path}: not a reference keypoint CSV (first column must be frame; "
                         f"missing {', '.join(missing[:4]) or 'nothing'})")
    frames, values = _table(path, header, rows, columns)
    found = np.nan_to_num(values[:, 0]) != 0
    return Reference(path, frames, found, values[:, 1:].reshape(len(frames), len(keypoints), 2))


def _success(path: Path) -> dict[int, bool]:
    """``frame -> success`` from a ``params.csv`` (only those two columns are read)."""
    header, rows = _rows(path)
    if header[:1] != ["frame"] or "success" not in header:
        raise GlaamError(f"{path}: expected a params CSV starting 'frame,' with a 'success' column")
    j, out = header.index("success"), {}
    for line, row in rows:
        if len(row) != len(header):
            raise GlaamError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
        word = row[j].strip().lower()
        if word not in TRUE_WORDS | FALSE_WORDS:
            raise GlaamError(f"{path}:{line}: success must be 0/1 (or true/false), got {row[j]!r}")
        out[_frame(row[0], path, line)] = word in TRUE_WORDS
    return out


def load_track(directory) -> Track:
    """``DIR/landmarks.csv`` (``frame,x_0..x_{V-1},y_0..y_{V-1}``) and, if present, ``DIR/params.csv``."""
    directory = Path(directory)
    path = directory / "landmarks.csv"
    if not path.is_file():
        raise GlaamError(f"no landmarks.csv in {directory} (run `glaam track VIDEO --out {directory}` first)")
    header, rows = _rows(path)
    n = (len(header) - 1) // 2
    expected = ["frame"] + [f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(n)]
    if n < 1 or header != expected:
        raise GlaamError(f"{path}: header must be frame,x_0..x_N,y_0..y_N; found {','.join(header[:4])}...")
    frames, values = _table(path, header, rows, header[1:])
    landmarks = np.stack([values[:, :n], values[:, n:]], axis=-1)
    success = np.ones(len(frames), bool)
    if (directory / "params.csv").is_file():
        ok = _success(directory / "params.csv")
        success = np.array([ok.get(int(f), True) for f in frames], bool)
    return Track(path, frames, landmarks, success)


def metric_text() -> str:
    """The metric's definition (the module docstring's "Metric" part) as one line of text."""
    return " ".join(__doc__.split("Metric (per clip):")[1].split())


def face_down(eye_l: np.ndarray, eye_r: np.ndarray) -> np.ndarray:
    """Unit vectors ``(n, 2)`` along a face's vertical, chin-wards: the eye line turned by +90 degrees.

    Convention: ``eye_l`` / ``eye_r`` ``(n, 2)`` frame pixels (x right, y
    down) of the subject's left and right outer eye corners; the left eye is
    on the image's right in a frontal face, so the eye line points along +x
    and the result along +y.
    """
    e = np.asarray(eye_l, float) - np.asarray(eye_r, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = e / np.linalg.norm(e, axis=1, keepdims=True)
    return np.stack([-e[:, 1], e[:, 0]], axis=1)


def signed_opening(upper: np.ndarray, lower: np.ndarray, down: np.ndarray) -> np.ndarray:
    """``(lower - upper) . down`` per frame ``(n,)``, pixels: negative where the lips cross.

    Linear in the points, so a constant offset of either point shifts the
    series by a constant (under a fixed ``down``) and leaves Pearson's r alone.

    Convention: ``upper`` / ``lower`` ``(n, 2)`` frame pixels (x right, y
    down) of the inner-lip points; ``down`` ``(n, 2)`` unit vectors
    (:func:`face_down`).

    >>> d = face_down(np.array([[60.0, 40.0]]), np.array([[20.0, 40.0]]))
    >>> signed_opening(np.array([[40.0, 70.0]]), np.array([[40.0, 76.0]]), d)
    array([6.])
    """
    return np.einsum("ij,ij->i", np.asarray(lower, float) - np.asarray(upper, float), down)


def au_proxies(points: np.ndarray, names: list[str]) -> dict[str, np.ndarray]:
    """Geometric proxies of the action units per frame, in the face's frame (see the module docstring).

    Returns ``{name: (n,)}`` for the names in :data:`PROXIES` (inter-ocular
    distances; NaN where a point is missing); all NaN when the keypoints
    lack one of :data:`PROXY_KEYPOINTS`.

    Convention: ``points`` ``(n, K, 2)`` frame pixels (x right, y down) of
    the keypoints ``names`` (``K``, the order of ``keypoints.csv``).

    >>> names = list(IOD_KEYPOINTS + PROXY_KEYPOINTS)
    >>> P = np.zeros((1, len(names), 2)); at = {n: i for i, n in enumerate(names)}
    >>> P[0, at["eye_outer_l"]], P[0, at["eye_outer_r"]] = (60, 40), (20, 40)  # IOD 40 px
    >>> P[0, at["mouth_corner_l"]], P[0, at["mouth_corner_r"]] = (50, 90), (30, 90)
    >>> P[0, at["nose_tip"]] = (40, 70)
    >>> {k: float(v[0]) for k, v in au_proxies(P, names).items()}["width"], float(au_proxies(P, names)["corner"][0])
    (0.5, 0.5)
    """
    points = np.asarray(points, float)
    if any(k not in names for k in IOD_KEYPOINTS + PROXY_KEYPOINTS):
        return {k: np.full(len(points), np.nan) for k in PROXIES}
    at = {k: points[:, names.index(k)] for k in IOD_KEYPOINTS + PROXY_KEYPOINTS}
    left, right = at[IOD_KEYPOINTS[0]], at[IOD_KEYPOINTS[1]]
    mid, iod = (left + right) / 2, np.linalg.norm(left - right, axis=1)
    down = face_down(left, right)
    with np.errstate(invalid="ignore", divide="ignore"):
        def y(name):  # chin-wards height in the face's frame, IOD units
            return np.einsum("ij,ij->i", at[name] - mid, down) / iod

        brows = [np.mean([y(f"brow_{p}_{s}") for p in ("inner", "top", "outer")], axis=0) for s in "lr"]
        brow = np.mean([y(f"upper_lid_{s}") - b for s, b in zip("lr", brows)], axis=0)
        width = np.linalg.norm(at["mouth_corner_l"] - at["mouth_corner_r"], axis=1) / iod
        corner = (y("mouth_corner_l") + y("mouth_corner_r")) / 2 - y("nose_tip")
        upper = y("upper_lip_outer") - y("nose_tip")
    return dict(zip(PROXIES, (brow, width, corner, upper)))


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's r of two ``(n,)`` series; NaN with fewer than 3 points or a constant series."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    a, b = a - a.mean(), b - b.mean()
    return float(np.dot(a, b) / math.sqrt(np.dot(a, a) * np.dot(b, b)))


@dataclass
class ClipEvaluation:
    """Per-frame results on the reference's frames ``(n,)``.

    ``errors``: ``e_t`` on compared frames, ``inf`` on failed ones, NaN where
    the reference has no usable face.  ``offsets`` ``(K, 2)`` pixels;
    ``keypoint_error`` ``(K,)`` mean ``|d_tk - m_k| / IOD_t`` per keypoint;
    ``opening_track`` / ``opening_ref`` signed inner-lip opening, pixels.
    """

    name: str
    frames: np.ndarray
    evaluated: np.ndarray
    compared: np.ndarray
    missing_in_track: np.ndarray
    errors: np.ndarray
    iod: np.ndarray
    offsets: np.ndarray
    keypoint_error: np.ndarray
    opening_track: np.ndarray
    opening_ref: np.ndarray
    lip_r: float
    lip_r_distance: float
    keypoints: list[Keypoint] = field(repr=False, default_factory=list)
    warnings: list[str] = field(default_factory=list)
    proxy_r: dict[str, float] = field(default_factory=dict)  # ``<proxy>_r`` -> r (:data:`PROXIES`)

    def summary(self) -> dict:
        """The per-clip numbers (Python floats; NaN where undefined)."""
        return {"frames": int(self.evaluated.sum()), "frames_compared": int(self.compared.sum()),
                "failed": int((self.evaluated & ~self.compared).sum()),
                "missing_in_track": int(self.missing_in_track.sum()),
                "reference_missing": int((~self.evaluated).sum()),
                **error_stats(self.errors[self.evaluated]), "lip_r": self.lip_r, "lip_r_distance": self.lip_r_distance,
                **self.proxy_r}


def error_stats(errors: np.ndarray) -> dict:
    """median / p90 over finite errors, and the fraction above 0.10 with inf counted (all NaN if empty)."""
    errors = np.asarray(errors, float)
    finite = errors[np.isfinite(errors)]
    med, p90 = (float(median(finite)), float(np.percentile(finite, 90))) if len(finite) else (math.nan,) * 2
    frac = float(np.mean(errors > THRESHOLD)) if len(errors) else math.nan
    return {"median_error": med, "p90": p90, "frac_above_0.10": frac}


def evaluate(reference: Reference, track: Track, keypoints: list[Keypoint], name: str = "") -> ClipEvaluation:
    """Compare a track with a reference (see the module docstring for the metric)."""
    names = [k.name for k in keypoints]
    verts = np.array([k.vertex for k in keypoints])
    n_vertices = track.landmarks.shape[1]
    if verts.max() >= n_vertices:
        raise GlaamError(f"{track.path}: has {n_vertices} vertices, the keypoints need vertex {verts.max()}")
    n, K = len(reference.frames), len(keypoints)
    R = reference.points
    iod = np.linalg.norm(R[:, names.index(IOD_KEYPOINTS[0])] - R[:, names.index(IOD_KEYPOINTS[1])], axis=1)
    evaluated = reference.found & np.isfinite(R).all(axis=(1, 2)) & (np.nan_to_num(iod) > 0)

    row = {int(f): i for i, f in enumerate(track.frames)}
    at = np.array([row.get(int(f), -1) for f in reference.frames], dtype=np.int64)
    T = np.full((n, K, 2), np.nan)
    T[at >= 0] = track.landmarks[at[at >= 0]][:, verts]
    ok = np.zeros(n, bool)
    ok[at >= 0] = track.success[at[at >= 0]]
    compared = evaluated & ok & np.isfinite(T).all(axis=(1, 2))

    d = T - R
    offsets = d[compared].mean(axis=0) if compared.any() else np.full((K, 2), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_kp = np.linalg.norm(d - offsets, axis=2) / iod[:, None]  # (n, K); valid where compared
    errors = np.full(n, np.nan)
    errors[evaluated] = np.inf
    errors[compared] = per_kp[compared].mean(axis=1)
    kp_err = per_kp[compared].mean(axis=0) if compared.any() else np.full(K, np.nan)

    up, lo = names.index(LIP_KEYPOINTS[0]), names.index(LIP_KEYPOINTS[1])
    down = face_down(R[:, names.index(IOD_KEYPOINTS[0])], R[:, names.index(IOD_KEYPOINTS[1])])
    open_t, open_r = signed_opening(T[:, up], T[:, lo], down), signed_opening(R[:, up], R[:, lo], down)
    lip_r = pearson(open_t[compared], open_r[compared])
    distance_t = np.linalg.norm((T[:, up] - offsets[up]) - (T[:, lo] - offsets[lo]), axis=1)
    lip_r_distance = pearson(distance_t[compared], np.linalg.norm(R[:, up] - R[:, lo], axis=1)[compared])

    tracked, referenced = au_proxies(T, names), au_proxies(R, names)
    proxy_r = {f"{k}_r": pearson(tracked[k][compared], referenced[k][compared]) for k in PROXIES}

    warnings = []
    track_only = len(set(row) - set(int(f) for f in reference.frames))
    if track_only:
        warnings.append(f"{track_only} track frames have no reference row (ignored)")
    if len(track.frames) and len(reference.frames) and track.frames.min() == reference.frames.min() + 1 \
            and track.frames.max() == reference.frames.max() + 1:
        warnings.append("track frames look shifted by +1 against the reference (1-based numbering?)")
    return ClipEvaluation(name or reference.path.stem, reference.frames.copy(), evaluated, compared,
                          evaluated & (at < 0), errors, iod, offsets, kp_err, open_t, open_r, lip_r,
                          lip_r_distance, list(keypoints), warnings, proxy_r)


def evaluate_files(track_dir, reference_csv, keypoints_csv=None, name: str = "") -> ClipEvaluation:
    """:func:`evaluate` from paths; ``keypoints.csv`` defaults to the one beside the reference."""
    reference_csv = Path(reference_csv)
    keypoints = load_keypoints(keypoints_csv or reference_csv.parent / "keypoints.csv")
    return evaluate(load_reference(reference_csv, keypoints), load_track(track_dir), keypoints, name)


def pooled_summary(evaluations: list[ClipEvaluation]) -> dict:
    """Counts and error statistics over all frames of several clips; each r the mean of the clips' r."""
    if not evaluations:
        return {}
    sums = [e.summary() for e in evaluations]
    out = {k: sum(s[k] for s in sums) for k in ("frames", "frames_compared", "failed",
                                               "missing_in_track", "reference_missing")}
    out.update(error_stats(np.concatenate([e.errors[e.evaluated] for e in evaluations])))
    rs = [s["lip_r"] for s in sums if math.isfinite(s["lip_r"])]
    out["lip_r"] = float(np.mean(rs)) if rs else math.nan
    out["lip_r_min"] = float(min(rs)) if rs else math.nan
    for key in (f"{k}_r" for k in PROXIES):
        rs = [s[key] for s in sums if math.isfinite(s.get(key, math.nan))]
        out[key] = float(np.mean(rs)) if rs else math.nan
    return out
