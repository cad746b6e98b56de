"""The SPH passes of one step, each a parallel gather over the CSR neighbour lists of grid.py.

Every pass writes only its own particle's outputs (no scatter), so results do not depend on thread
scheduling. Notation: fluid-fluid lists (ff_start, ff_nbr, ff_grad) and fluid-boundary lists
(fb_start, fb_nbr, fb_grad) with grad W(x_i - x_j); `m` is the fluid particle mass, `psi` the
boundary particles' rho0 * V_b (Akinci 2012). Plain NumPy references live in tests/reference_sph.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from baker.kernels import adhesion_g, cohesion_c, cubic_w


@njit(cache=True, parallel=True)
def boundary_volume_sums(points, cell_start, origin, dims, h):
    """sum_k W(x_b - x_k) over boundary neighbours k of each (cell-sorted) boundary point."""
    n = points.shape[0]
    out = np.empty(n)
    for i in prange(n):
        ix = int(np.floor((points[i, 0] - origin[0]) / h))
        iy = int(np.floor((points[i, 1] - origin[1]) / h))
        iz = int(np.floor((points[i, 2] - origin[2]) / h))
        s = 0.0
        for ax in range(max(ix - 1, 0), min(ix + 2, dims[0])):
            for ay in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                base = (ax * dims[1] + ay) * dims[2]
                z0, z1 = max(iz - 1, 0), min(iz + 2, dims[2])
                for k in range(cell_start[base + z0], cell_start[base + z1]):
                    dx = points[i, 0] - points[k, 0]
                    dy = points[i, 1] - points[k, 1]
                    dz = points[i, 2] - points[k, 2]
                    s += cubic_w(np.sqrt(dx * dx + dy * dy + dz * dz), h)
        out[i] = s
    return out


@njit(cache=True, parallel=True)
def density(x, xb, psi, m, h, ff_start, ff_nbr, fb_start, fb_nbr):
    """rho_i = sum_j m W_ij + sum_b psi_b W_ib."""
    n = x.shape[0]
    rho = np.empty(n)
    for i in prange(n):
        s = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            s += m * cubic_w(np.sqrt(dx * dx + dy * dy + dz * dz), h)
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            dx = x[i, 0] - xb[b, 0]
            dy = x[i, 1] - xb[b, 1]
            dz = x[i, 2] - xb[b, 2]
            s += psi[b] * cubic_w(np.sqrt(dx * dx + dy * dy + dz * dz), h)
        rho[i] = s
    return rho


@njit(cache=True, parallel=True)
def surface_normals(rho, m, mu, ff_start, ff_nbr, ff_grad):
    """Seed eq. (4): n_i = mu sum_j m / rho_j grad W_ij."""
    n = rho.shape[0]
    out = np.zeros((n, 3))
    for i in prange(n):
        for k in range(ff_start[i], ff_start[i + 1]):
            w = mu * m / rho[ff_nbr[k]]
            out[i, 0] += w * ff_grad[k, 0]
            out[i, 1] += w * ff_grad[k, 1]
            out[i, 2] += w * ff_grad[k, 2]
    return out


@njit(cache=True, parallel=True)
def nonpressure_acceleration(
    x,
    v,
    rho,
    normals,
    xb,
    psi,
    b_adhesion,
    b_friction,
    m,
    rho0,
    h,
    nu,
    cohesion,
    curvature,
    gravity,
    ff_start,
    ff_nbr,
    ff_grad,
    fb_start,
    fb_nbr,
    fb_grad,
):
    """Gravity + viscosity (fluid and boundary friction) + Akinci cohesion and curvature with
    K_ij = 2 rho0 / (rho_i + rho_j) (seed eqs. 1-5) + adhesion to boundaries (seed eqs. 6-7)."""
    n = x.shape[0]
    a = np.empty((n, 3))
    visc = 2.0 * (3 + 2)
    eps = 0.01 * h * h
    for i in prange(n):
        ax, ay, az = gravity[0], gravity[1], gravity[2]
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            if j == i:
                continue
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = np.sqrt(r2)
            vdotx = (v[i, 0] - v[j, 0]) * dx + (v[i, 1] - v[j, 1]) * dy + (v[i, 2] - v[j, 2]) * dz
            # m / rho_j of the standard form with rho_j -> (rho_i + rho_j) / 2: equal at rest
            # density, and the pair forces become equal and opposite, so momentum is conserved.
            f = visc * nu * (2.0 * m / (rho[i] + rho[j])) * vdotx / (r2 + eps)
            ax += f * ff_grad[k, 0]
            ay += f * ff_grad[k, 1]
            az += f * ff_grad[k, 2]
            kij = 2.0 * rho0 / (rho[i] + rho[j])
            if r > 1e-12 * h:
                c = -cohesion * kij * m * cohesion_c(r, h) / r
                ax += c * dx
                ay += c * dy
                az += c * dz
            ax -= curvature * kij * (normals[i, 0] - normals[j, 0])
            ay -= curvature * kij * (normals[i, 1] - normals[j, 1])
            az -= curvature * kij * (normals[i, 2] - normals[j, 2])
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            dx = x[i, 0] - xb[b, 0]
            dy = x[i, 1] - xb[b, 1]
            dz = x[i, 2] - xb[b, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = np.sqrt(r2)
            if b_friction[b] > 0.0:
                vdotx = v[i, 0] * dx + v[i, 1] * dy + v[i, 2] * dz
                f = visc * b_friction[b] * (psi[b] / rho0) * vdotx / (r2 + eps)
                ax += f * fb_grad[k, 0]
                ay += f * fb_grad[k, 1]
                az += f * fb_grad[k, 2]
            if b_adhesion[b] > 0.0 and r > 1e-12 * h:
                g = -b_adhesion[b] * psi[b] * adhesion_g(r, h) / r
                ax += g * dx
                ay += g * dy
                az += g * dz
        a[i, 0] = ax
        a[i, 1] = ay
        a[i, 2] = az
    return a


@njit(cache=True, parallel=True)
def predict_advection(v, a, rho, psi, m, dt, ff_start, ff_grad, fb_start, fb_nbr, fb_grad):
    """v_adv = v + dt a, and IISPH's
    d_ii = -dt^2 (sum_j m/rho_i^2 grad W_ij + sum_b psi_b/rho_i^2 grad W_ib)."""
    n = v.shape[0]
    v_adv = np.empty((n, 3))
    d_ii = np.empty((n, 3))
    for i in prange(n):
        for c in range(3):
            v_adv[i, c] = v[i, c] + dt * a[i, c]
        sx = sy = sz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            sx += m * ff_grad[k, 0]
            sy += m * ff_grad[k, 1]
            sz += m * ff_grad[k, 2]
        for k in range(fb_start[i], fb_start[i + 1]):
            p = psi[fb_nbr[k]]
            sx += p * fb_grad[k, 0]
            sy += p * fb_grad[k, 1]
            sz += p * fb_grad[k, 2]
        f = -dt * dt / (rho[i] * rho[i])
        d_ii[i, 0] = f * sx
        d_ii[i, 1] = f * sy
        d_ii[i, 2] = f * sz
    return v_adv, d_ii


@njit(cache=True, parallel=True)
def predict_density(
    v_adv, d_ii, rho, psi, m, dt, ff_start, ff_nbr, ff_grad, fb_start, fb_nbr, fb_grad
):
    """rho_adv = rho + dt sum (v_adv_i - v_adv_j) . grad W (boundaries static), and IISPH's
    a_ii = sum_j m (d_ii - d_ji) . grad W_ij + sum_b psi_b d_ii . grad W_ib."""
    n = rho.shape[0]
    rho_adv = np.empty(n)
    a_ii = np.empty(n)
    for i in prange(n):
        drho = 0.0
        aii = 0.0
        dji_f = (
            dt * dt * m / (rho[i] * rho[i])
        )  # d_ji = -dt^2 m/rho_i^2 grad W_ji = +dji_f grad W_ij
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            gx, gy, gz = ff_grad[k, 0], ff_grad[k, 1], ff_grad[k, 2]
            drho += m * (
                (v_adv[i, 0] - v_adv[j, 0]) * gx
                + (v_adv[i, 1] - v_adv[j, 1]) * gy
                + (v_adv[i, 2] - v_adv[j, 2]) * gz
            )
            aii += m * (
                (d_ii[i, 0] - dji_f * gx) * gx
                + (d_ii[i, 1] - dji_f * gy) * gy
                + (d_ii[i, 2] - dji_f * gz) * gz
            )
        for k in range(fb_start[i], fb_start[i + 1]):
            p = psi[fb_nbr[k]]
            gx, gy, gz = fb_grad[k, 0], fb_grad[k, 1], fb_grad[k, 2]
            drho += p * (v_adv[i, 0] * gx + v_adv[i, 1] * gy + v_adv[i, 2] * gz)
            aii += p * (d_ii[i, 0] * gx + d_ii[i, 1] * gy + d_ii[i, 2] * gz)
        rho_adv[i] = rho[i] + dt * drho
        a_ii[i] = aii
    return rho_adv, a_ii


@njit(cache=True, parallel=True)
def sum_dij_pj(p, rho, m, dt, ff_start, ff_nbr, ff_grad):
    """IISPH's sum_j d_ij p_j = -dt^2 sum_j m p_j / rho_j^2 grad W_ij."""
    n = p.shape[0]
    out = np.empty((n, 3))
    for i in prange(n):
        sx = sy = sz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            f = m * p[j] / (rho[j] * rho[j])
            sx += f * ff_grad[k, 0]
            sy += f * ff_grad[k, 1]
            sz += f * ff_grad[k, 2]
        out[i, 0] = -dt * dt * sx
        out[i, 1] = -dt * dt * sy
        out[i, 2] = -dt * dt * sz
    return out


