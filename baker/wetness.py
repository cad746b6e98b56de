"""Wetness of the obstacles, for shading: per boundary particle, 1 where fluid touches it and
fading to 0 over its boundary's `drying_time` once the fluid has gone.

At every frame: a boundary particle is touched when a fluid particle lies within the support
radius h of it (`touched`, a Numba gather over the fluid's neighbour grid); a touched particle's
wetness is 1, and an untouched one's falls linearly by the frame's time over drying_time
(`dry`), reaching 0 drying_time after the fluid left. Sampled at frame times, not every step: a
splash that touches and leaves within one frame leaves no mark. The bake writes it per frame to
wetness/fluid_####.npz (baker/cache.py); the USD export maps it to the collider meshes' vertices.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from baker.grid import NeighbourGrid, cell_column, cell_of, offset


@njit(cache=True, parallel=True)
def _touched(boundary_x, fluid_sorted, cell_start, origin, dims, h):
    """Whether each boundary point has a fluid point within h (a gather: each iteration writes
    only its own point's flag)."""
    m = boundary_x.shape[0]
    out = np.zeros(m, np.bool_)
    h2 = h * h
    for i in prange(m):
        cell = cell_of(boundary_x[i], origin, h)
        hit = False
        for col in range(9):
            lo, hi = cell_column(cell, col, cell_start, dims)
            for k in range(lo, hi):
                if offset(boundary_x, i, fluid_sorted, k)[3] <= h2:
                    hit = True
                    break
            if hit:
                break
        out[i] = hit
    return out


def touched(boundary_x: np.ndarray, fluid_x: np.ndarray, h: float) -> np.ndarray:
    """(M,) bool: a fluid particle lies within h of boundary particle i."""
    boundary_x = np.ascontiguousarray(boundary_x, dtype=np.float64).reshape(-1, 3)
    if len(fluid_x) == 0 or len(boundary_x) == 0:
        return np.zeros(len(boundary_x), bool)
    grid = NeighbourGrid(fluid_x, h)
    return _touched(boundary_x, grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h)


def dry(wetness: np.ndarray, hit: np.ndarray, dt: float, drying_time: np.ndarray) -> np.ndarray:
    """The wetness dt later: 1 where `hit`, else lower by dt / drying_time (per particle), not
    below 0. float32 (M,)."""
    fading = np.maximum(wetness - dt / drying_time, 0.0)
    return np.where(hit, 1.0, fading).astype(np.float32)


class Wetness:
    """The obstacles' wetness through a bake: one value per boundary particle (boundary.npz's
    order), its boundary's drying time, and the time of the last update."""

    def __init__(self, object_index: np.ndarray, drying_times: list[float], h: float):
        self.h = float(h)
        obj = np.asarray(object_index, np.int64)
        times = np.asarray(drying_times, np.float64)
        self.drying_time = times[obj] if len(times) else np.ones(len(obj))
        self.value = np.zeros(len(obj), np.float32)
        self.t: float | None = None  # None: no frame yet, the next update starts it

    def update(self, boundary_x: np.ndarray, fluid_x: np.ndarray, t: float) -> np.ndarray:
        """The wetness at time t, boundary particles at `boundary_x` (their pose at t)."""
        hit = touched(boundary_x, fluid_x, self.h)
        dt = 0.0 if self.t is None else max(t - self.t, 0.0)
        self.value = dry(self.value, hit, dt, self.drying_time)
        self.t = t
        return self.value

    def restore(self, value: np.ndarray | None, t: float) -> None:
        """Continue from a frame's saved wetness at time t (None or a wrong size: dry)."""
        if value is not None and value.shape == self.value.shape:
            self.value = np.asarray(value, np.float32)
        self.t = t
