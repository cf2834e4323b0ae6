"""fixed_point_rows: the text Python's own formatting gives, for whole tables."""

from __future__ import annotations

import numpy as np
import pytest

from glaam.outputs.csvcells import fixed_point_rows


def _python_rows(table, decimals) -> bytes:
    return "".join(",".join("%.*f" % (int(d), float(v)) if np.isfinite(v) else "" for v, d in zip(row, decimals))
                   + "\n" for row in table).encode("ascii")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_tables_read_as_python_formats_them(seed):
    rng = np.random.default_rng(seed)
    m, c = 40, 25
    x = rng.normal(0.0, 10.0 ** rng.uniform(-4, 6, size=(m, c)))  # magnitudes from 1e-4 to 1e6
    x[rng.random((m, c)) < 0.05] = np.nan
    x[rng.random((m, c)) < 0.02] = np.inf
    x[rng.random((m, c)) < 0.02] = -np.inf
    x[rng.random((m, c)) < 0.03] = -0.0  # written "-0.000", as Python writes it
    x[rng.random((m, c)) < 0.03] = -1e-7
    decimals = rng.integers(0, 4, size=c)  # runs of equal decimals and single columns
    assert fixed_point_rows(x, decimals) == _python_rows(x, decimals)


def test_cells_at_the_digit_groups_edges():
    values = [0.0, 0.4, 0.5004, 9.9996, 99.9995001, 999.9996, 1000.0, 999999.9996, 1234567.891, -999.9996,
              -0.00049, 12.0]
    x = np.array(values)[:, None].repeat(4, axis=1)
    decimals = [0, 1, 2, 3]
    assert fixed_point_rows(x, decimals) == _python_rows(x, decimals)
    assert fixed_point_rows(x[:, :1], [3]).split(b"\n")[:4] == [b"0.000", b"0.400", b"0.500", b"10.000"]


def test_empty_rows_and_columns_without_numbers():
    assert fixed_point_rows(np.zeros((0, 3)), [1, 2, 3]) == b""
    assert fixed_point_rows(np.full((2, 3), np.nan), [0, 3, 3]) == b",,\n,,\n"


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="decimals"):
        fixed_point_rows(np.zeros((2, 2)), [4, 0])
    with pytest.raises(ValueError, match="decimals"):
        fixed_point_rows(np.zeros((2, 2)), [1])
    with pytest.raises(ValueError, match="shape"):
        fixed_point_rows(np.zeros(3), [1])


def test_rows_with_huge_values_are_formatted_by_python():
    x = np.array([[1.5, 2.25], [1e13, -3.0], [np.nan, -4e20], [7.0, 8.125]])
    decimals = [3, 1]
    assert fixed_point_rows(x, decimals) == _python_rows(x, decimals)