@njit(cache=True, parallel=True)
def pressure_jacobi(
    p,
    rho,
    rho_adv,
    a_ii,
    d_ii,
    dij_pj,
    psi,
    m,
    rho0,
    dt,
    omega,
    ff_start,
    ff_nbr,
    ff_grad,
    fb_start,
    fb_nbr,
    fb_grad,
):
    """One relaxed Jacobi update of IISPH (Ihmsen 2014, eq. 13), pressures clamped to >= 0.

    Returns the new pressures and each particle's relative density error predicted with the old
    pressures (counted only where the new pressure is positive, as SPlisHSPlasH does)."""
    n = p.shape[0]
    p_new = np.empty(n)
    err = np.empty(n)
    for i in prange(n):
        dji_f = dt * dt * m / (rho[i] * rho[i])
        s = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            gx, gy, gz = ff_grad[k, 0], ff_grad[k, 1], ff_grad[k, 2]
            # sum_{k != i} d_jk p_k = dij_pj_j - d_ji p_i, with d_ji p_i = dji_f p_i grad W_ij.
            ex = dij_pj[i, 0] - d_ii[j, 0] * p[j] - (dij_pj[j, 0] - dji_f * p[i] * gx)
            ey = dij_pj[i, 1] - d_ii[j, 1] * p[j] - (dij_pj[j, 1] - dji_f * p[i] * gy)
            ez = dij_pj[i, 2] - d_ii[j, 2] * p[j] - (dij_pj[j, 2] - dji_f * p[i] * gz)
            s += m * (ex * gx + ey * gy + ez * gz)
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            s += psi[b] * (
                dij_pj[i, 0] * fb_grad[k, 0]
                + dij_pj[i, 1] * fb_grad[k, 1]
                + dij_pj[i, 2] * fb_grad[k, 2]
            )
        aii = a_ii[i]
        if abs(aii) > 1e-12 * rho0:
            pn = (1.0 - omega) * p[i] + omega / aii * (rho0 - rho_adv[i] - s)
        else:
            pn = 0.0
        pn = max(pn, 0.0)
        p_new[i] = pn
        err[i] = (rho_adv[i] + aii * p[i] + s - rho0) / rho0 if pn > 0.0 else 0.0
    return p_new, err


