"""The level set's narrow band as distances that OpenVDB's own checks accept (Numba).

Zhu-Bridson's phi divided by its gradient's norm (sdf.normalise_band) is a distance only on the
voxels of the zero crossing: further from the surface it saturates (inside) or is clamped. So
only the crossing voxels keep it, and the band is rebuilt from them:

1. redistance: every other voxel takes the first-order upwind solution of |grad phi| = 1 from its
   neighbours on its own side (Jacobi passes of the fast-marching update, gathered, until no
   voxel changes), capped at the background;
2. trim: voxels EDGE_VOXELS (HALF_WIDTH - 1/2) or more from the surface are left inactive at
   +-background, so no active voxel holds a value at the background;
3. check: OpenVDB's CheckEikonal (tools/Diagnostics.h: fifth-order WENO differences, Godunov's
   norm, |grad phi|^2 within [0.5, 1.5] on every active voxel of the zero crossing) on the
   crossing voxels; a voxel outside a slightly narrower range takes one reinitialisation step
   phi -= tau dx sign(phi) (|grad phi| - 1) (Sussman, Smereka & Osher 1994), which moves it
   towards the range (through zero where no value on its side can reach it: a feature thinner
   than the grid resolves), and the band is rebuilt from the new crossing.

Every kernel is a gather over a list of bricks (indices into sdf's sorted sparse bricks): each
prange iteration reads its brick's neighbourhood and writes only its own row of the result, so
that after the first round only the bricks near a change are redone. A voxel in a brick missing
from the keys is taken at the background, on the side of the voxel that reads it (such bricks
hold one sign throughout: sdf.band_bricks).
"""

from __future__ import annotations

from collections import namedtuple

import numba as nb
import numpy as np

from meshing.sdf import BRICK, _neighbourhood, neighbour_table
from meshing.vdb import HALF_WIDTH

# OpenVDB's CheckEikonal range for |grad phi|^2 (tools::checkLevelSet, its ninth test).
EIKONAL_RANGE = (0.5, 1.5)
# A crossing voxel is stepped when it is this close to either end: one float32 rounding of
# OpenVDB's own evaluation must not turn a voxel that passes here into one that fails there.
EIKONAL_MARGIN = 0.02
REINIT_STEP = 0.5  # tau in voxels: the largest stable step of the first-order scheme (CFL 1/2)
REPAIR_ROUNDS = 8  # rebuilds with stepped crossing voxels; the demo's frames need at most one
REDISTANCE_PASSES = 24  # Jacobi passes at most; the demo's bands settle within 8
REDISTANCE_TOL = 1e-3  # voxels: a pass that moves no voxel by this much ends the redistancing
# The band's half width: a half voxel short of the background, so that no active voxel holds a
# value at the background (what a reader takes for a clamped value, not a distance).
EDGE_VOXELS = HALF_WIDTH - 0.5

# The constants of the band kernels, one bundle: voxel size (m), background (m, the grid's
# float32), the band's edge (m: voxels this far from the surface or more are left inactive),
# the redistancing's tolerance (m), the eikonal check's range with its margin (|grad phi|^2)
# and the step tau (voxels).
BandConstants = namedtuple("BandConstants", "dx background edge tol lo hi tau")


def constants(dx: float, background: float) -> BandConstants:
    lo, hi = EIKONAL_RANGE
    return BandConstants(
        float(dx),
        float(np.float32(background)),
        EDGE_VOXELS * float(dx),
        REDISTANCE_TOL * float(dx),
        lo + EIKONAL_MARGIN,
        hi - EIKONAL_MARGIN,
        REINIT_STEP,
    )


@nb.njit(cache=True, inline="always")
def _other_side(v, n):
    """Whether neighbour n is across the surface from v (a NaN, a missing brick, never is)."""
    return n < 0.0 if v > 0.0 else n > 0.0


