"""Anisotropic kernels for the level set (Yu & Turk 2013, "Reconstructing surfaces of
particle-based fluids using anisotropic kernels", ACM TOG 32(1)), on the same sparse bricks as
meshing/sdf.py's Zhu-Bridson field.

Per particle i, with the neighbourhood radius r_i = 2h (h: the kernel radius, 4 r):
    w_ij = 1 - (|x_i - x_j| / r_i)^3  for |x_i - x_j| < r_i          (their isotropic weight)
    x_i^w = sum_j w_ij x_j / sum_j w_ij                               (weighted mean)
    C_i = sum_j w_ij (x_j - x_i^w)(x_j - x_i^w)^T / sum_j w_ij        (weighted covariance)
    C_i = R diag(s1, s2, s3) R^T, s1 >= s2 >= s3                      (eigh = SVD: C symmetric)
    S~ = k_s diag(s1, max(s2, s1/k_r), max(s3, s1/k_r))  if N_i > N_eps, else k_n I
         (here each eigenvalue of the first then clipped to [S_MIN, S_MAX])
    G_i = (1/h) R S~^-1 R^T
    xbar_i = (1 - lambda) x_i + lambda x_i^w                          (Laplacian smoothing)
and the field is the density
    rho(x) = sum_j det(G_j) P(|G_j (x - xbar_j)|^2),   P(q) = max(0, 1 - q)^3,
the same polynomial as Zhu-Bridson's kernel, support |G (x - xbar)| < 1 (h for an interior
particle). phi = (iso - rho / rho0) L with rho0 the density inside the rest lattice; iso and L
are calibrated on a flat lattice surface (`calibration`) so that a flat surface lies half a
spacing beyond the outermost layer, as the particle volume says, and phi reads as a distance
there; meshing/surface.py's band then rebuilds exact distances from the zero crossing.

Where this departs from the paper (docs/method.md says why): k_s is not their 1400 but one over
the rest lattice's covariance eigenvalue, so an interior particle's kernel is exactly the
isotropic one (their 1400 is that number in their units); the scaled eigenvalues of a particle
with enough neighbours are clipped to [S_MIN, S_MAX] = [1, 2]: stretched along a surface, never
squeezed across it, and with a bounded reach; the iso level is calibrated for each lambda so
that smoothing does not shrink bulk liquid; lambda is SMOOTHING, 0, by default (their 0.9-1.0
thins sheets two layers thick by a particle radius a side).

Every kernel is a gather, as in meshing/sdf.py: a prange iteration (an occupied brick, a brick
of voxels, a point) writes only its own outputs and sums particles in their fixed sorted order.
"""

from __future__ import annotations

import functools
from collections import namedtuple

import numba as nb
import numpy as np

from meshing.sdf import BRICK, ParticleBins, _find, _key, _unkey, pack_keys, unpack_keys

METHOD = "yu-turk-2013"
NEIGHBOURHOOD = 2.0  # r_i = 2 h, the paper's covariance radius
K_R = 4.0  # the largest ratio of a kernel's axes (the paper's k_r)
K_N = 0.5  # an isolated particle's kernel: S~ = k_n I, so G = I / (k_n h), support k_n h
N_EPS = 25  # neighbours (the particle itself not counted) a particle needs to be anisotropic
# The scaled eigenvalues are capped here: a particle on a filament or at the tip of a sheet has a
# covariance along it up to 5/3 of a full ball's (a uniform line against a uniform ball), and a
# cap keeps the reach of the brick gather (and its cost) bounded where neighbourhoods are odd.
S_MAX = 2.0
# ... and floored at 1, the isotropic kernel's: a kernel is stretched along the surface, never
# squeezed across it. The paper's squeezed kernels (down to S~ = 1/k_r of the largest) put a flat
# surface in their tails, where the field ripples with the particles' positions, and split liquid
# two layers thick into two (measured in bench/RESULTS.md, "Anisotropic kernels").
S_MIN = 1.0
# lambda of the centres' smoothing (Settings.centre_smoothing, `capilla mesh --centre-smoothing`).
# The paper's 0.9-1.0 pulls every surface particle inwards by most of its neighbourhood's offset
# (about a spacing on a flat surface). The calibration moves the iso level so that bulk liquid
# keeps its volume, and smoothing then gives smoother drops, but liquid two layers thick has
# both layers pulled to its middle and thins by about lambda x 1.2 r a side (measured in
# bench/RESULTS.md, "Anisotropic kernels"). Off by default.
SMOOTHING = 0.0

