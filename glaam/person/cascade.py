"""dlib's 68-point shape predictor as NumPy arrays: the teacher's landmarks without dlib's loading.

dlib's ``shape_predictor`` is a cascade of regression-tree ensembles (Kazemi
and Sullivan, "One millisecond face alignment with an ensemble of regression
trees", CVPR 2014).  ``shape_predictor_68_face_landmarks.dat`` holds 15
cascade levels of 500 trees of depth 4, each leaf a shape increment of 68
points: 99 MB that dlib decodes number by number in about 0.6 s, holding
Python's interpreter lock, on every start of a process.  Read here once
(:func:`read_dlib_predictor`), kept in the user data folder's ``cache/`` as
plain arrays (:func:`load_cascade`), it loads in milliseconds (the leaves
memory-mapped); :meth:`TreeCascade.predict` runs the same cascade as dlib's
``shape_predictor.__call__`` in NumPy (the same feature pixels, splits and
leaves, the same points, in batches of sixteen faces as fast as dlib's own:
``benchmarks/teacher_steps.py``), rounded to whole pixels as dlib rounds
them (``rounded=False`` keeps the fraction).

The file format is dlib's serialisation (``dlib/serialize.h``): every
integer is one header byte (bit 7 the sign, the low four bits a byte count)
followed by that many little-endian bytes; a float is two such integers, a
mantissa and a power of two; a matrix is its negated row and column counts
and then its elements; a vector its length and then its elements.  The
predictor is ``version, initial_shape, forests, anchor_idx, deltas``; a tree
is its splits (``idx1, idx2, thresh``) and its leaves.

Reading the file's 33 million numbers takes about 2 s, once per predictor
file, compiled with numba (the ``fast`` extra; in plain Python it would take
a minute).  Without numba and without a cache :func:`cascade_for` returns
``None``, and the teacher uses dlib's own predictor.

Convention: images gray ``uint8`` ``(H, W)``; boxes ``(left, top, right,
bottom)`` in pixels as dlib's ``rectangle`` (inclusive corners); shapes
``(68, 2)`` ``float64`` pixels ``(x, y)``, origin top-left, pixel centres at
integers.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from glaam.errors import GlaamError
from glaam.io.atomic import atomic_path
from glaam.io.paths import user_dir

_ARRAYS = ("initial", "anchors", "deltas", "split_pixels", "thresholds", "leaves")
#: in the cache file's name: a cache of other arrays (another layout of them) is not read
_LAYOUT = 2
#: leaf rows (faces times trees) gathered and summed at a time: about 900 KB, which stay in a
#: core's cache between the gather and the sum, in calls few enough that NumPy's cost per call
#: is small beside the copying
CHUNK_ROWS = 1600


def _decode_ints(data, pos, out):
    """Decode ``len(out)`` packed integers of ``data`` from byte ``pos`` into ``out``; returns the
    position after them, or -1 where the bytes are not packed integers."""
    n = data.shape[0]
    for i in range(out.shape[0]):
        if pos >= n:
            return -1
        head = int(data[pos])
        size = head & 15
        if size > 8 or pos + 1 + size > n:
            return -1
        v = 0
        for j in range(size):
            v |= int(data[pos + 1 + j]) << (8 * j)
        out[i] = -v if head & 128 else v
        pos += 1 + size
    return pos


_compiled_decoder = None


def _decoder():
    """:func:`_decode_ints` compiled with numba (its compiled code cached on disk by numba), or
    ``None`` where numba is not installed."""
    global _compiled_decoder
    if _compiled_decoder is None and importlib.util.find_spec("numba") is not None:
        import numba

        _compiled_decoder = numba.njit(cache=True, nogil=True)(_decode_ints)
    return _compiled_decoder


class _Reader:
    """Sequential reads of dlib's packed integers and floats from ``data`` (``uint8``)."""

    def __init__(self, data: np.ndarray, decode):
        self.data, self.pos, self._decode = data, 0, decode

    def ints(self, count: int) -> np.ndarray:
        out = np.empty(count, np.int64)
        pos = self._decode(self.data, self.pos, out)
        if pos < 0:
            raise GlaamError(f"not a dlib shape predictor: bad number at byte {self.pos}")
        self.pos = pos
        return out

    def int(self) -> int:
        return int(self.ints(1)[0])

    def floats(self, count: int) -> np.ndarray:
        """``count`` floats (mantissa, exponent pairs) as ``float64``."""
        pairs = self.ints(2 * count).reshape(count, 2)
        if np.abs(pairs[:, 1]).max(initial=0) > 1000:  # dlib's codes for inf and NaN
            raise GlaamError("not a finite dlib shape predictor")
        return np.ldexp(pairs[:, 0].astype(np.float64), pairs[:, 1].astype(np.int32))

    def column(self) -> np.ndarray:
        """A ``matrix<float,0,1>``: its header (``-rows, -1``), then its floats."""
        rows, cols = -self.int(), -self.int()
        if cols != 1 or rows < 2 or rows % 2:
            raise GlaamError("not a dlib shape predictor: unexpected matrix size")
        return self.floats(rows)


