"""Particles to a narrow-band signed distance field on sparse voxel bricks (Numba).

Method: Zhu & Bridson 2005 ("Animating sand as a fluid"). For a voxel centre x,
    w_i = k(|x - x_i| / R),   k(s) = max(0, 1 - s^2)^3,
    xbar = sum_i w_i x_i / sum_i w_i,   phi(x) = |x - xbar| - rbar,
with R the kernel radius and rbar the (uniform) particle surface radius. phi < 0 inside.

Space is cut into bricks of 8^3 voxels aligned with OpenVDB's leaf nodes (voxel (i, j, k) has
its centre at world (i, j, k) * dx). Only bricks that particles can reach are evaluated, never a
dense grid of the domain. Brick coordinates are packed into one int64 key (21 bits an axis),
sorted, and looked up by binary search, so the set of bricks is a sorted sparse array.

Every kernel is a gather: each prange iteration (one brick, or one point) writes only its own
output, and sums particles in a fixed order (particles sorted stably by brick), so results do not
depend on the thread count.
"""

from __future__ import annotations

from collections import namedtuple

import numba as nb
import numpy as np

BRICK = 8  # voxels along a brick's edge (OpenVDB leaf node size)
_BITS = 21
_OFF = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


# ---------------------------------------------------------------- brick keys (plain NumPy)


def pack_keys(b: np.ndarray) -> np.ndarray:
    """(n, 3) int64 brick coordinates to (n,) int64 keys; key order is lexicographic (i, j, k)."""
    b = np.asarray(b, dtype=np.int64) + _OFF
    if b.size and (b.min() < 0 or b.max() > _MASK):
        raise ValueError("particles too far from the origin for the voxel size")
    return (b[:, 0] << (2 * _BITS)) | (b[:, 1] << _BITS) | b[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.int64)
    out = np.empty((keys.shape[0], 3), dtype=np.int64)
    out[:, 0] = (keys >> (2 * _BITS)) & _MASK
    out[:, 1] = (keys >> _BITS) & _MASK
    out[:, 2] = keys & _MASK
    return out - _OFF


@nb.njit(cache=True, inline="always")
def _key(bi, bj, bk):
    return ((bi + _OFF) << (2 * _BITS)) | ((bj + _OFF) << _BITS) | (bk + _OFF)


@nb.njit(cache=True, inline="always")
def _unkey(key):
    """The brick indices (bi, bj, bk) of a key: _key's inverse."""
    return (
        ((key >> (2 * _BITS)) & _MASK) - _OFF,
        ((key >> _BITS) & _MASK) - _OFF,
        (key & _MASK) - _OFF,
    )


@nb.njit(cache=True, inline="always")
def _find(keys, key):
    """Index of `key` in the sorted array `keys`, or -1."""
    i = np.searchsorted(keys, key)
    if i < keys.shape[0] and keys[i] == key:
        return i
    return -1


# A dense index of a sorted key array: brick (i, j, k) -> its position, one load instead of a
# binary search (about 90 ns a search over a frame's bricks, 27 a brick in most kernels). Made
# only where the keys' bounding box holds at most this many bricks a key (plus a floor), so a
# frame spread thin over a large domain costs no memory: it falls back to the search.
DENSE_PER_KEY = 32
DENSE_FLOOR = 1 << 16


@nb.njit(cache=True)
def dense_index(keys):
    """(lowest brick (3,), box shape (3,), positions (box volume,) int32, -1 where no key), or an
    empty positions array where the box is too sparse (DENSE_PER_KEY) or there are no keys."""
    lo = np.zeros(3, dtype=np.int64)
    shape = np.zeros(3, dtype=np.int64)
    m = keys.shape[0]
    if m == 0:
        return lo, shape, np.empty(0, dtype=np.int32)
    hi = np.zeros(3, dtype=np.int64)
    lo[0], lo[1], lo[2] = _unkey(keys[0])
    hi[:] = lo
    for q in range(1, m):
        b = _unkey(keys[q])
        for a in range(3):
            lo[a] = min(lo[a], b[a])
            hi[a] = max(hi[a], b[a])
    for a in range(3):
        shape[a] = hi[a] - lo[a] + 1
    volume = shape[0] * shape[1] * shape[2]
    if volume > DENSE_PER_KEY * m + DENSE_FLOOR:
        return lo, shape, np.empty(0, dtype=np.int32)
    table = np.full(volume, -1, dtype=np.int32)
    for q in range(m):
        bi, bj, bk = _unkey(keys[q])
        table[((bi - lo[0]) * shape[1] + (bj - lo[1])) * shape[2] + (bk - lo[2])] = q
    return lo, shape, table