# The constants of density_bricks, one bundle: the iso level (a fraction of rho0), rho0 (the
# rest lattice's density, voxel units), L (m per unit of rho / rho0), the clamp on phi (m) and the
# reach in bricks of the widest kernel.
AnisoConstants = namedtuple("AnisoConstants", "iso rho0 length clamp reach")


# ---------------------------------------------------------------- Numba kernels


@nb.njit(cache=True, inline="always")
def yu_turk_weight(d2, inv_radius):
    """The paper's isotropic weight 1 - (d / r_i)^3 inside r_i, 0 outside (d2 = d^2)."""
    s = np.sqrt(d2) * inv_radius
    return 1.0 - s * s * s if s < 1.0 else 0.0


@nb.njit(cache=True, inline="always")
def _brick_neighbours(occ_keys, bi, bj, bk, reach):
    """The occupied bricks within `reach` bricks of (bi, bj, bk), in key-scan order."""
    span = 2 * reach + 1
    nbrs = np.empty(span * span * span, dtype=np.int64)
    nn = 0
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            for dk in range(-reach, reach + 1):
                o = _find(occ_keys, _key(bi + di, bj + dj, bk + dk))
                if o >= 0:
                    nbrs[nn] = o
                    nn += 1
    return nbrs[:nn]


@nb.njit(cache=True, parallel=True)
def neighbour_moments(occ_keys, occ_start, occ_count, pos, radius_v):
    """Per particle (sorted order), over the particles within radius_v (itself included, weight
    1): the weighted mean's offset from the particle (3), the weighted covariance about that
    mean (6: xx yy zz xy xz yz) and the number of neighbours, itself not counted. (N, 10),
    voxel units. One prange iteration per occupied brick, writing its particles' rows."""
    n = pos.shape[0]
    out = np.zeros((n, 10))
    inv_r = 1.0 / radius_v
    reach = int(np.ceil(radius_v / BRICK))
    for b in nb.prange(occ_keys.shape[0]):
        bi, bj, bk = _unkey(occ_keys[b])
        nbrs = _brick_neighbours(occ_keys, bi, bj, bk, reach)
        for q in range(occ_start[b], occ_start[b] + occ_count[b]):
            s = np.zeros(10)  # weight, 3 first moments, 6 second moments
            count = 0
            for o in nbrs:
                for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                    ex = pos[p, 0] - pos[q, 0]
                    ey = pos[p, 1] - pos[q, 1]
                    ez = pos[p, 2] - pos[q, 2]
                    d2 = ex * ex + ey * ey + ez * ez
                    w = yu_turk_weight(d2, inv_r)
                    if w <= 0.0:
                        continue
                    if p != q:
                        count += 1
                    s[0] += w
                    s[1] += w * ex
                    s[2] += w * ey
                    s[3] += w * ez
                    s[4] += w * ex * ex
                    s[5] += w * ey * ey
                    s[6] += w * ez * ez
                    s[7] += w * ex * ey
                    s[8] += w * ex * ez
                    s[9] += w * ey * ez
            mx, my, mz = s[1] / s[0], s[2] / s[0], s[3] / s[0]
            out[q, 0], out[q, 1], out[q, 2] = mx, my, mz
            out[q, 3] = s[4] / s[0] - mx * mx
            out[q, 4] = s[5] / s[0] - my * my
            out[q, 5] = s[6] / s[0] - mz * mz
            out[q, 6] = s[7] / s[0] - mx * my
            out[q, 7] = s[8] / s[0] - mx * mz
            out[q, 8] = s[9] / s[0] - my * mz
            out[q, 9] = count
    return out


@nb.njit(cache=True, inline="always")
def kernel_weight(e, dx, dy, dz):
    """det(G) P(|G d|^2) for an ellipsoid row e (kernel_ellipsoids: M = G^T G as xx yy zz xy xz yz,
    det G, half-extents) and the offset d from its centre."""
    q = (
        e[0] * dx * dx
        + e[1] * dy * dy
        + e[2] * dz * dz
        + 2.0 * (e[3] * dx * dy + e[4] * dx * dz + e[5] * dy * dz)
    )
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    return e[6] * t * t * t


