"""The working window: the frame cropped around the face and scaled down.

Sampling a 600-pixel face at 40x42 points aliases badly, and uploading a
whole HD frame per video frame costs more than the search itself.  So the
frame is cropped to the face's neighbourhood and, when the face is larger
than :data:`WORKING_SCALE` pixels per model unit, shrunk with area
averaging (an anti-aliasing filter) to that size.  Training and tracking
both warp from such windows, so textures look alike whatever the face's
size in the video.

Convention: ``p`` in frame pixels as in :mod:`glaam.candide.pose`; the
window's parameters are the same face in window pixels
(:func:`~glaam.candide.pose.resample_params`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from glaam.candide.pose import resample_params, unresample_params
from glaam.io.images import to_mode

#: Pixels per model unit of the working window: about twice the normalised
#: frame's horizontal sampling (31.6 px per unit), so texels are filtered.
WORKING_SCALE = 64.0
#: Half-size of the crop around the model origin, in model units (the face
#: spans x in +-0.61 and y in [-0.85, 1.06]; the margin lets the search move
#: within one window).
CROP_HALF = 1.3


def shrink(image: np.ndarray, n: int) -> np.ndarray:
    """Means of ``n x n`` blocks: pixel ``(i, j)`` averages rows ``[n i, n i + n)``, columns likewise.

    Each mean is rounded to the nearest integer, halves up: ``(s + N // 2) // N``
    for a block sum ``s`` of ``N = n^2`` pixels (:func:`block_means`, the
    reference).  Incomplete blocks at the right and bottom edges are
    dropped.  The paths, fastest first (``benchmarks/shrink.py``), each
    checked once per ``n`` on a probe with a block of every sum
    (:func:`area_rounds_to_nearest`, :func:`every_sum_probe`):

    - ``n = 2`` and odd ``n <= 7``: ``cv2.resize`` with ``INTER_AREA`` on the
      ``uint8`` crop, which rounds these means so (an odd ``N`` has no
      halves; at ``n = 2`` OpenCV's vectorised path adds 2 and shifts).  A
      gray 360x224 crop at ``n = 2`` in 6 µs, 320x240 at ``n = 3`` in 45;
    - other even ``n <= 16``: the exact sums from area resizes of a ``uint16``
      copy (:func:`area_means`), then the rounding;
    - beyond: :func:`block_means`.

    Convention: ``image`` ``(H, W)`` or ``(H, W, C)`` ``uint8``; the result
    ``(H // n, W // n[, C])`` ``uint8``, contiguous; ``n >= 1`` (1 returns
    ``image``).
    """
    if n == 1:
        return image
    h, w = (image.shape[0] // n) * n, (image.shape[1] // n) * n
    if (n == 2 or n % 2 == 1 and n <= 7) and area_rounds_to_nearest(n):
        return cv2.resize(image[:h, :w], (w // n, h // n), interpolation=cv2.INTER_AREA)
    if n % 2 == 0 and n <= 16:
        return area_means(image[:h, :w], n)
    return block_means(image[:h, :w], n)


def block_means(image: np.ndarray, n: int) -> np.ndarray:
    """:func:`shrink`'s result from the blocks' exact sums (a box filter's, unnormalised) and
    integer rounding: the reference, and the path for ``n`` the faster ones do not cover.

    Convention: ``image`` ``uint8`` ``(H, W[, C])`` with sides whole multiples
    of ``n``; the result ``(H // n, W // n[, C])`` ``uint8``.
    """
    N = n * n
    sums = cv2.boxFilter(image, cv2.CV_32S, (n, n), anchor=(0, 0), normalize=False,
                         borderType=cv2.BORDER_REPLICATE)[::n, ::n]
    return np.ascontiguousarray((sums + N // 2) // N, np.uint8)


def area_means(image: np.ndarray, n: int) -> np.ndarray:
    """:func:`shrink`'s result from area resizes of the pixels times ``n^2`` (its path for even ``n``).

    Scaled by ``N = n^2`` into ``uint16`` (``255 n^2`` fits for ``n <= 16``),
    every value is a multiple of ``N``; each factor 2 of ``n`` is then one
    halving (OpenCV's vectorised 2x2 path for ``uint16``) and the odd rest
    ``m`` one resize, and each of those area means is a whole number (four
    multiples of ``(2k)^2`` over four, ``m^2`` multiples of ``m^2`` over
    ``m^2``), so no step rounds and the last holds each block's exact sum
    ``s``.  ``convertScaleAbs`` then rounds ``s / N + b`` to the nearest, with
    ``b = (N // 2 + 1/2) / N - 1/2`` (``1 / (2 N)`` for even ``n``, 0 for odd):
    for ``s = k N + r`` that is ``k + (r + N // 2 + 1/2) / N - 1/2``, whose
    fraction lies at least ``1 / (2 N)`` from the tie at ``1/2`` (far beyond the
    float error) and above it exactly when ``r + N // 2 >= N``: ``(s + N // 2) // N``.  A 512x416 crop at ``n = 4``: 65 against 127 µs for
    one resize by 4 (``benchmarks/shrink.py --height 512 --width 416``).

    Convention: ``image`` ``uint8`` ``(H, W[, C])`` with sides whole multiples
    of ``n``, ``2 <= n <= 16``; the result ``(H // n, W // n[, C])`` ``uint8``.
    """
    N = n * n
    sums = np.multiply(image, np.uint16(N), dtype=np.uint16)
    m = n
    while m % 2 == 0:
        m //= 2
        sums = cv2.resize(sums, (sums.shape[1] // 2, sums.shape[0] // 2), interpolation=cv2.INTER_AREA)
    if m > 1:
        sums = cv2.resize(sums, (sums.shape[1] // m, sums.shape[0] // m), interpolation=cv2.INTER_AREA)
    return cv2.convertScaleAbs(sums, alpha=1.0 / N, beta=(N // 2 + 0.5) / N - 0.5)


def every_sum_probe(n: int) -> np.ndarray:
    """A ``uint8`` image ``(n, n (255 n^2 + 1))`` whose ``n x n`` blocks have the sums ``0 .. 255 n^2``, in order."""
    N = n * n
    sums = np.arange(255 * N + 1)
    rank = np.arange(N).reshape(n, n)  # block pixel k gets the extra 1 when k < s mod N
    blocks = sums[:, None, None] // N + (rank[None] < (sums % N)[:, None, None])
    return np.ascontiguousarray(blocks.transpose(1, 0, 2).reshape(n, -1), np.uint8)


@lru_cache(maxsize=None)
def area_rounds_to_nearest(n: int) -> bool:
    """Whether ``cv2.resize`` with ``INTER_AREA`` by ``1 / n`` gives :func:`block_means`'s bits for every
    block sum (in gray and in BGR, as this OpenCV computes them)."""
    probe = every_sum_probe(n)
    for image in (probe, np.ascontiguousarray(np.dstack([probe, probe[:, ::-1], probe]))):
        h, w = image.shape[:2]
        area = cv2.resize(image, (w // n, h // n), interpolation=cv2.INTER_AREA)
        if not np.array_equal(area, block_means(image, n)):
            return False
    return True


@dataclass(frozen=True)
class Window:
    """A crop ``[x0, x0 + w) x [y0, y0 + h)`` of the frame resized by ``factor``."""

    x0: int
    y0: int
    factor: float
    image: np.ndarray

    def to_window(self, p):
        return resample_params(p, self.factor, (self.x0, self.y0))

    def to_frame(self, p):
        return unresample_params(p, self.factor, (self.x0, self.y0))


def working_window(frame: np.ndarray, p, working_scale: float = WORKING_SCALE,
                   crop_half: float = CROP_HALF, mode: str | None = None, bounds=None,
                   size_step: int = 1) -> Window:
    """The window for a face at parameters ``p`` (only tx, ty and scale are read).

    The crop is ``bounds`` ``(x_min, y_min, x_max, y_max)`` frame pixels when
    given (the tracker passes the face's projected extent plus a margin),
    else the square ``crop_half * scale`` around the model origin, which holds
    the face at any pose.  The shrink factor is ``1 / n`` for a whole ``n``
    (the face ends up between half and all of ``working_scale``): area
    averaging is then a plain block mean, 10-20x faster than at fractional
    factors.

    ``mode`` (``"gray"`` or ``"rgb"``): ``frame`` is an OpenCV BGR (or gray)
    video frame and the window is wanted in that mode
    (:func:`glaam.io.images.to_mode`); only the crop is converted, never the
    whole frame.  Gray is converted before shrinking (one channel to
    filter); RGB after it, because a channel swap commutes with the block
    mean and the shrunk image has ``n^2`` times fewer pixels.  ``None``: the
    frame is already in the wanted mode.

    ``size_step``: the crop's right and bottom edges move out (within the
    frame) so that the window's width and height are whole multiples of it:
    windows then come in fewer sizes.  The blocks still start at the crop's
    corner, so every window pixel is the same.

    Convention: ``frame`` ``(H, W)`` or ``(H, W, 3)`` ``uint8``; ``p`` and
    ``bounds`` in its pixels (x right, y down, pixel centres at integers);
    the window's image ``uint8`` with the frame's channels in ``mode``.
    """
    h, w = frame.shape[:2]
    tx, ty, scale = float(p[3]), float(p[4]), float(p[5])
    if bounds is None:
        half = crop_half * max(scale, 1.0)
        bounds = (tx - half, ty - half, tx + half, ty + half)
    return cut_window(frame, window_rect(bounds, scale, (h, w), working_scale, size_step), mode)


def window_rect(bounds, scale: float, frame_shape, working_scale: float = WORKING_SCALE,
                size_step: int = 1) -> tuple[int, int, int, int, int]:
    """:func:`working_window`'s crop ``(x0, y0, x1, y1)`` and shrink ``n`` for ``bounds`` and ``scale``.

    The crop covers ``bounds`` within the frame (at least one pixel), its far
    edges moved out to whole multiples of ``size_step`` window pixels;
    ``n = ceil(scale / working_scale)``.  Plain Python on scalars: once per
    fit, where NumPy's clip costs ~10 µs (the compiled search has the same
    arithmetic, :meth:`glaam.tracking.kernel.CompiledSearch.window_rect`).

    Convention: ``bounds`` ``(x_min, y_min, x_max, y_max)`` and ``scale``
    (pixels per model unit) in the pixels of a frame of ``frame_shape``
    ``(H, W[, C])``; the crop is ``[x0, x1) x [y0, y1)``.
    """
    h, w = frame_shape[0], frame_shape[1]
    # The blocks start at the crop's corner, which follows the face: blocks on the
    # frame's own n-pixel grid instead (windows independent of the crop) were tried and
    # tracked the real clips worse (GRID lip r >= 0.85 on 7 of 11 clips against 10,
    # with the generic model retrained alike; benchmarks/real_clips.py --bootstrap)
    x0 = min(max(math.floor(bounds[0]), 0), w - 1)
    y0 = min(max(math.floor(bounds[1]), 0), h - 1)
    x1 = min(max(math.ceil(bounds[2]) + 1, x0 + 1), w)
    y1 = min(max(math.ceil(bounds[3]) + 1, y0 + 1), h)
    n = math.ceil(scale / working_scale - 1e-9)
    if size_step > 1:
        step = size_step * max(n, 1)  # frame pixels per size_step window pixels
        x1, y1 = min(x0 - (x0 - x1) // step * step, w), min(y0 - (y0 - y1) // step * step, h)
    return x0, y0, x1, y1, n


def cut_window(frame: np.ndarray, rect, mode: str | None = None) -> Window:
    """The :class:`Window` of ``frame`` for :func:`window_rect`'s ``rect`` ``(x0, y0, x1, y1, n)``:
    the crop in ``mode`` (as :func:`working_window`'s), shrunk by ``n`` where it holds two blocks.

    Convention: as :func:`working_window`'s.
    """
    x0, y0, x1, y1, n = rect
    crop = frame[y0:y1, x0:x1]
    if mode == "gray":
        crop = to_mode(crop, mode)
    factor = 1.0
    if n > 1 and min(crop.shape[:2]) >= 2 * n:
        factor = 1.0 / n
        crop = shrink(crop, n)
    if mode == "rgb":
        crop = to_mode(crop, mode)
    return Window(x0, y0, factor, np.ascontiguousarray(crop))
