"""The working window's block mean: which OpenCV path is faster for each shrink factor.

Usage::

    python benchmarks/shrink.py [--height 320] [--width 230] [--repeat 300]

Times, on a random ``uint8`` crop (gray and BGR) whose sides are whole
multiples of ``n``, the ways of taking ``n x n`` block means rounded to
nearest, halves up (what :func:`glaam.warp.window.shrink` returns): the
blocks' exact sums from an unnormalised box filter, then integer rounding
(:func:`~glaam.warp.window.block_means`, the reference); the sums from area
resizes of a ``uint16`` copy, then the rounding (:func:`~glaam.warp.window.area_means`:
one halving per factor 2 of ``n``, then the odd rest; and the same sums in
one resize by ``n``); and plain ``cv2.resize`` on the ``uint8`` crop, with
the share of its means that differ from the reference (none at ``n = 2`` and
odd ``n``, where ``shrink`` takes it; at larger even ``n`` OpenCV rounds
halves to even).  Medians in µs.  The default crop is a face of about 140
pixels per model unit at ``n = 3`` (the synthetic Table 1 sequence).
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

from glaam.warp.window import area_means, block_means  # noqa: E402


def resize_area(image: np.ndarray, n: int) -> np.ndarray:
    h, w = image.shape[:2]
    return cv2.resize(image, (w // n, h // n), interpolation=cv2.INTER_AREA)


def area_means_at_once(image: np.ndarray, n: int) -> np.ndarray:
    """:func:`area_means`'s sums in one ``uint16`` resize by ``n``, the same rounding."""
    h, w = image.shape[:2]
    N = n * n
    sums = cv2.resize(np.multiply(image, np.uint16(N), dtype=np.uint16), (w // n, h // n),
                      interpolation=cv2.INTER_AREA)
    return cv2.convertScaleAbs(sums, alpha=1.0 / N, beta=(N // 2 + 0.5) / N - 0.5)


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
    print("| n | channels | box-filter sums (µs) | uint16 area resizes (µs) | in one resize (µs) | same bits "
          "| uint8 resize (µs) | its means rounded differently |")
    print("|---:|---:|---:|---:|---:|---|---:|---:|")
    for n in range(2, 9):
        h, w = args.height // n * n, args.width // n * n
        for channels in (1, 3):
            shape = (h, w) if channels == 1 else (h, w, 3)
            image = rng.integers(0, 256, shape, dtype=np.uint8)
            reference = block_means(image, n)
            t_box = median_us(lambda: block_means(image, n), args.repeat)
            t_area = median_us(lambda: area_means(image, n), args.repeat)
            t_once = median_us(lambda: area_means_at_once(image, n), args.repeat)
            same = "yes" if np.array_equal(area_means(image, n), reference) and \
                np.array_equal(area_means_at_once(image, n), reference) else "no"
            t_resize = median_us(lambda: resize_area(image, n), args.repeat)
            differ = float(np.mean(resize_area(image, n) != reference))
            print(f"| {n} | {channels} | {t_box:.1f} | {t_area:.1f} | {t_once:.1f} | {same} | {t_resize:.1f} "
                  f"| {differ:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