@nb.njit(cache=True, parallel=True)
def crossing_mask(table, phi, which):
    """OpenVDB's zero crossing (math::WenoStencil::zeroCrossing) on the bricks `which`: a voxel
    > 0 with a 6-neighbour < 0, or a voxel <= 0 with a 6-neighbour > 0. (len(which), 8, 8, 8).
    table: the bricks' neighbour_table (meshing/sdf.py), as for every kernel here."""
    out = np.zeros((which.shape[0], BRICK, BRICK, BRICK), dtype=np.bool_)
    for r in nb.prange(which.shape[0]):
        b = _neighbourhood(table, phi, which[r], 1)
        for i in range(1, BRICK + 1):
            for j in range(1, BRICK + 1):
                for k in range(1, BRICK + 1):
                    v = b[i, j, k]
                    out[r, i - 1, j - 1, k - 1] = (
                        _other_side(v, b[i - 1, j, k])
                        or _other_side(v, b[i + 1, j, k])
                        or _other_side(v, b[i, j - 1, k])
                        or _other_side(v, b[i, j + 1, k])
                        or _other_side(v, b[i, j, k - 1])
                        or _other_side(v, b[i, j, k + 1])
                    )
    return out


@nb.njit(cache=True, inline="always")
def _side_min(a, b, s, cap):
    """The nearer to the surface of two neighbours on side s (+1 outside, -1 inside), as a
    distance; `cap` when neither is on that side or known."""
    out = cap
    if not np.isnan(a) and s * a >= 0.0:
        out = min(out, s * a)
    if not np.isnan(b) and s * b >= 0.0:
        out = min(out, s * b)
    return out


@nb.njit(cache=True, inline="always")
def _upwind_solve(m0, m1, m2, h):
    """The smallest d with sum over axes of max(d - m_axis, 0)^2 = h^2 (the fast-marching
    update), from the axes' nearer neighbour distances."""
    a = min(m0, m1, m2)
    c = max(m0, m1, m2)
    b = m0 + m1 + m2 - a - c
    d = a + h
    if d > b:
        s = a + b
        d = 0.5 * (s + np.sqrt(max(s * s - 2.0 * (a * a + b * b - h * h), 0.0)))
        if d > c:
            s = a + b + c
            d = (s + np.sqrt(max(s * s - 3.0 * (a * a + b * b + c * c - h * h), 0.0))) / 3.0
    return d


@nb.njit(cache=True, parallel=True)
def redistance_pass(table, phi, fixed, which, k):
    """One Jacobi pass over the bricks `which`: every voxel not `fixed` takes the upwind distance
    from its neighbours on its own side (capped at k.edge), with its sign (> 0 outside). Returns
    (their new values (len(which), 8, 8, 8) float32, the most a voxel of each moved (m))."""
    out = np.empty((which.shape[0], BRICK, BRICK, BRICK), dtype=np.float32)
    moves = np.zeros(which.shape[0], dtype=np.float64)
    for r in nb.prange(which.shape[0]):
        q = which[r]
        blk = _neighbourhood(table, phi, q, 1)
        moved = 0.0
        for i in range(1, BRICK + 1):
            for j in range(1, BRICK + 1):
                for c in range(1, BRICK + 1):
                    v = blk[i, j, c]
                    d = v
                    if not fixed[q, i - 1, j - 1, c - 1]:
                        s = 1.0 if v > 0.0 else -1.0
                        m0 = _side_min(blk[i - 1, j, c], blk[i + 1, j, c], s, k.edge)
                        m1 = _side_min(blk[i, j - 1, c], blk[i, j + 1, c], s, k.edge)
                        m2 = _side_min(blk[i, j, c - 1], blk[i, j, c + 1], s, k.edge)
                        near = min(m0, m1, m2)
                        e = (
                            k.edge
                            if near >= k.edge
                            else min(k.edge, _upwind_solve(m0, m1, m2, k.dx))
                        )
                        d = np.float32(s * e)
                        moved = max(moved, abs(d - v))
                    out[r, i - 1, j - 1, c - 1] = d
        moves[r] = moved
    return out, moves


@nb.njit(cache=True, parallel=True)
def spread(table, flags):
    """Bricks with a flagged brick among their 27 neighbours (neighbour_table). (M,) bool."""
    m = table.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    for q in nb.prange(m):
        for t in range(27):
            o = table[q, t]
            if o >= 0 and flags[o]:
                out[q] = True
    return out


