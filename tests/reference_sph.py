"""Brute-force NumPy versions of the passes (all pairs: only for a few hundred test particles)."""

from __future__ import annotations

import numpy as np

from baker.reference import (
    COHESION_SPLINES,
    adhesion_g_np,
    cohesion_density_c_np,
    cubic_grad_np,
    cubic_w_np,
)


def constants(m, rho0, h, **terms):
    """The passes' constants (baker.passes.Constants) with every term off but those given."""
    from baker.passes import Constants

    off = Constants(
        m=m, rho0=rho0, h=h, mu=h, nu=0.0, cohesion=0.0, curvature=0.0, density_spline=False,
        gravity=(0.0, 0.0, 0.0), relaxation=0.5, line_area=0.0,
    )  # fmt: skip
    return off._replace(**terms)


def pairs(xa, xb, h):
    d = xa[:, None, :] - xb[None, :, :]
    r = np.linalg.norm(d, axis=2)
    return d, r, r <= h


def density(x, xb, psi, m, h):
    _, r, near = pairs(x, x, h)
    _, rb, nearb = pairs(x, xb, h)
    return (m * cubic_w_np(r, h) * near).sum(1) + (psi[None, :] * cubic_w_np(rb, h) * nearb).sum(1)


def grad(x, y, h):
    d, _, near = pairs(x, y, h)
    return cubic_grad_np(d, h) * near[..., None]


def normals(x, rho, m, mu, h):
    return mu * (m / rho[None, :, None] * grad(x, x, h)).sum(1)


def _unit(d, r):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(r[..., None] > 0, d / r[..., None], 0.0)


def _fluid_pairs(x, h):
    """x_ij, r and grad W for all fluid pairs within h, i != j."""
    d, r, near = pairs(x, x, h)
    np.fill_diagonal(near, False)
    return d, r, near, cubic_grad_np(d, h) * near[..., None]


def viscosity(x, v, rho, m, h, nu):
    """10 nu sum_j 2m/(rho_i+rho_j) (v_ij . x_ij) / (r^2 + 0.01 h^2) grad W_ij."""
    d, r, _, g = _fluid_pairs(x, h)
    vdx = ((v[:, None, :] - v[None, :, :]) * d).sum(2)
    vol = 2 * m / (rho[:, None] + rho[None, :])
    return ((10 * nu * vol * vdx / (r**2 + 0.01 * h * h))[..., None] * g).sum(1)


def cohesion(x, rho, m, rho0, h, delta, spline="akinci2013"):
    """-delta sum_j K_ij m C(r) x_ij / r, K_ij = 2 rho0 / (rho_i + rho_j), C the spline's."""
    d, r, near, _ = _fluid_pairs(x, h)
    k = 2 * rho0 / (rho[:, None] + rho[None, :])
    c = COHESION_SPLINES[spline][0](r, h)
    return ((-delta * k * m * c * near)[..., None] * _unit(d, r)).sum(1)


def curvature(x, rho, n, rho0, h, chi):
    """-chi sum_j K_ij (n_i - n_j)."""
    _, _, near, _ = _fluid_pairs(x, h)
    k = 2 * rho0 / (rho[:, None] + rho[None, :])
    return ((-chi * k * near)[..., None] * (n[:, None, :] - n[None, :, :])).sum(1)


def friction(x, v, xb, psi, fric, rho0, h):
    """10 sum_b nu_b psi_b/rho0 (v_i . x_ib) / (r^2 + 0.01 h^2) grad W_ib (boundaries at rest)."""
    db, rb, nb = pairs(x, xb, h)
    gb = cubic_grad_np(db, h) * nb[..., None]
    vdx = (v[:, None, :] * db).sum(2)
    f = 10 * fric[None, :] * (psi[None, :] / rho0) * vdx / (rb**2 + 0.01 * h * h)
    return (f[..., None] * gb).sum(1)


def adhesion(x, xb, psi, adh, h):
    """-sum_b gamma_b psi_b g(r) x_ib / r."""
    db, rb, nb = pairs(x, xb, h)
    return (
        (-adh[None, :] * psi[None, :] * adhesion_g_np(rb, h) * nb)[..., None] * _unit(db, rb)
    ).sum(1)


def nonpressure(x, v, rho, n, xb, psi, adh, fric, m, rho0, h, nu, coh, curv, gravity):
    return (
        np.asarray(gravity, float)[None, :]
        + viscosity(x, v, rho, m, h, nu)
        + cohesion(x, rho, m, rho0, h, coh)
        + curvature(x, rho, n, rho0, h, curv)
        + friction(x, v, xb, psi, fric, rho0, h)
        + adhesion(x, xb, psi, adh, h)
    )


def iisph_setup(x, v, a, rho, xb, psi, m, dt, h):
    g = grad(x, x, h)
    gb = grad(x, xb, h)
    v_adv = v + dt * a
    d_ii = -dt * dt / rho[:, None] ** 2 * ((m * g).sum(1) + (psi[None, :, None] * gb).sum(1))
    vij = v_adv[:, None, :] - v_adv[None, :, :]
    rho_adv = rho + dt * (
        (m * (vij * g).sum(2)).sum(1) + (psi[None, :] * (v_adv[:, None, :] * gb).sum(2)).sum(1)
    )
    d_ji = dt * dt * m / rho[:, None, None] ** 2 * g  # d_ji for each pair (i, j)
    a_ii = (m * ((d_ii[:, None, :] - d_ji) * g).sum(2)).sum(1) + (
        psi[None, :] * (d_ii[:, None, :] * gb).sum(2)
    ).sum(1)
    return v_adv, d_ii, rho_adv, a_ii