def read_dlib_predictor(path, decode=None) -> dict:
    """The arrays of a dlib ``shape_predictor`` file (see the module docstring).

    ``decode``: the integer decoder (default :func:`_decoder`).

    Returns ``{name: array}`` for :class:`TreeCascade`; raises
    :class:`GlaamError` when the file is not a whole, well-formed predictor
    with full trees.

    Convention: ``initial`` ``(P, 2)`` ``float32`` the mean shape in the face
    box's unit square; ``anchors`` ``(L, F)`` ``int32`` each feature pixel's
    landmark, ``deltas`` ``(L, F, 2)`` ``float32`` its offset in the mean
    shape's frame; ``split_pixels`` ``(L, T, S, 2)`` ``int16``; ``thresholds``
    ``(L, T, S)`` ``float32``; ``leaves`` ``(L, T, S + 1, 2 P)`` ``float32``
    (L levels, T trees, S splits, F feature pixels, P points).
    """
    decode = decode or _decoder()
    if decode is None:
        raise GlaamError("reading a dlib shape predictor needs numba: pip install 'glaam[fast]'")
    r = _Reader(np.fromfile(path, dtype=np.uint8), decode)
    if r.int() != 1:
        raise GlaamError(f"{path}: not a version-1 dlib shape predictor")
    initial = r.column()
    dims = len(initial)
    levels = r.int()
    split_pixels, thresholds, leaves = [], [], []
    shapes = set()  # (trees, splits) of each level: one for all
    for _ in range(levels):
        trees = r.int()
        for _ in range(trees):
            splits = r.int()
            shapes.add((trees, splits))
            if len(shapes) > 1 or splits < 1:
                raise GlaamError(f"{path}: trees or levels of different sizes")
            s = r.ints(4 * splits).reshape(splits, 4)  # idx1, idx2, mantissa, exponent
            n_leaves = r.int()
            if n_leaves != splits + 1:
                raise GlaamError(f"{path}: a tree that is not full ({splits} splits, {n_leaves} leaves)")
            block = r.ints(n_leaves * (2 + 2 * dims)).reshape(n_leaves, 2 + 2 * dims)
            if not ((block[:, 0] == -dims) & (block[:, 1] == -1)).all():
                raise GlaamError(f"{path}: a leaf of another size than the shape")
            split_pixels.append(s[:, :2])
            thresholds.append(np.ldexp(s[:, 2].astype(np.float64), s[:, 3].astype(np.int32)))
            pairs = block[:, 2:].reshape(n_leaves, dims, 2)
            leaves.append(np.ldexp(pairs[..., 0].astype(np.float64), pairs[..., 1].astype(np.int32)))
    if not shapes:
        raise GlaamError(f"{path}: a shape predictor without trees")
    anchors = [r.ints(r.int()) for _ in range(r.int())]
    n_deltas = r.int()
    deltas = [r.floats(2 * r.int()).reshape(-1, 2) for _ in range(n_deltas)]
    if r.pos != r.data.shape[0] or len(anchors) != levels or n_deltas != levels:
        raise GlaamError(f"{path}: not a whole dlib shape predictor")
    features = {len(a) for a in anchors} | {len(d) for d in deltas}
    if len(features) != 1:
        raise GlaamError(f"{path}: levels with different numbers of feature pixels")
    (trees, _), = shapes
    if (max(a.max(initial=0) for a in anchors) >= dims // 2
            or max(int(s.max()) for s in split_pixels) >= features.pop()):
        raise GlaamError(f"{path}: an index beyond the points or the feature pixels")
    return {
        "initial": initial.reshape(-1, 2).astype(np.float32),
        "anchors": np.array(anchors, np.int32),
        "deltas": np.array(deltas, np.float32),
        "split_pixels": np.array(split_pixels, np.int16).reshape(levels, trees, -1, 2),
        "thresholds": np.array(thresholds, np.float32).reshape(levels, trees, -1),
        "leaves": np.array(leaves, np.float32).reshape(levels, trees, -1, dims),
    }


