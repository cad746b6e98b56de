"""Whole-array helpers of a step, in parallel: what NumPy did on one core between the passes.

A step of the 152K dam break spent about 8 % of its one-thread CPU time in NumPy on whole arrays
(the grid's bounds and sort, the permutation of every particle field, the fastest speed and
acceleration, the domain test, the collision net's count, m p / rho^2 in every Jacobi
iteration): work the second core never shared (bench/scaling.py). These do the same in `prange`
loops that each write only their own rows or chunks, with the same arithmetic as the NumPy they
replace, so every result keeps its bits; arrays shorter than PARALLEL_MIN rows stay with NumPy."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Reductions run in this many chunks, each its own maximum or count, then combined in order:
# enough for any thread count here, few enough that the combining is nothing.
CHUNKS = 64
# Below this many rows NumPy does it: waking the worker threads for a parallel loop costs more
# than a NumPy pass over a small drop's arrays (the result is the same either way). Measured
# (bench/RESULTS.md, "Two cores"): at 500 rows NumPy's gather takes 7 us and the kernel on two
# threads 17; from 2,000 rows up every kernel here beats NumPy, on one thread or two.
PARALLEL_MIN = 1024


@njit(cache=True, parallel=True)
def _take_1d(a, index):
    n = index.shape[0]
    out = np.empty(n, a.dtype)
    for i in prange(n):
        out[i] = a[index[i]]
    return out


@njit(cache=True, parallel=True)
def _take_2d(a, index):
    n, m = index.shape[0], a.shape[1]
    out = np.empty((n, m), a.dtype)
    for i in prange(n):
        k = index[i]
        for c in range(m):
            out[i, c] = a[k, c]
    return out


def take_rows(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """a[index] (contiguous) for a 1-D or 2-D array a and an integer index array (a gather)."""
    if len(index) < PARALLEL_MIN:
        return np.ascontiguousarray(a[index])
    a = np.ascontiguousarray(a)
    return _take_1d(a, index) if a.ndim == 1 else _take_2d(a, index)


@njit(cache=True, parallel=True)
def _chunk_max_norm2(a, b, with_b):
    """The largest |a_i (+ b_i)|^2 of each of CHUNKS chunks of rows; NaN wherever one is NaN."""
    n = a.shape[0]
    out = np.full(CHUNKS, -1.0)
    for k in prange(CHUNKS):
        best = -1.0
        for i in range(k * n // CHUNKS, (k + 1) * n // CHUNKS):
            if with_b:
                x, y, z = a[i, 0] + b[i, 0], a[i, 1] + b[i, 1], a[i, 2] + b[i, 2]
            else:
                x, y, z = a[i, 0], a[i, 1], a[i, 2]
            s = x * x + y * y + z * z
            if s > best or s != s:  # a NaN stays (NumPy's max propagates it)
                best = s
                if s != s:
                    break
        out[k] = best
    return out


def max_norm(a: np.ndarray, b: np.ndarray | None = None) -> float:
    """The largest norm of the rows of a (N,3), or of a + b: sqrt(max((a (+ b))**2 summed over
    the row)) as NumPy computes it, bit for bit; 0 for no rows; inf past float range, NaN if
    any row is NaN."""
    if not len(a):
        return 0.0
    if len(a) < PARALLEL_MIN:
        with np.errstate(over="ignore", invalid="ignore"):
            rows = a if b is None else a + b
            return float(np.sqrt((rows**2).sum(axis=1).max()))
    chunks = _chunk_max_norm2(a, a if b is None else b, b is not None)
    return float(np.sqrt(chunks.max()))


@njit(cache=True, inline="always")
def _lower(best, v):
    """min(best, v) that keeps a NaN once seen (as NumPy's min does)."""
    return v if (v < best or v != v) and best == best else best


@njit(cache=True, inline="always")
def _higher(best, v):
    """max(best, v) that keeps a NaN once seen (as NumPy's max does)."""
    return v if (v > best or v != v) and best == best else best


@njit(cache=True, parallel=True)
def _chunk_bounds(points):
    n = points.shape[0]
    lo = np.full((CHUNKS, 3), np.inf)
    hi = np.full((CHUNKS, 3), -np.inf)
    for k in prange(CHUNKS):
        for i in range(k * n // CHUNKS, (k + 1) * n // CHUNKS):
            for c in range(3):
                lo[k, c] = _lower(lo[k, c], points[i, c])
                hi[k, c] = _higher(hi[k, c], points[i, c])
    return lo, hi


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """points.min(axis=0), points.max(axis=0) of points (N,3), N > 0, NaN where NumPy's are."""
    if len(points) < PARALLEL_MIN:
        return points.min(axis=0), points.max(axis=0)
    lo, hi = _chunk_bounds(points)
    return lo.min(axis=0), hi.max(axis=0)


def inside_box(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which rows of x (N,3) lie strictly inside the box (lo, hi): np.all((x > lo) & (x < hi),
    axis=1) (a NaN coordinate is outside)."""
    if len(x) < PARALLEL_MIN:
        return np.all((x > lo) & (x < hi), axis=1)
    return _inside_box(x, lo, hi)


@njit(cache=True, parallel=True)
def _inside_box(x, lo, hi):
    n = x.shape[0]
    out = np.empty(n, np.bool_)
    for i in prange(n):
        ok = True
        for c in range(3):
            if not (x[i, c] > lo[c] and x[i, c] < hi[c]):
                ok = False
        out[i] = ok
    return out


@njit(cache=True, parallel=True)
def _chunk_rows_changed(a, b):
    n = a.shape[0]
    out = np.zeros(CHUNKS, np.int64)
    for k in prange(CHUNKS):
        c = 0
        for i in range(k * n // CHUNKS, (k + 1) * n // CHUNKS):
            if a[i, 0] != b[i, 0] or a[i, 1] != b[i, 1] or a[i, 2] != b[i, 2]:
                c += 1
        out[k] = c
    return out


def rows_changed(a: np.ndarray, b: np.ndarray) -> int:
    """How many rows of a and b (N,3) differ: int((a != b).any(axis=1).sum())."""
    if len(a) < PARALLEL_MIN:
        return int((a != b).any(axis=1).sum())
    return int(_chunk_rows_changed(a, b).sum())


@njit(cache=True, parallel=True)
def _over_rho2(p, rho, m):
    n = p.shape[0]
    out = np.empty(n)
    for i in prange(n):
        out[i] = m * p[i] / (rho[i] * rho[i])
    return out


def over_rho2(p: np.ndarray, rho: np.ndarray, m: float) -> np.ndarray:
    """m p / rho^2, the factor passes.sum_dij_pj gathers in every Jacobi iteration: NumPy's
    m * p / (rho * rho), the same operations in the same order (the same bits)."""
    if len(p) < PARALLEL_MIN:
        return m * p / (rho * rho)
    return _over_rho2(p, rho, m)


def warm() -> None:
    """Compile every kernel here with the argument types a bake passes (baker/warmup.py): the
    warm-up's small drop stays below PARALLEL_MIN, where NumPy does the work."""
    x = np.linspace(0.0, 1.0, 12).reshape(4, 3)
    order = np.arange(4, dtype=np.int64)[::-1].copy()
    _take_2d(x, order)
    for dtype in (np.float64, np.uint32, np.int32):  # p and age, ids, source
        _take_1d(np.zeros(4, dtype), order)
    _chunk_max_norm2(x, x, False)
    _chunk_bounds(x)
    _inside_box(x, np.zeros(3), np.ones(3))
    _chunk_rows_changed(x, x)
    _over_rho2(x[:, 0].copy(), x[:, 1] + 1.0, 1.0)
