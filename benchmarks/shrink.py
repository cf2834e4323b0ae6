"""The working window's block mean: which OpenCV path is faster for each shrink factor.

Usage::

    python benchmarks/shrink.py [--height 320] [--width 230] [--repeat 300]

Times, on a random ``uint8`` crop (gray and BGR) whose sides are whole
multiples of ``n``, the ways of taking ``n x n`` block means: a box filter
anchored at the block's corner followed by every ``n``-th pixel
(:func:`glaam.warp.window.box_means`: what ``shrink`` returns, bit for bit),
``cv2.resize`` with ``INTER_AREA`` on a ``uint16`` copy rounded as the box filter
rounds (:func:`~glaam.warp.window.area_means`, ``shrink``'s path for even
``n``: one halving per factor 2 of ``n``, then the odd rest; and the same
means in one resize by ``n``), and plain ``cv2.resize`` on the ``uint8`` crop (``shrink``'s path for
odd ``n``, where it rounds as the box filter does; for even ``n`` it rounds
ties differently: the last column).  Medians in µs.  The default crop is a face
of about 140 pixels per model unit at ``n = 3`` (the synthetic Table 1
sequence).
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from glaam.warp.window import area_means, box_means, box_rounding  # noqa: E402


def resize_area(image: np.ndarray, n: int) -> np.ndarray:
    h, w = image.shape[:2]
    return cv2.resize(image, (w // n, h // n), interpolation=cv2.INTER_AREA)


def area_means_at_once(image: np.ndarray, n: int) -> np.ndarray:
    """:func:`area_means`'s sums in one ``uint16`` resize by ``n``, the same rounding."""
    h, w = image.shape[:2]
    N = n * n
    sums = cv2.resize(np.multiply(image, np.uint16(N), dtype=np.uint16), (w // n, h // n),
                      interpolation=cv2.INTER_AREA)
    return cv2.convertScaleAbs(sums, alpha=1.0 / N, beta=box_rounding(n))


def median_us(fn, repeat: int) -> float:
    runs = timeit.repeat(fn, number=1, repeat=repeat)
    return float(np.median(runs) * 1e6)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--height", type=int, default=320)
    ap.add_argument("--width", type=int, default=230)
    ap.add_argument("--repeat", type=int, default=300)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"block means of a {args.height}x{args.width} crop, median of {args.repeat} calls, "
          f"{cv2.getNumThreads()} OpenCV threads")
    print("| n | channels | box filter (µs) | uint16 area resizes, box rounding (µs) | in one resize (µs) | same bits "
          "| uint8 resize (µs) | its means rounded differently |")
    print("|---:|---:|---:|---:|---:|---|---:|---:|")
    for n in range(2, 9):
        h, w = args.height // n * n, args.width // n * n
        for channels in (1, 3):
            shape = (h, w) if channels == 1 else (h, w, 3)
            image = rng.integers(0, 256, shape, dtype=np.uint8)
            box = box_means(image, n)
            t_box = median_us(lambda: box_means(image, n), args.repeat)
            t_area = median_us(lambda: area_means(image, n), args.repeat)
            t_once = median_us(lambda: area_means_at_once(image, n), args.repeat)
            same = "yes" if np.array_equal(area_means(image, n), box) and \
                np.array_equal(area_means_at_once(image, n), box) else "no"
            t_resize = median_us(lambda: resize_area(image, n), args.repeat)
            differ = float(np.mean(resize_area(image, n) != box))
            print(f"| {n} | {channels} | {t_box:.1f} | {t_area:.1f} | {t_once:.1f} | {same} | {t_resize:.1f} "
                  f"| {differ:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