@nb.njit(cache=True, inline="always")
def _add_ellipsoid(sums, cx, cy, cz, e, vx, vy, vz):
    """Add one kernel (centre brick-relative, voxel units) to a brick's sums (4, 8, 8, 8):
    density and the density-weighted vector. Along each row of voxels (i, j) the support is the
    chord where q(dz) = a + b dz + m_zz dz^2 < 1, so the innermost loop runs over that chord
    only, branch-free (kernel_weight's value, the same q in another order)."""
    i0 = max(0, int(np.ceil(cx - e[7])))
    i1 = min(BRICK - 1, int(np.floor(cx + e[7])))
    j0 = max(0, int(np.ceil(cy - e[8])))
    j1 = min(BRICK - 1, int(np.floor(cy + e[8])))
    czz = e[2]
    for i in range(i0, i1 + 1):
        dx = i - cx
        for j in range(j0, j1 + 1):
            dy = j - cy
            a = e[0] * dx * dx + e[1] * dy * dy + 2.0 * e[3] * dx * dy
            b = 2.0 * (e[4] * dx + e[5] * dy)
            disc = b * b - 4.0 * czz * (a - 1.0)
            if disc <= 0.0:
                continue
            root = np.sqrt(disc)
            k0 = max(0, int(np.ceil(cz + (-b - root) / (2.0 * czz))))
            k1 = min(BRICK - 1, int(np.floor(cz + (-b + root) / (2.0 * czz))))
            for k in range(k0, k1 + 1):
                dz = k - cz
                t = max(1.0 - (a + dz * (b + czz * dz)), 0.0)
                w = e[6] * t * t * t
                sums[0, i, j, k] += w
                sums[1, i, j, k] += w * vx
                sums[2, i, j, k] += w * vy
                sums[3, i, j, k] += w * vz


@nb.njit(cache=True, inline="always")
def _reaches(ext, di, dj, dk):
    """Whether a brick whose kernels reach `ext` (3,) voxels at most along the axes can touch
    the brick (di, dj, dk) bricks away: the gap between them is (|d| - 1) bricks an axis."""
    return (
        ext[0] > (abs(di) - 1) * BRICK
        and ext[1] > (abs(dj) - 1) * BRICK
        and ext[2] > (abs(dk) - 1) * BRICK
    )


@nb.njit(cache=True, parallel=True, fastmath=True)
def density_bricks(brick_keys, particles, ell, val, k):
    """phi = (iso - rho / rho0) L (m, clamped to [-k.clamp, k.clamp]) on every voxel of every
    brick, and the density-weighted mean of `val` (N, 3) (the velocity) where a kernel reaches
    (0 elsewhere). particles: (occ_keys, occ_start, occ_count, pos) of the centres'
    ParticleBins (voxel units) and each occupied brick's largest half-extents (occ_extents);
    ell (N, 10): kernel_ellipsoids' rows in the same order; k: AnisoConstants. Returns phi
    (M, 8, 8, 8) float32, mean (M, 8, 8, 8, 3) float32 and sign flags (M, 2): a voxel < 0, a
    voxel >= 0 (zb_bricks' outputs)."""
    occ_keys, occ_start, occ_count, pos, occ_ext = particles
    m = brick_keys.shape[0]
    phi = np.empty((m, BRICK, BRICK, BRICK), dtype=np.float32)
    mean = np.zeros((m, BRICK, BRICK, BRICK, 3), dtype=np.float32)
    flags = np.zeros((m, 2), dtype=np.bool_)
    for q in nb.prange(m):
        bi, bj, bk = _unkey(brick_keys[q])
        s = np.zeros((4, BRICK, BRICK, BRICK))
        for di in range(-k.reach, k.reach + 1):
            for dj in range(-k.reach, k.reach + 1):
                for dk in range(-k.reach, k.reach + 1):
                    o = _find(occ_keys, _key(bi + di, bj + dj, bk + dk))
                    if o < 0 or not _reaches(occ_ext[o], di, dj, dk):
                        continue
                    for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                        cx = pos[p, 0] - bi * BRICK
                        cy = pos[p, 1] - bj * BRICK
                        cz = pos[p, 2] - bk * BRICK
                        _add_ellipsoid(s, cx, cy, cz, ell[p], val[p, 0], val[p, 1], val[p, 2])
        neg = False
        pos_ = False
        for i in range(BRICK):
            for j in range(BRICK):
                for c in range(BRICK):
                    w = s[0, i, j, c]
                    v = min(k.clamp, max(-k.clamp, (k.iso - w / k.rho0) * k.length))
                    if w > 0.0:
                        for d in range(3):
                            mean[q, i, j, c, d] = s[1 + d, i, j, c] / w
                    neg = neg or v < 0.0
                    pos_ = pos_ or v >= 0.0
                    phi[q, i, j, c] = v
        flags[q, 0] = neg
        flags[q, 1] = pos_
    return phi, mean, flags