@nb.njit(cache=True, inline="always")
def _weno5(v1, v2, v3, v4, v5, scale2):
    """OpenVDB's math::WENO5 (FiniteDifference.h): the fifth-order WENO interpolation of five
    one-sided differences, in double precision as it computes them."""
    c = 13.0 / 12.0
    eps = 1.0e-6 * scale2
    a1 = 0.1 / (c * (v1 - 2 * v2 + v3) ** 2 + 0.25 * (v1 - 4 * v2 + 3.0 * v3) ** 2 + eps) ** 2
    a2 = 0.6 / (c * (v2 - 2 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2 + eps) ** 2
    a3 = 0.3 / (c * (v3 - 2 * v4 + v5) ** 2 + 0.25 * (3.0 * v3 - 4 * v4 + v5) ** 2 + eps) ** 2
    num = a1 * (2.0 * v1 - 7.0 * v2 + 11.0 * v3)
    num += a2 * (5.0 * v3 - v2 + 2.0 * v4)
    num += a3 * (2.0 * v3 + 5.0 * v4 - v5)
    return num / (6.0 * (a1 + a2 + a3))


@nb.njit(cache=True, inline="always")
def _axis_term(line, outside, scale2):
    """Godunov's term of one axis from the seven values along it (centre at 3): the squared
    upwind WENO derivative (math::GodunovsNormSqrd)."""
    d = np.empty(6, dtype=np.float64)
    for t in range(6):
        d[t] = line[t + 1] - line[t]  # float32 differences, as OpenVDB takes them
    dm = _weno5(d[0], d[1], d[2], d[3], d[4], scale2)
    dp = _weno5(d[5], d[4], d[3], d[2], d[1], scale2)
    if outside:
        return max(max(dm, 0.0) ** 2, min(dp, 0.0) ** 2)
    return max(min(dm, 0.0) ** 2, max(dp, 0.0) ** 2)


@nb.njit(cache=True, inline="always")
def _norm_sq_grad(blk, i, j, c, k):
    """|grad phi|^2 at blk[i, j, c] as math::WenoStencil::normSqGrad computes it; a missing value
    reads as the background on the centre's side."""
    v = blk[i, j, c]
    outside = v > 0.0
    fill = k.background if outside else -k.background
    line = np.empty(7, dtype=np.float32)
    total = 0.0
    for axis in range(3):
        for t in range(7):
            o = t - 3
            if axis == 0:
                x = blk[i + o, j, c]
            elif axis == 1:
                x = blk[i, j + o, c]
            else:
                x = blk[i, j, c + o]
            line[t] = fill if np.isnan(x) else x
        total += _axis_term(line, outside, k.dx * k.dx)
    return total / (k.dx * k.dx)


@nb.njit(cache=True, parallel=True)
def eikonal_step(table, phi, crossing, which, k):
    """OpenVDB's CheckEikonal on the crossing voxels of the bricks `which`, and one
    reinitialisation step on those outside [k.lo, k.hi]: (their stepped values (len(which), 8,
    8, 8) float32, counts (len(which), 2): voxels outside OpenVDB's own range, voxels stepped)."""
    out = np.empty((which.shape[0], BRICK, BRICK, BRICK), dtype=np.float32)
    counts = np.zeros((which.shape[0], 2), dtype=np.int64)
    lo, hi = EIKONAL_RANGE
    for r in nb.prange(which.shape[0]):
        q = which[r]
        blk = _neighbourhood(table, phi, q, 3)
        for i in range(BRICK):
            for j in range(BRICK):
                for c in range(BRICK):
                    v = phi[q, i, j, c]
                    out[r, i, j, c] = v
                    if not crossing[q, i, j, c]:
                        continue
                    g2 = _norm_sq_grad(blk, i + 3, j + 3, c + 3, k)
                    if g2 < lo or g2 > hi:
                        counts[r, 0] += 1
                    if g2 < k.lo or g2 > k.hi:
                        counts[r, 1] += 1
                        s = 1.0 if v > 0.0 else -1.0
                        out[r, i, j, c] = v - k.tau * k.dx * s * (np.sqrt(g2) - 1.0)
    return out, counts


def redistance(bricks, phi: np.ndarray, fixed: np.ndarray, k: BandConstants, dirty):
    """Every voxel not `fixed` at the upwind distance from the fixed ones, capped at k.edge, signs
    kept (phi is updated in place); passes start on the `dirty` bricks and follow the changes.
    phi's other voxels are the starting guess: the band's edge (from above: each pass only
    lowers a value, down to the distance) or the last solution, for fixed values that have moved
    since in `dirty` bricks. bricks: (keys, their neighbour_table). Returns the bricks whose
    values a pass changed."""
    keys, table = bricks
    touched = np.zeros(len(keys), dtype=np.bool_)
    for _ in range(REDISTANCE_PASSES):
        which = np.flatnonzero(dirty)
        new, moves = redistance_pass(table, phi, fixed, which, k)
        touched[which[moves > 0]] = True
        phi[which] = new
        if not (moves >= k.tol).any():
            break
        flags = np.zeros(len(keys), dtype=np.bool_)
        flags[which[moves >= k.tol]] = True
        dirty = spread(table, flags)
    return touched


def trim(phi: np.ndarray, crossing: np.ndarray, k: BandConstants):
    """(phi with voxels off the band at +-background, the band): the crossing and every voxel
    nearer the surface than k.edge."""
    band = crossing | (np.abs(phi) < np.float32(k.edge))
    side = np.where(phi > 0, np.float32(k.background), np.float32(-k.background))
    return np.where(band, phi, side), band


def narrow_band(keys: np.ndarray, phi: np.ndarray, k: BandConstants, table=None):
    """From phi whose crossing voxels hold distances (M, 8, 8, 8) float32 m: (phi on the band and
    +-background off it, the band (M, 8, 8, 8) bool, stats: rounds, stepped voxels, and the
    crossing voxels OpenVDB's eikonal check still fails). table: the keys' neighbour_table,
    when the caller has it."""
    n = len(keys)
    every = np.arange(n)
    bricks = (keys, neighbour_table(keys) if table is None else table)
    crossing = crossing_mask(bricks[1], phi, every)
    dist = np.where(crossing, phi, np.where(phi > 0, np.float32(k.edge), np.float32(-k.edge)))
    redistance(bricks, dist, crossing, k, np.ones(n, dtype=np.bool_))
    out, band = trim(dist, crossing, k)
    # The check reads only crossing voxels: a brick without one is left as it is (a third of
    # a frame's bricks).
    which = np.flatnonzero(crossing.reshape(n, -1).any(1))
    counts, stepped = np.zeros((n, 2), dtype=np.int64), 0
    for rounds in range(1, REPAIR_ROUNDS + 1):
        new, counts[which] = eikonal_step(table, out, crossing, which, k)
        failing, to_step = (int(x) for x in counts.sum(0))
        if to_step == 0 or rounds == REPAIR_ROUNDS:
            break
        stepped += to_step
        which = _rebuild_near_steps(bricks, (dist, out, crossing, band), new, which, k)
    return out, band, {"band_rounds": rounds, "stepped": stepped, "eikonal_failures": failing}


def _rebuild_near_steps(bricks, state, new, which, k: BandConstants) -> np.ndarray:
    """Take the stepped values of the bricks `which` (new), redo the crossing, the distances and
    the trim (state: dist, out, crossing, band, updated in place) of the bricks near them, and
    return the bricks whose eikonal check must be redone (every one within a stencil's reach of
    a change)."""
    dist, out, crossing, band = state
    keys, table = bricks
    moved = np.zeros(len(keys), dtype=np.bool_)
    moved[which[(new != out[which]).reshape(len(which), -1).any(1)]] = True
    near = np.flatnonzero(spread(table, moved))
    # The last distances, on the sides the step left every voxel on, are the next start.
    stepped = out.copy()
    stepped[which] = new
    crossing[near] = crossing_mask(table, stepped, near)
    side = np.where(stepped[near] > 0, np.abs(dist[near]), -np.abs(dist[near]))
    dist[near] = np.where(crossing[near], stepped[near], side)
    touched = redistance(bricks, dist, crossing, k, spread(table, moved))
    redo = np.flatnonzero(spread(table, touched | moved))
    out[redo], band[redo] = trim(dist[redo], crossing[redo], k)
    return redo