@njit(cache=True, parallel=True)
def pressure_acceleration(p, rho, psi, m, ff_start, ff_nbr, ff_grad, fb_start, fb_nbr, fb_grad):
    """a_p = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij - sum_b psi_b p_i/rho_i^2 grad W_ib."""
    n = p.shape[0]
    a = np.empty((n, 3))
    for i in prange(n):
        pi = p[i] / (rho[i] * rho[i])
        sx = sy = sz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            f = m * (pi + p[j] / (rho[j] * rho[j]))
            sx += f * ff_grad[k, 0]
            sy += f * ff_grad[k, 1]
            sz += f * ff_grad[k, 2]
        for k in range(fb_start[i], fb_start[i + 1]):
            f = psi[fb_nbr[k]] * pi
            sx += f * fb_grad[k, 0]
            sy += f * fb_grad[k, 1]
            sz += f * fb_grad[k, 2]
        a[i, 0] = -sx
        a[i, 1] = -sy
        a[i, 2] = -sz
    return a


@njit(cache=True, parallel=True)
def integrate(x, v_adv, a_p, dt):
    """Symplectic Euler: v = v_adv + dt a_p, then x += dt v."""
    n = x.shape[0]
    x_new = np.empty_like(x)
    v_new = np.empty_like(v_adv)
    for i in prange(n):
        for c in range(3):
            vc = v_adv[i, c] + dt * a_p[i, c]
            v_new[i, c] = vc
            x_new[i, c] = x[i, c] + dt * vc
    return x_new, v_new


@njit(cache=True, parallel=True)
def keep_out_of_solids(x, v, xb, nb, min_gap, fb_start, fb_nbr):
    """Collision safety net: a particle nearer than min_gap to the surface (along the normal of its
    nearest boundary particle) is moved back to min_gap and loses its velocity into the wall.

    Pressure alone lets a fast particle slip through a one-layer wall in a few steps; this keeps
    every particle on the fluid side. It touches only particles already penetrating."""
    n = x.shape[0]
    x_new = x.copy()
    v_new = v.copy()
    for i in prange(n):
        best = -1
        best_d2 = 1e300
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            dx = x[i, 0] - xb[b, 0]
            dy = x[i, 1] - xb[b, 1]
            dz = x[i, 2] - xb[b, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best_d2:
                best_d2 = d2
                best = b
        if best < 0:
            continue
        nx, ny, nz = nb[best, 0], nb[best, 1], nb[best, 2]
        if nx == 0.0 and ny == 0.0 and nz == 0.0:
            continue
        s = (
            (x[i, 0] - xb[best, 0]) * nx
            + (x[i, 1] - xb[best, 1]) * ny
            + (x[i, 2] - xb[best, 2]) * nz
        )
        if s < min_gap:
            push = min_gap - s
            x_new[i, 0] += push * nx
            x_new[i, 1] += push * ny
            x_new[i, 2] += push * nz
            vn = v[i, 0] * nx + v[i, 1] * ny + v[i, 2] * nz
            if vn < 0.0:
                v_new[i, 0] -= vn * nx
                v_new[i, 1] -= vn * ny
                v_new[i, 2] -= vn * nz
    return x_new, v_new
