"""Plain NumPy versions of the meshing kernels (meshing/sdf.py, meshing/band.py,
meshing/smooth.py): brute force over all particles, or dense arrays over the bricks' bounding
box; only for the few hundred particles and few dozen bricks of a test."""

from __future__ import annotations

import numpy as np

from meshing import sdf

# ---------------------------------------------------------------- particles (sdf.py)


def zb_reference(points: np.ndarray, pos: np.ndarray, radius: float, rbar: float) -> np.ndarray:
    """Unclamped Zhu-Bridson phi at `points` (P, 3), brute force; +inf where no particle is near."""
    d2 = ((points[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    w = np.clip(1.0 - d2 / radius**2, 0.0, None) ** 3
    sw = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        xbar = (w @ pos) / sw[:, None]
        phi = np.linalg.norm(points - xbar, axis=1) - rbar
    return np.where(sw > 0, phi, np.inf)


def shepard_reference(points, pos, val, radius):
    d2 = ((points[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    w = np.clip(1.0 - d2 / radius**2, 0.0, None) ** 3
    sw = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (w @ val) / sw[:, None]
    nearest = val[np.argmin(d2, axis=1)]
    return np.where(sw[:, None] > 0, out, nearest)


def mesh_volume_reference(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def umbrella_reference(x, faces, factor):
    """One umbrella step of smooth.umbrella_step (neighbours from the undirected edge set)."""
    n = len(x)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    s = np.zeros((n, 3))
    c = np.zeros(n)
    np.add.at(s, e[:, 0], x[e[:, 1]])
    np.add.at(s, e[:, 1], x[e[:, 0]])
    np.add.at(c, e[:, 0], 1)
    np.add.at(c, e[:, 1], 1)
    return x + factor * (s / c[:, None] - x)


# ---------------------------------------------------------------- bricks as one dense array


def dense(brick_keys, values, pad: int, fill=np.nan):
    """(array over the bricks' bounding box with `pad` voxels around it, `fill` where no brick
    is, and the voxel index of its first element)."""
    b = sdf.unpack_keys(brick_keys)
    lo = b.min(0) * sdf.BRICK - pad
    shape = tuple((b.max(0) + 1) * sdf.BRICK - lo + pad) + values.shape[4:]
    out = np.full(shape, fill, dtype=np.float64)
    for q, c in enumerate(b * sdf.BRICK - lo):
        out[tuple(slice(x, x + sdf.BRICK) for x in c)] = values[q]
    return out, lo


def bricks(brick_keys, array, lo):
    """The bricks' values back out of a dense array (the inverse of `dense`)."""
    b = sdf.unpack_keys(brick_keys)
    return np.stack([array[tuple(slice(x, x + sdf.BRICK) for x in c)] for c in b * sdf.BRICK - lo])


def shifted(u, axis: int, step: int):
    """u[i + step] along `axis`; the wrap-around lands in the padding."""
    return np.roll(u, -step, axis=axis)


def normalise_band_reference(brick_keys, phi, band, clamp, dx):
    """sdf.normalise_band on a dense array over the bricks' bounding box."""
    d, lo = dense(brick_keys, phi, 1)
    g2 = np.zeros(d.shape)
    for axis in range(3):
        hi, lo_ = shifted(d, axis, 1), shifted(d, axis, -1)
        diff = np.where(
            ~np.isnan(hi) & ~np.isnan(lo_),
            0.5 * (hi - lo_),
            np.where(~np.isnan(hi), hi - d, np.where(~np.isnan(lo_), d - lo_, 0.0)),
        )
        g2 += diff * diff
    g = bricks(brick_keys, np.sqrt(g2) / dx, lo)
    with np.errstate(invalid="ignore", divide="ignore"):
        scaled = np.clip(phi / g, -clamp, clamp)
    return np.where(band & (g > 0.25), scaled, phi)


# ---------------------------------------------------------------- the narrow band (band.py)


def crossing_reference(brick_keys, phi):
    """OpenVDB's zeroCrossing on every voxel of the bricks (a missing brick is never across)."""
    d, lo = dense(brick_keys, phi, 1)
    out = d > 0
    across = np.zeros(d.shape, dtype=bool)
    for axis in range(3):
        for step in (-1, 1):
            n = shifted(d, axis, step)
            across |= np.where(out, n < 0, n > 0)
    return bricks(brick_keys, across, lo).astype(bool)


def redistance_pass_reference(brick_keys, phi, fixed, edge, dx):
    """One Jacobi pass of band.redistance_pass over every brick: the smallest d with
    sum over axes of max(d - m_axis, 0)^2 = dx^2, m_axis the nearer same-side neighbour."""
    d, lo = dense(brick_keys, phi, 1)
    s = np.where(d > 0, 1.0, -1.0)
    m = []
    for axis in range(3):
        pair = [s * shifted(d, axis, step) for step in (-1, 1)]
        pair = [np.where(np.isnan(x) | (x < 0), edge, np.minimum(x, edge)) for x in pair]
        m.append(np.minimum(*pair))
    m = np.sort(np.stack(m), axis=0)
    sol = m[0] + dx
    for n in (2, 3):
        t = m[:n].sum(0)
        quad = (m[:n] ** 2).sum(0)
        root = (t + np.sqrt(np.maximum(t * t - n * (quad - dx * dx), 0.0))) / n
        sol = np.where(sol > m[n - 1], root, sol)
    new = bricks(brick_keys, s * np.minimum(sol, edge), lo)
    return np.where(fixed, phi, new.astype(np.float32))


def spread_reference(brick_keys, flags):
    b = {tuple(x): f for x, f in zip(sdf.unpack_keys(brick_keys), flags, strict=True)}
    r = (-1, 0, 1)
    return np.array(
        [
            any(b.get((x + i, y + j, z + k), False) for i in r for j in r for k in r)
            for x, y, z in sdf.unpack_keys(brick_keys)
        ]
    )


def weno5(v1, v2, v3, v4, v5, scale2):
    """OpenVDB's math::WENO5 (openvdb/math/FiniteDifference.h)."""
    c = 13.0 / 12.0
    eps = 1.0e-6 * scale2
    a1 = 0.1 / (c * (v1 - 2 * v2 + v3) ** 2 + 0.25 * (v1 - 4 * v2 + 3.0 * v3) ** 2 + eps) ** 2
    a2 = 0.6 / (c * (v2 - 2 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2 + eps) ** 2
    a3 = 0.3 / (c * (v3 - 2 * v4 + v5) ** 2 + 0.25 * (3.0 * v3 - 4 * v4 + v5) ** 2 + eps) ** 2
    num = a1 * (2.0 * v1 - 7.0 * v2 + 11.0 * v3) + a2 * (5.0 * v3 - v2 + 2.0 * v4)
    return (num + a3 * (2.0 * v3 + 5.0 * v4 - v5)) / (6.0 * (a1 + a2 + a3))


def norm_sq_grad_dense(u, dx):
    """|grad u|^2 as math::WenoStencil::normSqGrad computes it (WENO5 differences, Godunov's
    norm) on every voxel of a dense float32 array u (m, voxel size dx)."""
    u = np.asarray(u, dtype=np.float32)
    out = u > 0
    g2 = np.zeros(u.shape)
    for axis in range(3):
        v = [shifted(u, axis, s) for s in (-3, -2, -1, 0, 1, 2, 3)]
        d = [(v[t + 1] - v[t]).astype(np.float64) for t in range(6)]
        dm = weno5(d[0], d[1], d[2], d[3], d[4], dx * dx)
        dp = weno5(d[5], d[4], d[3], d[2], d[1], dx * dx)
        g2 += np.where(
            out,
            np.maximum(np.maximum(dm, 0) ** 2, np.minimum(dp, 0) ** 2),
            np.maximum(np.minimum(dm, 0) ** 2, np.maximum(dp, 0) ** 2),
        )
    return g2 / (dx * dx)


def eikonal_reference(brick_keys, phi, crossing, k):
    """band.eikonal_step on dense arrays: (stepped phi, counts: outside OpenVDB's [0.5, 1.5],
    stepped). A missing brick reads as the background on the side of the voxel reading it, so
    each side is evaluated with its own fill."""
    g2 = np.zeros(phi.shape)
    for side in (1.0, -1.0):
        d, lo = dense(brick_keys, phi, 3, fill=side * k.background)
        g = bricks(brick_keys, norm_sq_grad_dense(d, k.dx), lo)
        mine = (phi > 0) if side > 0 else (phi <= 0)
        g2 = np.where(mine, g, g2)
    failing = crossing & ((g2 < 0.5) | (g2 > 1.5))
    step = crossing & ((g2 < k.lo) | (g2 > k.hi))
    s = np.where(phi > 0, 1.0, -1.0)
    moved = phi - k.tau * k.dx * s * (np.sqrt(g2) - 1.0)
    return np.where(step, moved, phi).astype(np.float32), (int(failing.sum()), int(step.sum()))


def point_means(points, positions, values, radius):
    """Brute force of sdf.point_means: at each point the mean of `values` weighted by
    max(0, 1 - d^2 / R^2)^3 over every particle (0 where none is within R)."""
    d2 = ((points[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2)
    w = np.clip(1.0 - d2 / radius**2, 0.0, None) ** 3
    total = w.sum(axis=1, keepdims=True)
    out = np.zeros((len(points), values.shape[1]))
    np.divide(w @ values, total, out=out, where=total > 0)
    return out
