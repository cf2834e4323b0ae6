"""glaam.numerics.median: NumPy's median, without numpy.ma."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from glaam.numerics import median


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_median_reads_as_numpys(dtype):
    rng = np.random.default_rng(7)
    for _ in range(300):
        x = (rng.normal(size=tuple(rng.integers(1, 8, size=rng.integers(1, 3)))) * 100).astype(dtype)
        if rng.random() < 0.15:
            x.flat[rng.integers(x.size)] = np.nan
        for axis in (None, *range(x.ndim)):
            want, got = np.asarray(np.median(x, axis=axis)), np.asarray(median(x, axis=axis))
            assert got.shape == want.shape
            assert np.array_equal(np.isnan(got), np.isnan(want))
            # both halve the sum of the same two middle values: at most that sum's rounding apart
            ok = ~np.isnan(want)
            np.testing.assert_array_max_ulp(got[ok].astype(dtype), want[ok].astype(dtype), maxulp=1)


def test_median_of_integers_and_lists():
    assert median([4, 1, 3, 2]) == 2.5 and isinstance(median([4, 1, 3, 2]), float)
    assert median([[1, 2], [5, 8], [3, 4]], axis=0).tolist() == [3.0, 4.0]
    with pytest.raises(ValueError, match="empty"):
        median([])


def test_median_leaves_numpy_ma_unloaded():
    code = "import sys, glaam.numerics as n; n.median([1.0, 3.0]); print('numpy.ma' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
