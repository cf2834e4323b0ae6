"""Argument types shared by the subcommands (argparse ``type=`` callables).

Each raises :class:`argparse.ArgumentTypeError`, which argparse turns into a
one-line usage error with exit status 2.
"""

from __future__ import annotations

import argparse
import math
import re


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


#: The highest frame rate accepted: video containers store rates as small
#: fractions, and no camera glaam tracks from comes near it.
MAX_FPS = 1000.0


def frame_rate(text: str) -> float:
    """A frame rate in frames per second, ``0 < fps <= MAX_FPS``."""
    value = positive_float(text)
    if value > MAX_FPS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_FPS:g} frames per second, got {text}")
    return value


def non_negative_float(text: str) -> float:
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def frame_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``640x480``): even (video writers truncate odd sizes), >= 16."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 640x480, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise argparse.ArgumentTypeError(f"size must be between 16x16 and 8192x8192, got {w}x{h}")
    if w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"width and height must be even, got {w}x{h}")
    return w, h
