"""The parallel whole-array helpers (baker/arrays.py) give NumPy's results bit for bit: they
replace NumPy in the step, whose bakes must not change."""

from __future__ import annotations

import numpy as np
import pytest

from baker import arrays


@pytest.fixture(params=["parallel", "numpy"])
def path(request, monkeypatch):
    """Each helper both ways: its prange kernels (every length) and NumPy (short arrays)."""
    monkeypatch.setattr(arrays, "PARALLEL_MIN", 0 if request.param == "parallel" else 10**9)
    return request.param


@pytest.fixture(scope="module")
def rows():
    rng = np.random.default_rng(3)
    # Magnitudes over decades, and a count that no chunking divides evenly.
    return rng.normal(size=(1003, 3)) * rng.uniform(1e-3, 1e3, (1003, 1))


def test_take_rows_is_numpy_fancy_indexing(rows, path):
    order = np.random.default_rng(4).permutation(len(rows))
    np.testing.assert_array_equal(arrays.take_rows(rows, order), rows[order])
    for a in (
        rows[:, 0].copy(),
        np.arange(len(rows), dtype=np.uint32),
        np.ones(len(rows), np.int32),
    ):
        got = arrays.take_rows(a, order)
        assert got.dtype == a.dtype
        np.testing.assert_array_equal(got, a[order])


def test_max_norm_is_numpys_figure(rows, path):
    other = rows[::-1].copy()
    assert arrays.max_norm(rows) == float(np.sqrt((rows**2).sum(axis=1).max()))
    assert arrays.max_norm(rows, other) == float(np.sqrt(((rows + other) ** 2).sum(axis=1).max()))
    assert arrays.max_norm(rows[:5]) == float(np.sqrt((rows[:5] ** 2).sum(axis=1).max()))
    assert arrays.max_norm(np.zeros((0, 3))) == 0.0
    big = rows.copy()
    big[500] = 1e300  # past float range: inf, as the stability check expects
    assert arrays.max_norm(big) == np.inf
    bad = rows.copy()
    for where in (0, 777, 1002):
        bad[:] = rows
        bad[where, 1] = np.nan  # a blown-up state reads NaN wherever it is
        assert np.isnan(arrays.max_norm(bad))


def test_bounds_inside_box_and_rows_changed(rows, path):
    lo, hi = arrays.bounds(rows)
    np.testing.assert_array_equal(lo, rows.min(axis=0))
    np.testing.assert_array_equal(hi, rows.max(axis=0))
    bad = rows.copy()
    bad[10, 2] = np.nan
    lo, hi = arrays.bounds(bad)
    assert np.isnan(lo[2]) and np.isnan(hi[2]) and np.isfinite(lo[:2]).all()
    box = (np.array([-50.0, -60.0, -70.0]), np.array([40.0, 80.0, 90.0]))
    bad[11] = box[1]  # on the box: outside, as NumPy's strict test says
    want = np.all((bad > box[0]) & (bad < box[1]), axis=1)
    np.testing.assert_array_equal(arrays.inside_box(bad, *box), want)
    moved = rows.copy()
    moved[[3, 500, 1002], [0, 1, 2]] += 1.0
    assert arrays.rows_changed(moved, rows) == 3
    assert arrays.rows_changed(rows[:0], rows[:0]) == 0


def test_over_rho2_is_numpys(rows, path):
    rng = np.random.default_rng(5)
    p = np.abs(rows[:, 0]) * 1e3
    rho = rng.uniform(950.0, 1050.0, len(p))
    m = 0.001234
    np.testing.assert_array_equal(arrays.over_rho2(p, rho, m), m * p / (rho * rho))
