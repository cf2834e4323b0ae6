"""CSV rows of fixed-point numbers, formatted for a whole table at once.

Python formats a few million numbers a second, one call each, and a
tracked frame's landmarks are 226 of them.  :func:`fixed_point_rows` makes
the same text with array operations over many frames: every cell is a row
of 4-byte words (sign, groups of three digits, decimals, separator), each
word looked up in a table of the thousand three-digit groups by the group's
value, with zero bytes where a cell has no character (leading zeros, an
absent sign); one pass drops the zeros.
"""

from __future__ import annotations

import math

import numpy as np


def _digit_words() -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The groups' and the decimals' words (see :data:`_GROUPS`, :data:`_DECIMALS`), built as arrays."""
    value = np.arange(1000)
    digits = np.stack([value // 100, value // 10 % 10, value % 10], axis=1).astype(np.uint8) + ord("0")
    word = np.zeros((1000, 4), np.uint8)
    word[:, :3] = digits
    later = word.view(np.uint32).ravel().copy()
    leading = np.arange(3) < np.array([2, 1, 0])[np.searchsorted([10, 100], value, side="right")][:, None]
    word[:, :3] = np.where(leading, 0, digits)  # the zero bytes go with the rest
    first = word.view(np.uint32).ravel().copy()
    decimals = {}
    for n in range(4):
        size = 10 ** n
        word = np.zeros((size + 1, 4), np.uint8)  # the last: no number
        if n:
            word[:size, 0] = ord(".")
            word[:size, 1:1 + n] = digits[:size, 3 - n:] if n < 3 else digits
        decimals[n] = word.view(np.uint32).ravel()
    return np.concatenate([np.zeros(1000, np.uint32), first, later]), decimals


#: ``_GROUPS``: a group of three digits by its value: none (above the number's first group), its
#: first group (no leading zeros) and a later one (all three digits), at 0, 1000 and 2000 plus the
#: value; ``_DECIMALS[n]``: the point and ``n`` decimals by their value, then the empty word
_GROUPS, _DECIMALS = _digit_words()
_MINUS, _COMMA, _NEWLINE = (np.uint32(ord(c)) for c in "-,\n")
#: a cell's value times ``10**d`` at or above this has more digits than the words hold exactly
_LARGEST = 1e15


def fixed_point_rows(table: np.ndarray, decimals) -> bytes:
    """``table``'s rows as CSV lines: column ``c`` written as ``'%.{decimals[c]}f'``, empty where not finite.

    The same text as ``",".join("%.*f" % (d, v) ...)`` row by row (``-0.000``
    for a negative value that rounds to zero included) except where ``v``
    times ``10**d`` lies within a unit of float64 rounding of a half, where
    the rounding of that product decides.  A row with a value of ``10**d``
    times ``1e15`` or more is formatted by Python itself.

    Convention: ``table`` ``(M, C)`` float (``C >= 1``); ``decimals`` ``(C,)``
    integers in ``[0, 3]``; returns ASCII bytes, each row ended by ``\\n``.

    >>> fixed_point_rows(np.array([[3.0, -0.25, np.nan], [12.0, 1234.5678, 0.0]]), [0, 3, 1])
    b'3,-0.250,\\n12,1234.568,0.0\\n'
    """
    x = np.asarray(table, np.float64)
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"expected an (M, C) table with C >= 1, got shape {x.shape}")
    d = np.asarray(decimals, np.int64).reshape(-1)
    if d.shape != (x.shape[1],) or d.min() < 0 or d.max() > 3:
        raise ValueError(f"expected {x.shape[1]} decimals in [0, 3], got {decimals!r}")
    if x.shape[0] == 0:
        return b""
    finite = np.isfinite(x)
    clean = np.where(finite, x, 0.0)
    huge = (np.abs(clean) * 10.0 ** d >= _LARGEST).any(axis=1)  # beyond float64's whole numbers
    if huge.any():
        rows = fixed_point_rows(np.where(huge[:, None], np.nan, x), d).split(b"\n")
        for i in np.flatnonzero(huge):
            rows[i] = ",".join("%.*f" % (int(n), v) if math.isfinite(v) else "" for v, n in zip(x[i].tolist(), d)).encode("ascii")
        return b"\n".join(rows)
    top = float(np.abs(clean).max())
    groups = max(1, (len(str(int(top + 1))) + 2) // 3)  # of the integer digits, the widest cell's
    words = np.empty(x.shape + (groups + 3,), np.uint32)  # sign, groups, point and decimals, separator
    np.multiply(np.signbit(x) & finite, _MINUS, out=words[..., 0])
    words[..., -1] = _COMMA
    words[:, -1, -1] = _NEWLINE
    runs = np.flatnonzero(np.diff(d)) + 1
    for lo, hi in zip(np.r_[0, runs], np.r_[runs, len(d)]):  # columns with equal decimals
        n, ok, out = int(d[lo]), finite[:, lo:hi], words[:, lo:hi]
        scaled = np.abs(np.rint(clean[:, lo:hi] * 10.0 ** n))
        integer, fraction = np.divmod(scaled.astype(np.int32 if top * 10.0 ** n < 2 ** 31 else np.int64), 10 ** n)
        first = np.full(ok.shape, groups - 1, np.int32)  # the most significant group with digits
        for k in range(1, groups):
            first -= integer >= 1000 ** k
        first[~ok] = groups  # none: the cell is empty
        rest = integer
        for k in range(groups - 1, -1, -1):  # least significant group first
            rest, low = np.divmod(rest, 1000)
            low += 1000 * ((k >= first).astype(low.dtype) + (k > first))
            np.take(_GROUPS, low, out=out[..., 1 + k])
        np.take(_DECIMALS[n], np.where(ok, fraction, 10 ** n), out=out[..., 1 + groups])
    return words.tobytes().translate(None, b"\0")
