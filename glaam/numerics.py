"""Numeric helpers every layer may use."""

from __future__ import annotations

import numpy as np


def median(values, axis: int | None = None):
    """``np.median(values, axis)``: the same numbers, without loading ``numpy.ma``.

    NumPy's median checks its result for a masked array, which imports
    ``numpy.ma`` on its first call: 12 ms of a command that needs nothing
    else of it.  Here the middle of the sorted values, the mean of the two
    middle ones for an even count (as NumPy takes it), NaN where a value is.

    Convention: ``values`` array-like; ``axis`` ``None`` (all values) or an
    axis; returns a float (``axis=None``) or an array without ``axis``, in
    the values' floating dtype (``float64`` for integers).

    >>> median([3.0, 1.0, 2.0, 10.0]), median([[1, 5], [3, 7], [2, 9]], axis=0).tolist()
    (2.5, [2.0, 7.0])
    """
    a = np.asarray(values)
    a = a.astype(np.float64) if not np.issubdtype(a.dtype, np.floating) else a
    if axis is None:
        a, axis = a.ravel(), 0
    a = np.sort(a, axis=axis)
    n = a.shape[axis]
    if n == 0:
        raise ValueError("median of an empty sequence")
    middle = np.take(a, n // 2, axis=axis)
    if n % 2 == 0:
        middle = (np.take(a, n // 2 - 1, axis=axis) + middle) / a.dtype.type(2)
    # sorting puts NaN last: one there means the slice has one
    middle = np.where(np.isnan(np.take(a, n - 1, axis=axis)), np.nan, middle).astype(a.dtype)
    return float(middle) if middle.ndim == 0 else middle