@nb.njit(cache=True, parallel=True)
def density_at(points, occ_keys, occ_start, occ_count, pos, ell, reach):
    """rho at each of `points` (P, 3), voxel units: the gather density_bricks does at voxel
    centres, at any point. (P,) float64."""
    n = points.shape[0]
    out = np.zeros(n)
    for q in nb.prange(n):
        x, y, z = points[q, 0], points[q, 1], points[q, 2]
        bi = int(np.floor(x / BRICK))
        bj = int(np.floor(y / BRICK))
        bk = int(np.floor(z / BRICK))
        acc = 0.0
        for o in _brick_neighbours(occ_keys, bi, bj, bk, reach):
            for p in range(occ_start[o], occ_start[o] + occ_count[o]):
                acc += kernel_weight(ell[p], x - pos[p, 0], y - pos[p, 1], z - pos[p, 2])
        out[q] = acc
    return out


# ---------------------------------------------------------------- kernels from moments


# The paper's constants in voxel units (kernels_for): h, k_s, k_r, k_n, N_eps and the clip on the
# scaled eigenvalues.
Kernels = namedtuple("Kernels", "h k_s k_r k_n n_eps s_min s_max")


@nb.njit(cache=True, inline="always")
def clamped_axes(s, count, kn):
    """S~'s diagonal from the covariance's eigenvalues s (ascending) and the neighbour count:
    k_s max(s, s1 / k_r) clipped to [s_min, s_max], or k_n for a particle with N_eps neighbours
    or fewer (or a degenerate covariance)."""
    out = np.empty(3)
    s1 = s[2]
    for a in range(3):
        if count <= kn.n_eps or s1 <= 0.0:
            out[a] = kn.k_n
        else:
            out[a] = min(kn.s_max, max(kn.s_min, kn.k_s * max(s[a], s1 / kn.k_r)))
    return out


@nb.njit(cache=True, parallel=True)
def kernel_ellipsoids(moments, kn):
    """Per particle, from neighbour_moments' rows: C = R diag(s) R^T (eigh: the SVD of a
    symmetric matrix), S~ = clamped_axes, G = (1/h) R S~^-1 R^T, written as the rows the brick
    kernels read (N, 10): M = G^T G (xx yy zz xy xz yz), det G and the half-extents of the
    support |G d| < 1 along the axes (|row a of G^-1|, G^-1 = h R S~ R^T). Voxel units."""
    n = moments.shape[0]
    out = np.empty((n, 10))
    for p in nb.prange(n):
        c = np.empty((3, 3))
        c[0, 0], c[1, 1], c[2, 2] = moments[p, 3], moments[p, 4], moments[p, 5]
        c[0, 1] = c[1, 0] = moments[p, 6]
        c[0, 2] = c[2, 0] = moments[p, 7]
        c[1, 2] = c[2, 1] = moments[p, 8]
        s, rot = np.linalg.eigh(c)
        axes = clamped_axes(s, moments[p, 9], kn) * kn.h  # G's inverse eigenvalues
        m = np.zeros((3, 3))
        ginv = np.zeros((3, 3))
        for a in range(3):
            for b in range(3):
                for k in range(3):
                    m[a, b] += rot[a, k] * rot[b, k] / (axes[k] * axes[k])
                    ginv[a, b] += rot[a, k] * rot[b, k] * axes[k]
        out[p, 0], out[p, 1], out[p, 2] = m[0, 0], m[1, 1], m[2, 2]
        out[p, 3], out[p, 4], out[p, 5] = m[0, 1], m[0, 2], m[1, 2]
        out[p, 6] = 1.0 / (axes[0] * axes[1] * axes[2])
        for a in range(3):
            out[p, 7 + a] = np.sqrt(ginv[a, 0] ** 2 + ginv[a, 1] ** 2 + ginv[a, 2] ** 2)
    return out


def lattice_covariance(spacing: float, radius: float) -> float:
    """One eigenvalue of the weighted covariance (yu_turk_weight, radius `radius`) at a
    particle inside the cubic lattice of the given spacing: all three are equal."""
    n = int(np.ceil(radius / spacing))
    g = np.arange(-n, n + 1) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    w = np.clip(1.0 - (np.linalg.norm(x, axis=1) / radius) ** 3, 0.0, None)
    return float((w * x[:, 0] ** 2).sum() / w.sum())


def kernels_for(spacing_v: float, h_v: float) -> Kernels:
    """The paper's constants in voxel units, k_s from the rest lattice (module docstring)."""
    k_s = 1.0 / lattice_covariance(spacing_v, NEIGHBOURHOOD * h_v)
    return Kernels(h_v, k_s, K_R, K_N, N_EPS, S_MIN, S_MAX)


