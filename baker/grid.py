"""Uniform-grid neighbour search with cell size h, built by a counting sort.

`NeighbourGrid` sorts points into cells (stable, so the order is deterministic); `neighbour_pairs`
builds per-particle lists (count, prefix sum, fill) once a step, with the kernel gradient of each
pair, and every pass of the step reads them. Cells are scanned in a fixed order and points within
a cell by index, so sums over neighbours are the same on every run and thread count.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from baker.arrays import bounds, take_rows
from baker.kernels import cubic_grad_factor


@njit(cache=True, parallel=True)
def cell_index(points, origin, cell_size, dims):
    n = points.shape[0]
    out = np.empty(n, np.int64)
    for i in prange(n):
        ix = int((points[i, 0] - origin[0]) / cell_size)
        iy = int((points[i, 1] - origin[1]) / cell_size)
        iz = int((points[i, 2] - origin[2]) / cell_size)
        out[i] = (ix * dims[1] + iy) * dims[2] + iz
    return out


@njit(cache=True)
def counting_sort(cells, n_cells):
    """Stable order of points by cell, and cell_start (n_cells + 1) into that order."""
    start = np.zeros(n_cells + 1, np.int64)
    for c in cells:
        start[c + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(cells.shape[0], np.int64)
    for i in range(cells.shape[0]):
        c = cells[i]
        order[fill[c]] = i
        fill[c] += 1
    return order, start


class NeighbourGrid:
    """Points sorted into cells of size `cell_size` over their bounding box (padded by one cell)."""

    def __init__(self, points: np.ndarray, cell_size: float):
        points = np.ascontiguousarray(points, dtype=np.float64)
        self.cell_size = float(cell_size)
        if len(points):
            lo, hi = bounds(points)  # in parallel, as the sorted copy below
        else:
            lo = hi = np.zeros(3)
        self.origin = lo - cell_size
        self.dims = (np.floor((hi - self.origin) / cell_size).astype(np.int64) + 2).clip(1)
        cells = cell_index(points, self.origin, self.cell_size, self.dims)
        self.order, self.cell_start = counting_sort(cells, int(np.prod(self.dims)))
        self.sorted_points = take_rows(points, self.order)


@njit(cache=True, inline="always")
def cell_of(p, origin, cell_size):
    """The integer cell (ix, iy, iz) of point p (cells may lie outside the grid)."""
    ix = int(np.floor((p[0] - origin[0]) / cell_size))
    iy = int(np.floor((p[1] - origin[1]) / cell_size))
    iz = int(np.floor((p[2] - origin[2]) / cell_size))
    return ix, iy, iz


@njit(cache=True, inline="always")
def cell_column(cell, c, cell_start, dims):
    """Column c (0-8) of the 27 cells around `cell`: the range [lo, hi) of sorted points in the
    cells (ix - 1 + c // 3, iy - 1 + c % 3, iz - 1 .. iz + 1) that lie in the grid (empty where
    none does). Every neighbour scan is this, for c in range(9): cells in a fixed order, points
    within a cell by index, so sums over neighbours never change order."""
    ix, iy, iz = cell
    ax = ix - 1 + c // 3
    ay = iy - 1 + c % 3
    z0, z1 = max(iz - 1, 0), min(iz + 2, dims[2])
    if ax < 0 or ax >= dims[0] or ay < 0 or ay >= dims[1] or z0 >= z1:
        return 0, 0
    base = (ax * dims[1] + ay) * dims[2]
    return cell_start[base + z0], cell_start[base + z1]


@njit(cache=True, inline="always")
def offset(a, i, b, k):
    """a[i] - b[k] as (dx, dy, dz) and its squared length."""
    dx = a[i, 0] - b[k, 0]
    dy = a[i, 1] - b[k, 1]
    dz = a[i, 2] - b[k, 2]
    return dx, dy, dz, dx * dx + dy * dy + dz * dz


class Pairs(NamedTuple):
    """CSR neighbour lists of one query set against one point set: the neighbours of query i are
    nbr[start[i]:start[i+1]] (indices into the grid's sorted points), with grad W per pair."""

    start: np.ndarray  # (n+1,) int64
    nbr: np.ndarray  # (K,) int32
    grad: np.ndarray  # (K,3) float64, grad W(query_i - point_k)


@njit(cache=True, parallel=True)
def count_neighbours(query, points, cell_start, origin, dims, h):
    """How many `points` lie within h of each query point (a query point itself included)."""
    n = query.shape[0]
    counts = np.zeros(n, np.int64)
    h2 = h * h
    for i in prange(n):
        cell = cell_of(query[i], origin, h)
        c = 0
        for col in range(9):
            lo, hi = cell_column(cell, col, cell_start, dims)
            for k in range(lo, hi):
                if offset(query, i, points, k)[3] <= h2:
                    c += 1
        counts[i] = c
    return counts


@njit(cache=True, parallel=True)
def fill_neighbours(query, points, cell_start, origin, dims, h, out):
    """Fill `out` (Pairs whose start is the prefix sum of count_neighbours): the indices of the
    neighbours within h and grad W(query_i - point_k) for each pair."""
    offsets, nbr, grad = out
    n = query.shape[0]
    h2 = h * h
    for i in prange(n):
        cell = cell_of(query[i], origin, h)
        slot = offsets[i]
        for col in range(9):
            lo, hi = cell_column(cell, col, cell_start, dims)
            for k in range(lo, hi):
                dx, dy, dz, r2 = offset(query, i, points, k)
                if r2 <= h2:
                    f = cubic_grad_factor(np.sqrt(r2), h)
                    nbr[slot] = k
                    grad[slot, 0] = f * dx
                    grad[slot, 1] = f * dy
                    grad[slot, 2] = f * dz
                    slot += 1


class Neighbours(NamedTuple):
    """The lists every pass of a step reads: fluid-fluid and fluid-boundary pairs.

    Numba takes this tuple as one argument; a pass unpacks the arrays before its prange loop
    (parallel loops cannot index arrays held inside a tuple argument)."""

    ff: Pairs
    fb: Pairs


def neighbour_pairs(query: np.ndarray, grid: NeighbourGrid, h: float) -> Pairs:
    """Lists of the grid points within h of each query point (count, prefix sum, fill)."""
    n = len(query)
    if grid.sorted_points.shape[0] == 0 or n == 0:
        return Pairs(np.zeros(n + 1, np.int64), np.zeros(0, np.int32), np.zeros((0, 3)))
    counts = count_neighbours(query, grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h)
    start = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    total = int(start[-1])
    nbr = np.empty(total, np.int32)
    grad = np.empty((total, 3))
    pairs = Pairs(start, nbr, grad)
    fill_neighbours(query, grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h, pairs)
    return pairs