@nb.njit(cache=True, inline="always")
def _lookup(index, keys, bi, bj, bk):
    """The position of brick (bi, bj, bk) in the sorted `keys` (dense_index(keys) as `index`),
    or -1: _find's answer."""
    lo, shape, table = index
    if table.shape[0] == 0:
        return _find(keys, _key(bi, bj, bk))
    i = bi - lo[0]
    j = bj - lo[1]
    k = bk - lo[2]
    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
        return -1
    return table[(i * shape[1] + j) * shape[2] + k]


class ParticleBins:
    """Particles in voxel units, sorted stably by brick, with the sorted occupied-brick keys."""

    def __init__(self, position: np.ndarray, dx: float):
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3) / dx
        b = np.floor(p / BRICK).astype(np.int64)
        keys = pack_keys(b)
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        self.order = order
        self.pos = np.ascontiguousarray(p[order])
        self.occ_keys, self.occ_start, self.occ_count = np.unique(
            keys, return_index=True, return_counts=True
        )
        self.occ_start = self.occ_start.astype(np.int64)
        self.occ_count = self.occ_count.astype(np.int64)

    def candidate_bricks(self, reach: int) -> np.ndarray:
        """Sorted keys of every brick within `reach` bricks (Chebyshev) of an occupied one,
        by `reach` dilations of one brick, so the work follows the band's size."""
        keys = self.occ_keys
        r = np.arange(-1, 2)
        off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
        for _ in range(reach):
            b = unpack_keys(keys)
            keys = np.unique(pack_keys((b[:, None, :] + off[None, :, :]).reshape(-1, 3)))
        return keys


def lattice_weight_sum(spacing: float, radius: float) -> float:
    """The kernel weight sum at a particle inside a cubic lattice of the given spacing."""
    n = int(np.ceil(radius / spacing))
    g = np.arange(-n, n + 1) * spacing
    d2 = (np.stack(np.meshgrid(g, g, g, indexing="ij"), -1) ** 2).sum(-1)
    return float((np.clip(1.0 - d2 / radius**2, 0.0, None) ** 3).sum())


# ---------------------------------------------------------------- Numba kernels


# The constants of zb_bricks, one bundle: kernel radius and surface radius in voxels, the voxel
# size (m), the clamp on phi (m) and the reach in bricks of a particle's kernel.
ZbConstants = namedtuple("ZbConstants", "radius_v rbar_v dx clamp reach")


@nb.njit(cache=True, inline="always")
def _reach(p, half):
    """The voxel rows a = 0..7 with (a - p)^2 < half^2 (p relative to the brick), as a range's
    (first, last): those a kernel of half-width `half` centred at p can touch."""
    return max(0, int(np.ceil(p - half))), min(BRICK - 1, int(np.floor(p + half)))