# ---------------------------------------------------------------- particles to kernels


Anisotropic = namedtuple("Anisotropic", "bins ell reach stats")


def candidate_bricks(bins: ParticleBins, ell: np.ndarray) -> np.ndarray:
    """Sorted keys of every brick some kernel's bounding box overlaps: per occupied brick the
    box of bricks its particles' supports reach, axis by axis (a kernel stretched along a
    surface reaches further along it than across it)."""
    pos, ext = bins.pos, ell[:, 7:10]
    lo = np.minimum.reduceat(np.floor((pos - ext) / BRICK), bins.occ_start, axis=0)
    hi = np.maximum.reduceat(np.floor((pos + ext) / BRICK), bins.occ_start, axis=0)
    b = unpack_keys(bins.occ_keys)
    lo, hi = lo.astype(np.int64) - b, hi.astype(np.int64) - b  # offsets from the brick
    span = max(int(-lo.min()), int(hi.max())) if len(b) else 0
    r = np.arange(-span, span + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    keys = []
    for o in off:  # at most (2 x 2 + 1)^3 offsets, each one vectorised over the bricks
        inside = np.all((o >= lo) & (o <= hi), axis=1)
        keys.append(pack_keys(b[inside] + o))
    return np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)


def occ_extents(bins: ParticleBins, ell: np.ndarray) -> np.ndarray:
    """Each occupied brick's largest kernel half-extents along the axes (n_occ, 3)."""
    return np.ascontiguousarray(np.maximum.reduceat(ell[:, 7:10], bins.occ_start, axis=0))


def particle_kernels(position_v: np.ndarray, kn: Kernels, smoothing: float) -> Anisotropic:
    """Smoothed centres (binned: ParticleBins in voxel units, dx 1) and their ellipsoids, in the
    centres' sorted order; `order` of the bins maps back to `position_v`'s rows."""
    raw = ParticleBins(position_v, 1.0)
    mom = neighbour_moments(
        raw.occ_keys, raw.occ_start, raw.occ_count, raw.pos, NEIGHBOURHOOD * kn.h
    )
    ell = kernel_ellipsoids(mom, kn)
    centres = raw.pos + smoothing * mom[:, :3]
    bins = ParticleBins(centres, 1.0)
    ell = ell[bins.order]  # rows of raw's order, now in the centres' order
    bins.order = raw.order[bins.order]  # the centres' rows of `position_v`
    reach = int(np.ceil(ell[:, 7:10].max() / BRICK)) if len(ell) else 1
    stats = {"isotropic_particles": int((mom[:, 9] <= kn.n_eps).sum())}
    return Anisotropic(bins, np.ascontiguousarray(ell), max(reach, 1), stats)


@functools.lru_cache(maxsize=8)
def calibration(spacing_v: float, h_v: float, smoothing: float) -> tuple[float, float, float]:
    """(iso, rho0, L) from a flat lattice surface with the centres smoothed by `smoothing`:
    rho / rho0 half a spacing above the outer layer's sites (the particle volume's surface),
    averaged over the lattice cell's footprint, is the iso level, and L (voxels) makes phi's
    slope across it one. rho0 is the density on the sites deep inside the same block. So bulk
    liquid keeps its volume at any lambda, where the paper's surface shrinks by the smoothing's
    pull (the floor S_MIN keeps the pulled-in surface layer's kernels reaching that far)."""
    kn = kernels_for(spacing_v, h_v)
    half = int(np.ceil(3 * h_v / spacing_v))  # in-plane and depth: the full reach of 2h + h
    g = np.arange(-half, half + 1) * spacing_v
    z = np.arange(-2 * half, 1) * spacing_v
    p = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    a = particle_kernels(p, kn, smoothing)
    b = a.bins

    def rho(points):
        return density_at(
            np.asarray(points, np.float64), b.occ_keys, b.occ_start, b.occ_count, b.pos, a.ell,
            a.reach,
        )  # fmt: skip

    rho0 = float(rho([[0.0, 0.0, -half * spacing_v]])[0])
    u = (np.arange(4) + 0.5) / 4 * spacing_v  # the cell's footprint, 4 x 4 samples
    xy = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    top = 0.5 * spacing_v
    eps = 0.05 * spacing_v

    def level(zz):
        return float(rho(np.column_stack([xy, np.full(len(xy), zz)])).mean()) / rho0

    iso = level(top)
    slope = (level(top - eps) - level(top + eps)) / (2 * eps)  # per voxel
    return iso, rho0, 1.0 / slope