def dij_pj(p, rho, m, dt, x, h):
    g = grad(x, x, h)
    return -dt * dt * (m * (p / rho**2)[None, :, None] * g).sum(1)


def jacobi(p, rho, rho_adv, a_ii, d_ii, s_dij, xb, psi, m, rho0, dt, omega, x, h):
    g = grad(x, x, h)
    gb = grad(x, xb, h)
    d_ji_p = dt * dt * m / rho[:, None, None] ** 2 * g * p[:, None, None]
    inner = s_dij[:, None, :] - d_ii[None, :, :] * p[None, :, None] - (s_dij[None, :, :] - d_ji_p)
    s = (m * (inner * g).sum(2)).sum(1) + (psi[None, :] * (s_dij[:, None, :] * gb).sum(2)).sum(1)
    pn = np.where(
        np.abs(a_ii) > 1e-12 * rho0, (1 - omega) * p + omega / a_ii * (rho0 - rho_adv - s), 0.0
    )
    pn = np.maximum(pn, 0)
    err = np.where(pn > 0, (rho_adv + a_ii * p + s - rho0) / rho0, 0.0)
    return pn, err


def pressure_acc(p, rho, xb, psi, m, x, h):
    g = grad(x, x, h)
    gb = grad(x, xb, h)
    pi = p / rho**2
    return -(m * (pi[:, None] + pi[None, :])[..., None] * g).sum(1) - (
        psi[None, :, None] * pi[:, None, None] * gb
    ).sum(1)


def wall_normal_share(x, xb, psi, colour, angle, mu, rho0, h):
    """mu sum_b w_b psi_b / rho0 grad W_ib over boundary particles with a contact angle."""
    w = np.where(angle >= 0, colour * psi, 0.0) * mu / rho0
    return (w[None, :, None] * grad(x, xb, h)).sum(1)


def wall_layer(x, xb, psi, normal, angle, h):
    """Nearest boundary particle within h (if its solid has an angle), the wall's normal there
    (its own, or -sum_b psi_b grad W_ib normalised) and whether it lies within 3 h / 4."""
    _, r, near = pairs(x, xb, h)
    rr = np.where(near, r, np.inf)
    b = rr.argmin(1)
    has = np.isfinite(rr.min(1)) & (angle[b] >= 0)
    own = normal[b]
    summed = -(psi[None, :, None] * grad(x, xb, h)).sum(1)
    use = np.where((np.abs(own).sum(1) > 0)[:, None], own, summed)
    size = np.linalg.norm(use, axis=1)
    has &= size > 0
    wall = np.where(has[:, None], use / np.where(size > 0, size, 1)[:, None], 0.0)
    first = has & (rr.min(1) <= 0.75 * h)
    return np.where(has, b, -1), wall, first


def contact_line(x, rho, first, wall, m, h, area):
    """-grad_t c_i area over first-layer neighbours, first-layer particles only."""
    g = grad(x, x, h) * (first[None, :] & first[:, None])[..., None]
    col = (m / rho[None, :, None] * g).sum(1)
    tangential = col - (col * wall).sum(1)[:, None] * wall
    return np.where(first[:, None], -tangential * area, 0.0)


def thin_sheet_edge(x, rho, first, near, wall, angle, m, h, sigma, full, unit):
    """The first layer's pair attraction -kappa max(g_i, g_j) (1 - mean cos theta) C(r) x_ij / r
    between first-layer particles, g_i = max(0, 1 - sum_{j above} m / rho_j W_ij / full), and
    each first-layer particle's sum of W over its neighbours (1 elsewhere)."""
    d, r, within = pairs(x, x, h)
    w = cubic_w_np(r, h) * within
    above = (-(d * wall[:, None, :]).sum(2)) > 0.25 * h
    gate = np.where(first, np.maximum(0.0, 1.0 - (m / rho[None, :] * w * above).sum(1) / full), 0)
    both = first[:, None] & first[None, :] & within & (r > 0)
    cos = np.cos(angle[np.maximum(near, 0)])
    s_ij = 1.0 - 0.5 * (cos[:, None] + cos[None, :])
    c = -(sigma / unit) * np.maximum(gate[:, None], gate[None, :]) * s_ij
    c = np.where(both, c * cohesion_density_c_np(r, h) / np.where(r > 0, r, 1.0), 0.0)
    force = (c[..., None] * d).sum(1)
    return force, np.where(first, w.sum(1), 1.0)


def sheet_edge_share(x, force, wsum, m, h):
    """Each particle's share of its neighbours' sheet forces, W_ij / sum_k W_ik, over m."""
    _, r, within = pairs(x, x, h)
    w = cubic_w_np(r, h) * within / wsum[None, :]
    return (w[..., None] * force[None, :, :]).sum(1) / m


def wall_slip(x, v, near, first, wall, line, xb, psi, vb, hold, h):
    """Velocity relative to the wall's W-weighted one, along it and away from it (not towards
    it), on first-layer particles of pinning solids; their |line| F; which those are."""
    _, r, within = pairs(x, xb, h)
    w = psi[None, :] * cubic_w_np(r, h) * within
    wsum = w.sum(1)
    vw = (w[..., None] * vb[None, :, :]).sum(1) / np.where(wsum > 0, wsum, 1)[:, None]
    u = v - vw
    u = u - np.minimum((u * wall).sum(1), 0.0)[:, None] * wall
    on = first & (hold[np.maximum(near, 0)] > 0) & (wsum > 0)
    cap = np.linalg.norm(line, axis=1) * hold[np.maximum(near, 0)]
    return np.where(on[:, None], u, 0.0), np.where(on, cap, 0.0), on