# wide: scalars, not a tuple, so that Numba keeps them in registers in the innermost loop
@nb.njit(cache=True, inline="always")
def _add_particle(sums, px, py, pz, vx, vy, vz, radius, inv_r2):
    """Add one particle (brick-relative voxel units) to a brick's sums (7, 64, 8): weight, the
    weighted position and the weighted vector. Only the rows (i, j) its kernel reaches are
    visited (the disc of the sphere on the brick's i, j face: a third of the brick's rows, on
    average, for a particle of the 27 bricks around); along k a row is taken whole,
    branch-free, so the innermost loop vectorises (bounding k as well measured 2.3x slower).
    Rows left out would add exact zeros: the sums are the same bits."""
    i0, i1 = _reach(px, radius)
    for i in range(i0, i1 + 1):
        ci = 1.0 - (i - px) * (i - px) * inv_r2
        if ci <= 0.0:
            continue
        j0, j1 = _reach(py, radius * np.sqrt(ci))
        for j in range(j0, j1 + 1):
            c = ci - (j - py) * (j - py) * inv_r2
            if c <= 0.0:
                continue
            row = i * BRICK + j
            for k in range(BRICK):
                t = max(c - (k - pz) * (k - pz) * inv_r2, 0.0)
                w = t * t * t
                sums[0, row, k] += w
                sums[1, row, k] += w * px
                sums[2, row, k] += w * py
                sums[3, row, k] += w * pz
                sums[4, row, k] += w * vx
                sums[5, row, k] += w * vy
                sums[6, row, k] += w * vz


@nb.njit(cache=True, inline="always")
def _brick_sums(bi, bj, bk, particles, index, val, k):
    """The sums (7, 64, 8) of every particle within k.reach bricks of brick (bi, bj, bk); a
    particle whose kernel misses the brick's box of voxel centres is skipped (about half of
    those in the 27 bricks around, at a kernel radius of one brick)."""
    occ_keys, occ_start, occ_count, pos = particles
    sums = np.zeros((7, BRICK * BRICK, BRICK))
    radius = k.radius_v
    inv_r2 = 1.0 / (radius * radius)
    top = BRICK - 1.0
    for di in range(-k.reach, k.reach + 1):
        for dj in range(-k.reach, k.reach + 1):
            for dk in range(-k.reach, k.reach + 1):
                o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                if o < 0:
                    continue
                for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                    px = pos[p, 0] - bi * BRICK
                    py = pos[p, 1] - bj * BRICK
                    pz = pos[p, 2] - bk * BRICK
                    ex = max(0.0, -px, px - top)
                    ey = max(0.0, -py, py - top)
                    ez = max(0.0, -pz, pz - top)
                    if ex * ex + ey * ey + ez * ez >= radius * radius:
                        continue
                    _add_particle(sums, px, py, pz, val[p, 0], val[p, 1], val[p, 2], radius, inv_r2)
    return sums


@nb.njit(cache=True, parallel=True, fastmath=True)
def zb_bricks(brick_keys, particles, val, k):
    """Zhu-Bridson phi (world units, clamped to [-k.clamp, k.clamp]) on every voxel of every
    brick, and the kernel-weighted mean of the per-particle vectors `val` (N, 3) (the velocity)
    on the voxels that a particle reaches (0 elsewhere).

    particles: (occ_keys, occ_start, occ_count, pos) of ParticleBins, pos in voxel units sorted
    by brick; k: ZbConstants. Returns phi (M, 8, 8, 8) float32, mean (M, 8, 8, 8, 3) float32 and
    sign flags (M, 2) bool: a voxel < 0, a voxel >= 0.
    """
    m = brick_keys.shape[0]
    phi = np.empty((m, BRICK, BRICK, BRICK), dtype=np.float32)
    mean = np.zeros((m, BRICK, BRICK, BRICK, 3), dtype=np.float32)
    flags = np.zeros((m, 2), dtype=np.bool_)
    index = dense_index(particles[0])
    for q in nb.prange(m):
        key = brick_keys[q]
        bi, bj, bk = _unkey(key)
        s = _brick_sums(bi, bj, bk, particles, index, val, k)
        neg = False
        pos_ = False
        for i in range(BRICK):
            for j in range(BRICK):
                row = i * BRICK + j
                for c in range(BRICK):
                    w = s[0, row, c]
                    v = k.clamp
                    if w > 0.0:
                        ex = i - s[1, row, c] / w
                        ey = j - s[2, row, c] / w
                        ez = c - s[3, row, c] / w
                        v = (np.sqrt(ex * ex + ey * ey + ez * ez) - k.rbar_v) * k.dx
                        v = min(k.clamp, max(-k.clamp, v))
                        for d in range(3):
                            mean[q, i, j, c, d] = s[4 + d, row, c] / w
                    neg = neg or v < 0.0
                    pos_ = pos_ or v >= 0.0
                    phi[q, i, j, c] = v
        flags[q, 0] = neg
        flags[q, 1] = pos_
    return phi, mean, flags


