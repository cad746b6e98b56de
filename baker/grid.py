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
            lo, hi = points.min(axis=0), points.max(axis=0)
        else:
            lo = hi = np.zeros(3)
        self.origin = lo - cell_size
        self.dims = (np.floor((hi - self.origin) / cell_size).astype(np.int64) + 2).clip(1)
        cells = cell_index(points, self.origin, self.cell_size, self.dims)
        self.order, self.cell_start = counting_sort(cells, int(np.prod(self.dims)))
        self.sorted_points = np.ascontiguousarray(points[self.order])


@njit(cache=True, inline="always")
def _cell_of(p, origin, cell_size, dims):
    ix = int(np.floor((p[0] - origin[0]) / cell_size))
    iy = int(np.floor((p[1] - origin[1]) / cell_size))
    iz = int(np.floor((p[2] - origin[2]) / cell_size))
    return ix, iy, iz


@njit(cache=True, parallel=True)
def count_neighbours(query, points, cell_start, origin, dims, h):
    """How many `points` lie within h of each query point (a query point itself included)."""
    n = query.shape[0]
    counts = np.zeros(n, np.int64)
    h2 = h * h
    for i in prange(n):
        ix, iy, iz = _cell_of(query[i], origin, h, dims)
        c = 0
        for ax in range(max(ix - 1, 0), min(ix + 2, dims[0])):
            for ay in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                base = (ax * dims[1] + ay) * dims[2]
                z0, z1 = max(iz - 1, 0), min(iz + 2, dims[2])
                if z0 >= z1:
                    continue
                for k in range(cell_start[base + z0], cell_start[base + z1]):
                    dx = query[i, 0] - points[k, 0]
                    dy = query[i, 1] - points[k, 1]
                    dz = query[i, 2] - points[k, 2]
                    if dx * dx + dy * dy + dz * dz <= h2:
                        c += 1
        counts[i] = c
    return counts


@njit(cache=True, parallel=True)
def fill_neighbours(query, points, cell_start, origin, dims, h, offsets, nbr, grad):
    """Indices of the neighbours within h and grad W(query_i - point_k) for each pair."""
    n = query.shape[0]
    h2 = h * h
    for i in prange(n):
        ix, iy, iz = _cell_of(query[i], origin, h, dims)
        slot = offsets[i]
        for ax in range(max(ix - 1, 0), min(ix + 2, dims[0])):
            for ay in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                base = (ax * dims[1] + ay) * dims[2]
                z0, z1 = max(iz - 1, 0), min(iz + 2, dims[2])
                if z0 >= z1:
                    continue
                for k in range(cell_start[base + z0], cell_start[base + z1]):
                    dx = query[i, 0] - points[k, 0]
                    dy = query[i, 1] - points[k, 1]
                    dz = query[i, 2] - points[k, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 <= h2:
                        f = cubic_grad_factor(np.sqrt(r2), h)
                        nbr[slot] = k
                        grad[slot, 0] = f * dx
                        grad[slot, 1] = f * dy
                        grad[slot, 2] = f * dz
                        slot += 1


class Pairs(NamedTuple):
    """CSR neighbour lists of one query set against one point set: the neighbours of query i are
    nbr[start[i]:start[i+1]] (indices into the grid's sorted points), with grad W per pair."""

    start: np.ndarray  # (n+1,) int64
    nbr: np.ndarray  # (K,) int32
    grad: np.ndarray  # (K,3) float64, grad W(query_i - point_k)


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
    fill_neighbours(
        query, grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h, start, nbr, grad
    )
    return Pairs(start, nbr, grad)