@dataclass(frozen=True)
class TreeCascade:
    """A cascade of regression-tree ensembles that places landmarks in a face box (dlib's
    ``shape_predictor``); the arrays as :func:`read_dlib_predictor` returns them.

    Each level maps the mean shape's feature pixels onto the current shape
    (a similarity fitted from the mean shape to it, each pixel riding on its
    anchor landmark), reads them at the nearest pixel (0 outside the image),
    walks every tree by ``pixel[a] - pixel[b] > threshold`` (left child
    ``2i + 1``, right ``2i + 2``) and adds the leaves reached to the shape.
    """

    initial: np.ndarray
    anchors: np.ndarray
    deltas: np.ndarray
    split_pixels: np.ndarray
    thresholds: np.ndarray
    leaves: np.ndarray

    def __post_init__(self):
        levels, trees, splits, _ = self.split_pixels.shape
        if self.leaves.shape[:2] != (levels, trees) or self.leaves.shape[-1] != 2 * len(self.initial):
            raise GlaamError("a tree cascade whose leaves do not match its trees")
        depth = int(np.log2(splits + 1))
        if 2 ** depth != splits + 1 or self.leaves.shape[2] != splits + 1 or splits > 16:
            raise GlaamError("a tree cascade needs full trees of depth 4 or less")
        derived = {
            "_depth": depth,
            "_rows": np.arange(trees) * (splits + 1),  # each tree's first leaf in a level's leaf rows
            "_nodes": np.arange(trees) * splits,  # each tree's root among a level's splits
            "_first": self.split_pixels[..., 0].reshape(levels, -1).astype(np.intp),
            "_second": self.split_pixels[..., 1].reshape(levels, -1).astype(np.intp),
            "_threshold": self.thresholds.reshape(levels, -1),
            # a plain array over the same (memory-mapped) leaves: a memmap wraps every slice taken
            "_leaf_rows": np.asarray(self.leaves).reshape(levels, -1, self.leaves.shape[-1]),
            # the deltas as x and y rows (levels, 2, pixels), and turned 90 degrees: each level's
            # arithmetic runs along the contiguous rows of the feature pixels
            "_deltas_xy": np.ascontiguousarray(self.deltas.transpose(0, 2, 1)),
            "_turned_xy": np.ascontiguousarray(np.stack([-self.deltas[..., 1], self.deltas[..., 0]], axis=1)),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @property
    def points(self) -> int:
        return len(self.initial)

    def predict(self, gray: np.ndarray, box, rounded: bool = True) -> np.ndarray:
        """The landmarks of the face in ``box`` of ``gray``: :meth:`predict_many` of one face."""
        return self.predict_many([gray], [box], rounded)[0]

    def predict_many(self, grays, boxes, rounded: bool = True) -> np.ndarray:
        """The landmarks of the face in ``boxes[i]`` of ``grays[i]``, for every ``i`` at once.

        The faces go through each level together, so NumPy's per-call cost
        is paid once per level rather than once per face (in batches of sixteen
        a face takes under a third of the time it takes alone:
        ``benchmarks/teacher_steps.py``), and every face's feature pixels are
        read in one gather (:class:`_FacePixels`).
        Each tree is walked along its path only (four splits of fifteen), and
        each tree's leaves are added to every face at once, :data:`CHUNK_ROWS`
        rows at a time, in the order dlib adds them.  The arithmetic follows dlib's:
        the similarity in ``float64``, cast to ``float32``; feature pixels
        placed in ``float32`` on the current shape, mapped into the box in
        ``float64`` and rounded half up; the shape accumulated leaf after
        leaf in ``float32``.  So the rounded points are dlib's but where a
        feature pixel lands within a rounding error of a pixel's edge.

        Parameters
        ----------
        grays : sequence of ndarray
            ``uint8`` ``(H, W)`` each (sizes may differ).
        boxes : sequence of 4 numbers each
            ``(left, top, right, bottom)`` pixels, rounded to integers as dlib's
            ``rectangle`` holds them.
        rounded : bool
            Round the points half up to whole pixels, as dlib's
            ``full_object_detection`` holds them: the labels, and the person
            model trained on them, are then the same whichever predictor
            made them.

        Returns
        -------
        ndarray
            ``(n, points, 2)`` ``float64`` pixels.
        """
        n = len(grays)
        corners = np.array([[float(round(v)) for v in box] for box in boxes], np.float64).reshape(n, 4)
        origin = corners[:, None, :2]
        scale = (corners[:, 2:] - corners[:, :2])[:, None, :]
        origin_xy, scale_xy = origin.transpose(0, 2, 1), scale.transpose(0, 2, 1)  # (n, 2, 1)
        ref = self.initial.astype(np.float64)
        ref = ref - ref.mean(axis=0)
        ref_norm = float((ref * ref).sum())
        shape = np.repeat(self.initial[None], n, axis=0)  # (n, points, 2) float32
        trees, dims = len(self._rows), self.leaves.shape[-1]
        splits = 2 ** self._depth - 1
        chunk = min(trees, max(1, CHUNK_ROWS // n))
        # the shape so far, then a chunk's leaves, tree by tree: each row of the sum adds one tree's
        # leaves to every face at once
        rows = np.empty((chunk + 1, n, dims), np.float32)
        pixel_of = (np.arange(n) * self.deltas.shape[1])[:, None]  # each face's first feature pixel
        pixels = _FacePixels(grays, corners)
        step = 2 - self._nodes  # a split's index -> its children's: 2 i + step (left + 1, right + 2)
        leaf_of = self._rows - self._nodes - splits  # a depth's last index -> the leaf's row
        for level in range(len(self.leaves)):
            # the similarity taking the mean shape to each current one, least squares (as complex a z + b)
            cur = shape.astype(np.float64)
            cur -= cur.mean(axis=1, keepdims=True)
            a = ((ref * cur).sum(axis=(1, 2)) / ref_norm).astype(np.float32)[:, None, None]
            b = ((ref[:, 0] * cur[..., 1] - ref[:, 1] * cur[..., 0]).sum(axis=1) / ref_norm).astype(np.float32)[:, None, None]
            # (a dx - b dy, a dy + b dx) on each pixel's anchor, x and y in one array
            anchor = np.take(shape.transpose(0, 2, 1), self.anchors[level], axis=2)  # (n, 2, pixels)
            pos = (a * self._deltas_xy[level] + b * self._turned_xy[level] + anchor).astype(np.float64)
            pos = np.floor(pos * scale_xy + origin_xy + 0.5).astype(np.intp)
            values = pixels.read(pos[:, 0], pos[:, 1])
            # each tree walked from its root: a split's pixel difference above its threshold goes left
            flat, first, second, threshold = values.reshape(-1), self._first[level], self._second[level], \
                self._threshold[level]
            at = np.broadcast_to(self._nodes, (n, trees))  # each tree's split reached, by its index
            for _ in range(self._depth):
                left = flat[pixel_of + first[at]] - flat[pixel_of + second[at]] > threshold[at]
                at = 2 * at + step - left
            reached = np.ascontiguousarray((at + leaf_of).T)  # (trees, n) rows of the level's leaves
            # the leaves added to the shape one after another, as dlib adds them, a chunk of trees at
            # a time: the chunk's rows stay in the processor's cache between the gather and the sum
            # (mode "clip": the rows are valid, and "raise" would copy through a buffer)
            for start in range(0, trees, chunk):
                stop = min(trees, start + chunk)
                rows[0] = shape.reshape(n, dims)
                np.take(self._leaf_rows[level], reached[start:stop], axis=0, out=rows[1:stop - start + 1],
                        mode="clip")
                shape = rows[:stop - start + 1].sum(axis=0).reshape(n, -1, 2)
        points = shape.astype(np.float64) * scale + origin
        return np.floor(points + 0.5) if rounded else points


class _FacePixels:
    """The gray values at whole-pixel positions of several faces' frames, read in one gather.

    Each face's frame is cut to its box and :data:`FACE_MARGIN` box widths round it (the feature
    pixels lie on the face), the cuts laid end to end in one buffer; a position off its cut is
    read from the whole frame instead, and a position off the frame is 0, as dlib reads it.

    Convention: ``grays`` ``uint8`` ``(H, W)`` each; ``corners`` ``(n, 4)`` boxes ``(left, top,
    right, bottom)``; positions ``(n, m)`` integer columns and rows of each face's frame.
    """

    def __init__(self, grays, corners: np.ndarray):
        self.grays = grays
        cuts, origins, sizes, offsets, at = [], [], [], [], 0
        for gray, (x0, y0, x1, y1) in zip(grays, corners):
            h, w = gray.shape
            pad = FACE_MARGIN * max(x1 - x0, y1 - y0)
            a, b = int(min(max(0, x0 - pad), w)), int(min(max(0, y0 - pad), h))
            c, d = int(max(min(w, x1 + pad + 1), a)), int(max(min(h, y1 + pad + 1), b))
            cuts.append(gray[b:d, a:c].reshape(-1))
            origins.append((a, b))
            sizes.append((c - a, d - b))
            offsets.append(at)
            at += (c - a) * (d - b)
        self.buffer = np.concatenate(cuts + [np.zeros(1, np.uint8)])  # the last element: 0 for positions off a cut
        self.blank = at
        self.origin = np.array(origins, np.intp)[:, :, None]  # (n, 2, 1)
        self.size = np.array(sizes, np.intp)[:, :, None]
        self.offset = np.array(offsets, np.intp)[:, None]
        self._width, self._height = self.size[:, 0].astype(np.uintp), self.size[:, 1].astype(np.uintp)

    def read(self, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        """``float32`` values ``(n, m)`` at the columns ``ix`` and rows ``iy`` of each face's frame."""
        u, v = ix - self.origin[:, 0], iy - self.origin[:, 1]
        # a negative offset wraps to a huge unsigned one: one comparison a side
        inside = (u.astype(np.uintp) < self._width) & (v.astype(np.uintp) < self._height)
        index = np.where(inside, self.offset + v * self.size[:, 0] + u, self.blank)
        values = self.buffer[index].astype(np.float32)
        if not inside.all():
            for k in np.flatnonzero(~inside.all(axis=1)):
                off = ~inside[k]
                h, w = self.grays[k].shape
                cx, cy = ix[k, off], iy[k, off]
                on = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
                values[k, np.flatnonzero(off)[on]] = self.grays[k][cy[on], cx[on]]
        return values


#: box widths round a face's box that :class:`_FacePixels` cuts from its frame: the mean
#: shape's feature pixels reach a tenth of a box beyond it (below the chin)
FACE_MARGIN = 0.5


def _cache_paths(path: Path) -> tuple[Path, Path]:
    """The cache files for predictor ``path`` (named by its size and a hash of its first and last
    MiB): an ``.npz`` of the small arrays and an ``.npy`` of the leaves, which is memory-mapped (the
    pages of the leaves a face reaches are read as it reaches them: 65 MB would take 0.1 s)."""
    h = hashlib.sha256()
    size = path.stat().st_size
    with open(path, "rb") as f:
        h.update(f.read(1 << 20))
        f.seek(max(0, size - (1 << 20)))
        h.update(f.read())
    base = user_dir() / "cache" / f"{path.stem}-{size}-{h.hexdigest()[:16]}-{_LAYOUT}"
    return base.with_suffix(".npz"), base.parent / f"{base.name}-leaves.npy"


def load_cascade(path) -> TreeCascade:
    """The :class:`TreeCascade` of dlib predictor file ``path``, from the cache, or read and cached.

    Raises :class:`GlaamError` when the file cannot be read as a predictor
    (or, without a cache, numba is not installed).  A cache that cannot be
    written is skipped; one that cannot be read is made again.
    """
    path = Path(path)
    small, leaves = _cache_paths(path)
    if small.is_file() and leaves.is_file():
        with contextlib.suppress(OSError, ValueError, KeyError, GlaamError):
            with np.load(small, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS if k != "leaves"}
            return TreeCascade(**arrays, leaves=np.load(leaves, mmap_mode="r", allow_pickle=False))
    arrays = read_dlib_predictor(path)
    with contextlib.suppress(OSError, GlaamError):
        with atomic_path(leaves) as tmp:
            np.save(tmp, arrays["leaves"])
        with atomic_path(small) as tmp:  # written last: with it, the cache is whole
            np.savez(tmp, **{k: v for k, v in arrays.items() if k != "leaves"})
        for old in small.parent.glob(f"{path.stem}-*.np[yz]"):  # other versions' caches of this file
            if old not in (small, leaves):
                old.unlink(missing_ok=True)
    return TreeCascade(**arrays)


#: the cascades loaded in this process, by predictor file (path, size, modification time)
_LOADED: dict[tuple[str, int, int], TreeCascade] = {}


def cascade_for(path) -> TreeCascade | None:
    """:func:`load_cascade`, or ``None`` where it cannot be had (no cache and no numba, or a
    predictor of another layout): the caller then uses dlib's own predictor.

    One per predictor file and process: the teachers of a command (the labelling's, the
    tracker's starts') share its arrays and the pages of the leaves already read, where a
    second load takes 8 ms and its first face 5 ms more.
    """
    try:
        stat = Path(path).stat()
        key = (str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)
    except OSError:
        return None
    if key not in _LOADED:
        try:
            _LOADED[key] = load_cascade(path)
        except (GlaamError, OSError):
            return None
    return _LOADED[key]