@nb.njit(cache=True, parallel=True, fastmath=True)
def particle_weights(occ_keys, occ_start, occ_count, pos, radius_v):
    """Per particle (sorted order): the kernel weight sum over all particles (itself included)
    and the distance from the particle to its neighbours' weighted mean (voxels). (N, 2).
    One prange iteration per occupied brick, writing the rows of that brick's particles."""
    n = pos.shape[0]
    out = np.zeros((n, 2))
    inv_r2 = 1.0 / (radius_v * radius_v)
    reach = int(np.ceil(radius_v / BRICK))
    span = 2 * reach + 1
    index = dense_index(occ_keys)
    for b in nb.prange(occ_keys.shape[0]):
        key = occ_keys[b]
        bi, bj, bk = _unkey(key)
        nbrs = np.empty(span * span * span, dtype=np.int64)
        nn = 0
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                for dk in range(-reach, reach + 1):
                    o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                    if o >= 0:
                        nbrs[nn] = o
                        nn += 1
        for q in range(occ_start[b], occ_start[b] + occ_count[b]):
            x = pos[q, 0]
            y = pos[q, 1]
            z = pos[q, 2]
            sw = 0.0
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for t_ in range(nn):
                o = nbrs[t_]
                for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                    ex = pos[p, 0] - x
                    ey = pos[p, 1] - y
                    ez = pos[p, 2] - z
                    t = max(1.0 - (ex * ex + ey * ey + ez * ez) * inv_r2, 0.0)
                    w = t * t * t
                    sw += w
                    s0 += w * ex
                    s1 += w * ey
                    s2 += w * ez
            out[q, 0] = sw
            out[q, 1] = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2) / sw
    return out


@nb.njit(cache=True, parallel=True)
def deep_bricks(brick_keys, occ_keys, occ_surface, reach):
    """Bricks whose neighbours within `reach` bricks are all occupied by particles, none of them
    a surface particle (occ_surface: per occupied brick). Their voxels are more than a kernel
    radius from every surface particle: inside the liquid, left to signedFloodFill. (M,) bool."""
    m = brick_keys.shape[0]
    deep = np.zeros(m, dtype=np.bool_)
    index = dense_index(occ_keys)
    for q in nb.prange(m):
        key = brick_keys[q]
        bi, bj, bk = _unkey(key)
        ok = True
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                for dk in range(-reach, reach + 1):
                    o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                    if o < 0 or occ_surface[o]:
                        ok = False
        deep[q] = ok
    return deep


@nb.njit(cache=True, parallel=True)
def band_bricks(brick_keys, flags):
    """Bricks whose 27-neighbourhood holds both a negative and a non-negative voxel (a brick
    missing from `brick_keys` counts as outside, non-negative). Returns (M,) bool."""
    m = brick_keys.shape[0]
    keep = np.zeros(m, dtype=np.bool_)
    index = dense_index(brick_keys)
    for q in nb.prange(m):
        key = brick_keys[q]
        bi, bj, bk = _unkey(key)
        neg = False
        pos_ = False
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    o = _lookup(index, brick_keys, bi + di, bj + dj, bk + dk)
                    if o < 0:
                        pos_ = True
                    else:
                        neg = neg or flags[o, 0]
                        pos_ = pos_ or flags[o, 1]
        keep[q] = neg and pos_
    return keep


@nb.njit(cache=True, parallel=True)
def neighbour_table(brick_keys):
    """The index of each brick's 27 neighbours (itself included; di, dj, dk in -1..1, k
    fastest), -1 where none. (M, 27) int64. Built once a frame: the band's kernels read their
    neighbourhoods through it instead of 27 binary searches a brick and pass (a quarter of a
    redistancing pass's time)."""
    m = brick_keys.shape[0]
    out = np.empty((m, 27), dtype=np.int64)
    index = dense_index(brick_keys)
    for q in nb.prange(m):
        key = brick_keys[q]
        bi, bj, bk = _unkey(key)
        t = 0
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    out[q, t] = _lookup(index, brick_keys, bi + di, bj + dj, bk + dk)
                    t += 1
    return out


@nb.njit(cache=True)
def _neighbourhood(table, phi, q, pad):
    """Brick q's values (M, 8, 8, 8) with `pad` voxels around it from the neighbouring bricks
    (table: neighbour_table): (8 + 2 pad)^3 float32, NaN where the neighbour brick is missing."""
    size = BRICK + 2 * pad
    blk = np.full((size, size, size), np.nan, dtype=np.float32)
    t = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                o = table[q, t]
                t += 1
                if o < 0:
                    continue
                for i in range(max(0, -pad - BRICK * di), min(BRICK, size - pad - BRICK * di)):
                    for j in range(max(0, -pad - BRICK * dj), min(BRICK, size - pad - BRICK * dj)):
                        for k in range(
                            max(0, -pad - BRICK * dk), min(BRICK, size - pad - BRICK * dk)
                        ):
                            blk[
                                i + pad + BRICK * di, j + pad + BRICK * dj, k + pad + BRICK * dk
                            ] = phi[o, i, j, k]
    return blk


@nb.njit(cache=True, parallel=True)
def normalise_band(table, phi, band, clamp, dx):
    """phi / |grad phi| on the band's voxels (central differences, one-sided where a neighbour
    brick is missing), clamped to [-clamp, clamp]; other voxels unchanged. (M, 8, 8, 8).
    table: the bricks' neighbour_table."""
    m = table.shape[0]
    out = phi.copy()
    for q in nb.prange(m):
        blk = _neighbourhood(table, phi, q, 1)
        for i in range(BRICK):
            for j in range(BRICK):
                for k in range(BRICK):
                    if not band[q, i, j, k]:
                        continue
                    c = blk[i + 1, j + 1, k + 1]
                    g2 = 0.0
                    for axis in range(3):
                        if axis == 0:
                            lo = blk[i, j + 1, k + 1]
                            hi = blk[i + 2, j + 1, k + 1]
                        elif axis == 1:
                            lo = blk[i + 1, j, k + 1]
                            hi = blk[i + 1, j + 2, k + 1]
                        else:
                            lo = blk[i + 1, j + 1, k]
                            hi = blk[i + 1, j + 1, k + 2]
                        if not np.isnan(lo) and not np.isnan(hi):
                            d = 0.5 * (hi - lo)
                        elif not np.isnan(hi):
                            d = hi - c
                        elif not np.isnan(lo):
                            d = c - lo
                        else:
                            d = 0.0
                        g2 += d * d
                    g = np.sqrt(g2) / dx
                    if g > 0.25:
                        out[q, i, j, k] = min(clamp, max(-clamp, c / g))
    return out


@nb.njit(cache=True, parallel=True)
def fill_off_band(values, band, fill):
    """In place: values (M, V, C) = fill wherever band (M, V) is False."""
    for q in nb.prange(values.shape[0]):
        for v in range(values.shape[1]):
            if not band[q, v]:
                for c in range(values.shape[2]):
                    values[q, v, c] = fill


@nb.njit(cache=True, parallel=True)
def trilinear_bricks(points, brick_keys, values):
    """Trilinear interpolation of brick values (M, 8, 8, 8, C) at points (P, 3) in voxel units
    (voxel centres at integers); corners in bricks missing from `brick_keys` are left out and
    the weights renormalised (0 where all eight are missing). (P, C) float32."""
    n = points.shape[0]
    nc = values.shape[4]
    out = np.zeros((n, nc), dtype=np.float32)
    index = dense_index(brick_keys)
    for q in nb.prange(n):
        x = points[q, 0]
        y = points[q, 1]
        z = points[q, 2]
        i0 = int(np.floor(x))
        j0 = int(np.floor(y))
        k0 = int(np.floor(z))
        fx = x - i0
        fy = y - j0
        fz = z - k0
        acc = np.zeros(nc)
        wsum = 0.0
        last_key = -1
        o = -1
        for c in range(8):
            ci = i0 + (c >> 2)
            cj = j0 + ((c >> 1) & 1)
            ck = k0 + (c & 1)
            w = (fx if c >> 2 else 1.0 - fx) * (fy if (c >> 1) & 1 else 1.0 - fy)
            w *= fz if c & 1 else 1.0 - fz
            key = _key(ci // BRICK, cj // BRICK, ck // BRICK)
            if key != last_key:  # the eight corners mostly share a brick
                o = _lookup(index, brick_keys, ci // BRICK, cj // BRICK, ck // BRICK)
                last_key = key
            if o < 0 or w == 0.0:
                continue
            wsum += w
            for d in range(nc):
                acc[d] += w * values[o, ci % BRICK, cj % BRICK, ck % BRICK, d]
        if wsum > 0.0:
            for d in range(nc):
                out[q, d] = acc[d] / wsum
    return out


@nb.njit(cache=True)
def compact_rows(values, rows):
    """values[rows] in place, for increasing `rows`: row r takes row rows[r], and the first
    len(rows) rows are returned as a view. Serial, each row read before it is written over; no
    new array, whose fresh pages (68 MB for a frame's velocities) would cost more to fault in
    than the copy itself."""
    for r in range(rows.shape[0]):
        src = rows[r]
        if src != r:
            values[r] = values[src]
    return values[: rows.shape[0]]


@nb.njit(cache=True)
def mesh_volume(vertices, faces):
    """Signed volume of a closed triangle mesh, summed in face order (serial: the same bits for
    any thread count)."""
    vol = 0.0
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        ax, ay, az = float(vertices[a, 0]), float(vertices[a, 1]), float(vertices[a, 2])
        bx, by, bz = float(vertices[b, 0]), float(vertices[b, 1]), float(vertices[b, 2])
        cx, cy, cz = float(vertices[c, 0]), float(vertices[c, 1]), float(vertices[c, 2])
        vol += ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    return vol / 6.0


# nogil: surface.py runs this, nearest_particles and point_means_nearest in a thread while OpenVDB,
# which holds Python's lock, builds the velocity grid and writes the file.
@nb.njit(cache=True, parallel=True, fastmath=True, nogil=True)
def point_means(points, occ_keys, occ_start, occ_count, pos, val, radius_v):
    """The kernel-weighted mean of the per-particle values `val` (N, C) at each of `points`
    (P, 3), both in voxel units, with Zhu-Bridson's kernel k(s) = max(0, 1 - s^2)^3 of radius
    `radius_v`: the mean zb_bricks takes at voxel centres, taken at the points themselves (the
    mesh's vertices). 0 where no particle reaches. (P, C) float32; a gather over the particles'
    bricks, in their fixed order."""
    n = points.shape[0]
    nc = val.shape[1]
    out = np.zeros((n, nc), dtype=np.float32)
    inv_r2 = 1.0 / (radius_v * radius_v)
    reach = int(np.ceil(radius_v / BRICK))
    index = dense_index(occ_keys)
    for q in nb.prange(n):
        x = points[q, 0]
        y = points[q, 1]
        z = points[q, 2]
        bi = int(np.floor(x / BRICK))
        bj = int(np.floor(y / BRICK))
        bk = int(np.floor(z / BRICK))
        acc = np.zeros(nc)
        wsum = 0.0
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                for dk in range(-reach, reach + 1):
                    o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                    if o < 0:
                        continue
                    for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                        ex = pos[p, 0] - x
                        ey = pos[p, 1] - y
                        ez = pos[p, 2] - z
                        t = 1.0 - (ex * ex + ey * ey + ez * ez) * inv_r2
                        if t <= 0.0:
                            continue
                        w = t * t * t
                        wsum += w
                        for d in range(nc):
                            acc[d] += w * val[p, d]
        if wsum > 0.0:
            for d in range(nc):
                out[q, d] = acc[d] / wsum
    return out


@nb.njit(cache=True, parallel=True, nogil=True)
def nearest_particles(points, occ_keys, occ_start, occ_count, pos):
    """Each point's nearest particle (P, 3 and pos in voxel units, pos sorted by brick): its
    index in the sorted order (the first of equals), searched in the 27 bricks around the point,
    and whether that is certain: the nearest lies no further than the searched cube's nearest
    face (else -1 / False: the caller asks a tree). A gather, replacing a k-d tree's build and
    query over a frame (about 5x its cost)."""
    n = points.shape[0]
    best = np.full(n, -1, dtype=np.int64)
    certain = np.zeros(n, dtype=np.bool_)
    index = dense_index(occ_keys)
    for q in nb.prange(n):
        x = points[q, 0]
        y = points[q, 1]
        z = points[q, 2]
        bi = int(np.floor(x / BRICK))
        bj = int(np.floor(y / BRICK))
        bk = int(np.floor(z / BRICK))
        d2 = np.inf
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                    if o < 0:
                        continue
                    for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                        ex = pos[p, 0] - x
                        ey = pos[p, 1] - y
                        ez = pos[p, 2] - z
                        e = ex * ex + ey * ey + ez * ez
                        if e < d2:
                            d2 = e
                            best[q] = p
        margin = min(
            x - (bi - 1) * BRICK,
            (bi + 2) * BRICK - x,
            y - (bj - 1) * BRICK,
            (bj + 2) * BRICK - y,
            z - (bk - 1) * BRICK,
            (bk + 2) * BRICK - z,
        )
        certain[q] = best[q] >= 0 and d2 <= margin * margin
    return best, certain


@nb.njit(cache=True, parallel=True, fastmath=True, nogil=True)
def point_means_nearest(points, occ_keys, occ_start, occ_count, pos, val, radius_v):
    """point_means and nearest_particles in one pass over the particles of each point's bricks
    (the vertex attributes need both; one pass measured 0.13 s against 0.195 s for the two, on a
    frame's 331K vertices): the same sums in the same order, so the same bits (the nearest is
    searched in the 27 bricks around the point, in nearest_particles' order, and d2 starts finite
    as fastmath assumes). Returns (means (P, C) float32, best (P,), certain (P,))."""
    n = points.shape[0]
    nc = val.shape[1]
    out = np.zeros((n, nc), dtype=np.float32)
    best = np.full(n, -1, dtype=np.int64)
    certain = np.zeros(n, dtype=np.bool_)
    inv_r2 = 1.0 / (radius_v * radius_v)
    reach = max(1, int(np.ceil(radius_v / BRICK)))
    index = dense_index(occ_keys)
    for q in nb.prange(n):
        x = points[q, 0]
        y = points[q, 1]
        z = points[q, 2]
        bi = int(np.floor(x / BRICK))
        bj = int(np.floor(y / BRICK))
        bk = int(np.floor(z / BRICK))
        acc = np.zeros(nc)
        wsum = 0.0
        d2 = 1e300
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                for dk in range(-reach, reach + 1):
                    o = _lookup(index, occ_keys, bi + di, bj + dj, bk + dk)
                    if o < 0:
                        continue
                    near = abs(di) <= 1 and abs(dj) <= 1 and abs(dk) <= 1
                    for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                        ex = pos[p, 0] - x
                        ey = pos[p, 1] - y
                        ez = pos[p, 2] - z
                        e = ex * ex + ey * ey + ez * ez
                        if near and e < d2:
                            d2 = e
                            best[q] = p
                        t = 1.0 - e * inv_r2
                        if t <= 0.0:
                            continue
                        w = t * t * t
                        wsum += w
                        for d in range(nc):
                            acc[d] += w * val[p, d]
        if wsum > 0.0:
            for d in range(nc):
                out[q, d] = acc[d] / wsum
        margin = min(
            x - (bi - 1) * BRICK,
            (bi + 2) * BRICK - x,
            y - (bj - 1) * BRICK,
            (bj + 2) * BRICK - y,
            z - (bk - 1) * BRICK,
            (bk + 2) * BRICK - z,
        )
        certain[q] = best[q] >= 0 and d2 <= margin * margin
    return out, best, certain
