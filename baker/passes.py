"""The SPH passes of one step, each a parallel gather over the CSR neighbour lists of grid.py.

Every pass writes only its own particle's outputs (no scatter), so results do not depend on thread
scheduling. A pass takes the step's lists as one `grid.Neighbours` bundle `nb` (fluid-fluid pairs
nb.ff and fluid-boundary pairs nb.fb, each with grad W(x_i - x_j)), the boundary particles as one
`BoundaryParticles` bundle `bnd` (`psi` is their rho0 * V_b, Akinci 2012) and the scene's scalars
as one `Constants` bundle `const` (`m` the fluid particle mass). The physics of each non-pressure
term is one small pair function named after its paper and equation. "Seed" is the paper this
method follows: Liu, Ye, Ban, Wang, "Surface Tension Fluid Simulation with Adapting Time Steps"
(docs/method.md). Plain NumPy references live in tests/reference_sph.py.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from baker.grid import cell_column, cell_of, offset
from baker.kernels import adhesion_g, cohesion_c, cohesion_density_c, cubic_w


class BoundaryParticles(NamedTuple):
    """The boundary particles as the passes read them (in the boundary grid's cell order)."""

    x: np.ndarray  # (M,3) m
    psi: np.ndarray  # (M,) kg, rho0 * V_b
    adhesion: np.ndarray  # (M,) gamma of the owning boundary, seed eq. (6)
    friction: np.ndarray  # (M,) m^2/s, kinematic viscosity against the owning boundary
    normal: np.ndarray  # (M,3) unit normals towards the fluid; zero for open meshes
    v: np.ndarray  # (M,3) m/s, rigid velocity of moving boundaries (baker/moving.py), else 0
    colour: np.ndarray  # (M,) the solid's weight in the surface normals (baker/wetting.py)
    pinning: np.ndarray  # (M,) N/m, the contact line's hold per unit length (baker/wetting.py)
    angle: np.ndarray  # (M,) radians, the solid's contact angle; < 0 where it has none


class Constants(NamedTuple):
    """The scene's constants the passes read, as one argument (warp's `model`): scalars only, so
    that Numba passes it by value. Simulation.constants builds it from the simulation's
    attributes at each call (benches change gravity or mass between steps)."""

    m: float  # kg, the fluid particle mass
    rho0: float  # kg/m^3, rest density
    h: float  # m, support radius
    mu: float  # m, the scale of the surface normals, seed eq. (4)
    nu: float  # m^2/s, the fluid's kinematic viscosity
    cohesion: float  # delta, seed eq. (1)
    curvature: float  # chi, seed eq. (3)
    density_spline: bool  # cohesion along the density slope (kernels.cohesion_density_c)
    gravity: tuple[float, float, float]  # m/s^2
    relaxation: float  # omega of the relaxed Jacobi update (pressure_jacobi)
    line_area: float  # m^2, the contact line's length per unit of colour gradient (wetting.py)
    morris: bool = False  # fluid viscosity of Morris's form (viscosity_morris), else Monaghan's
    sheet_sigma: float = 0.0  # N/m, the thin sheet's tension scale; 0: off (thin_sheet_edge)
    sheet_line_tension: float = 1.0  # 1/m^4, a lattice layer's at kappa = 1 (thin_sheet_edge)
    upper_colour: float = 1.0  # the colour a full lattice puts above a particle (thin_sheet_edge)


class WallLayer(NamedTuple):
    """The liquid next to solids with a contact angle (wall_layer, contact_line)."""

    near: np.ndarray  # (N,) int64, each fluid particle's nearest such boundary particle, or -1
    first: np.ndarray  # (N,) bool, in the wall's first layer (within 3 h / 4)
    wall: np.ndarray  # (N,3) the wall's unit normal towards the fluid
    line: np.ndarray  # (N,3) m, the particle's share of the contact line, outwards


class PressureSystem(NamedTuple):
    """What the Jacobi iterations of one step read and never change (predict_advection,
    predict_density)."""

    rho: np.ndarray  # (N,) kg/m^3, density at the step's start
    rho_adv: np.ndarray  # (N,) predicted density without pressure
    a_ii: np.ndarray  # (N,) IISPH's diagonal
    grad_sum: np.ndarray  # (N,3) S_i = sum_j m grad W_ij + sum_b psi_b grad W_ib
    grad_sq: np.ndarray  # (N,) Q_i = sum_j |grad W_ij|^2


@njit(cache=True, parallel=True)
def boundary_volume_sums(points, cell_start, origin, dims, h):
    """sum_k W(x_b - x_k) over boundary neighbours k of each (cell-sorted) boundary point."""
    n = points.shape[0]
    out = np.empty(n)
    for i in prange(n):
        cell = cell_of(points[i], origin, h)
        s = 0.0
        for col in range(9):
            lo, hi = cell_column(cell, col, cell_start, dims)
            for k in range(lo, hi):
                s += cubic_w(np.sqrt(offset(points, i, points, k)[3]), h)
        out[i] = s
    return out


@njit(cache=True, parallel=True)
def density(x, bnd, const, nb):
    """rho_i = sum_j m W_ij + sum_b psi_b W_ib."""
    ff_start, ff_nbr, _ = nb.ff
    fb_start, fb_nbr, _ = nb.fb
    xb, psi = bnd.x, bnd.psi
    m, h = const.m, const.h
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
def surface_normals(rho, const, nb):
    """Seed eq. (4): n_i = mu sum_j m / rho_j grad W_ij."""
    ff_start, ff_nbr, ff_grad = nb.ff
    m, mu = const.m, const.mu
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
def wall_normal_share(rho, bnd, const, nb):
    """The wetting solids' share of seed eq. (4): mu sum_b w_b psi_b / rho0 grad W_ib, w_b the
    solid's weight (bnd.colour): 0 leaves the wall vapour to the curvature term, 1 makes it read
    as more liquid (baker/wetting.py). Added to surface_normals."""
    fb_start, fb_nbr, fb_grad = nb.fb
    psi, colour, angle = bnd.psi, bnd.colour, bnd.angle
    mu, rho0 = const.mu, const.rho0
    n = rho.shape[0]
    out = np.zeros((n, 3))
    for i in prange(n):
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            if angle[b] < 0.0:
                continue
            w = colour[b] * mu * psi[b] / rho0
            out[i, 0] += w * fb_grad[k, 0]
            out[i, 1] += w * fb_grad[k, 1]
            out[i, 2] += w * fb_grad[k, 2]
    return out


@njit(cache=True, parallel=True)
def wall_layer(x, bnd, const, nb):
    """The liquid next to solids with a contact angle: for each fluid particle within h of such a
    solid, its nearest boundary particle (else -1), the wall's unit normal towards the fluid
    (the solid's normal there, or for open meshes, which have none, the direction of
    -sum_b psi_b grad W_ib), and whether it is in the wall's first layer (within 3 h / 4)."""
    fb_start, fb_nbr, fb_grad = nb.fb
    xb, psi, normal, angle = bnd.x, bnd.psi, bnd.normal, bnd.angle
    h = const.h
    n = x.shape[0]
    near = np.full(n, -1, np.int64)
    wall = np.zeros((n, 3))
    first = np.zeros(n, np.bool_)
    for i in prange(n):
        lo, hi = fb_start[i], fb_start[i + 1]
        b = _nearest_boundary(x[i], lo, hi, fb_nbr, xb)
        if b < 0 or angle[b] < 0.0:
            continue
        wx, wy, wz = normal[b, 0], normal[b, 1], normal[b, 2]
        if wx == 0.0 and wy == 0.0 and wz == 0.0:
            for k in range(lo, hi):
                p = psi[fb_nbr[k]]
                wx -= p * fb_grad[k, 0]
                wy -= p * fb_grad[k, 1]
                wz -= p * fb_grad[k, 2]
        size = np.sqrt(wx * wx + wy * wy + wz * wz)
        if size == 0.0:
            continue
        near[i] = b
        wall[i, 0] = wx / size
        wall[i, 1] = wy / size
        wall[i, 2] = wz / size
        first[i] = offset(x, i, xb, b)[3] <= 0.5625 * h * h
    return near, wall, first


@njit(cache=True, parallel=True)
def contact_line(rho, first, wall, const, nb):
    """Each wall-layer particle's share of the contact line, as a vector along the wall, out of
    the wetted patch, whose length is the line's length there: -grad_t c_i const.line_area, c the
    colour sum_j m / rho_j W_ij over the wall's first layer alone (wall_layer), grad_t its
    part along the wall. c falls from a full lattice layer's colour inside the patch to 0 outside
    it, so the lengths sum to the patch's perimeter; inside the patch they vanish."""
    ff_start, ff_nbr, ff_grad = nb.ff
    m, area = const.m, const.line_area
    n = rho.shape[0]
    line = np.zeros((n, 3))
    for i in prange(n):
        if not first[i]:
            continue
        gx = gy = gz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            if not first[j]:
                continue
            vol = m / rho[j]
            gx += vol * ff_grad[k, 0]
            gy += vol * ff_grad[k, 1]
            gz += vol * ff_grad[k, 2]
        wx, wy, wz = wall[i, 0], wall[i, 1], wall[i, 2]
        gn = gx * wx + gy * wy + gz * wz
        line[i, 0] = -(gx - gn * wx) * area
        line[i, 1] = -(gy - gn * wy) * area
        line[i, 2] = -(gz - gn * wz) * area
    return line


@njit(cache=True, parallel=True)
def thin_sheet_edge(x, rho, layer, bnd, const, nb):
    """The tension of a thin sheet on a solid with a contact angle, as a force (N) on each
    first-layer particle and the kernel sum it is shared out by (sheet_edge_share).

    A film on a solid retracts with the force -S = sigma (1 - cos theta_e) per unit length of
    its edge (S the spreading coefficient; de Gennes, Brochard-Wyart & Quere 2004, "Capillarity
    and Wetting Phenomena", ch. 7): the sheet is under a tension -S in its plane. Here that
    tension is a pair attraction between first-layer particles, -kappa_ij C(r) x_ij / r on the
    density slope's spline (kernels.cohesion_density_c), kappa_ij = G_ij (-S) /
    sheet_line_tension (a lattice layer's tension at kappa = 1, wetting.sheet_line_tension),
    -S = sheet_sigma (1 - cos theta_e), the mean of the pair's solids' angles,
    G_ij = max(g_i, g_j): in a uniform sheet the pulls cancel, at its free edge they pull it
    back with -S per unit length, and where it meets a thick rim they pull the rim in.
    g_i = max(0, 1 - c_up / c_full) is how much of a full lattice's colour above the particle
    (neighbours over half a spacing higher along the wall's normal) is missing: 1 in a sheet
    one particle thick, whose surface SPH charges almost nothing, 0 under a thick drop, whose
    edge the cohesion and curvature already pull (docs/method.md, "Wetting": impacts)."""
    ff_start, ff_nbr, _ = nb.ff
    near, first, wall, _ = layer
    angle = bnd.angle
    m, h, full, sigma = const.m, const.h, const.upper_colour, const.sheet_sigma
    scale = sigma / const.sheet_line_tension
    n = x.shape[0]
    gate = np.zeros(n)
    wsum = np.ones(n)
    for i in prange(n):
        if not first[i] or sigma <= 0.0:
            continue
        up = total = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            dx, dy, dz, r2 = offset(x, j, x, i)
            w = cubic_w(np.sqrt(r2), h)
            total += w
            if dx * wall[i, 0] + dy * wall[i, 1] + dz * wall[i, 2] > 0.25 * h:
                up += m / rho[j] * w
        gate[i] = max(0.0, 1.0 - up / full)
        wsum[i] = total
    force = np.zeros((n, 3))
    for i in prange(n):
        if not first[i] or sigma <= 0.0:
            continue
        fx = fy = fz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            g = max(gate[i], gate[j])
            if j == i or not first[j] or g == 0.0:
                continue
            s_ij = 1.0 - 0.5 * (np.cos(angle[near[i]]) + np.cos(angle[near[j]]))
            dx, dy, dz, r2 = offset(x, i, x, j)
            r = np.sqrt(r2)
            c = -scale * g * s_ij * cohesion_density_c(r, h) / r
            fx += c * dx
            fy += c * dy
            fz += c * dz
        force[i, 0] = fx
        force[i, 1] = fy
        force[i, 2] = fz
    return force, wsum


@njit(cache=True, parallel=True)
def sheet_edge_share(x, force, wsum, const, nb):
    """The acceleration of each particle from the sheet edge's forces (thin_sheet_edge): first-
    layer particle i's force shared out over its fluid neighbours j (itself included) by
    W_ij / sum_k W_ik, so that the edge's column is pulled as one and the layers above the
    first are not sheared off it; the shares sum to the force (a gather over i)."""
    ff_start, ff_nbr, _ = nb.ff
    m, h = const.m, const.h
    n = x.shape[0]
    a = np.zeros((n, 3))
    for j in prange(n):
        for k in range(ff_start[j], ff_start[j + 1]):
            i = ff_nbr[k]
            if force[i, 0] == 0.0 and force[i, 1] == 0.0 and force[i, 2] == 0.0:
                continue
            share = cubic_w(np.sqrt(offset(x, j, x, i)[3]), h) / (wsum[i] * m)
            a[j, 0] += share * force[i, 0]
            a[j, 1] += share * force[i, 1]
            a[j, 2] += share * force[i, 2]
    return a


@njit(cache=True, parallel=True)
def wall_slip(x, v, layer, bnd, const, nb):
    """Each first-layer particle's slip on a pinning solid (`layer`, a WallLayer): its velocity
    relative to the wall's (the W-weighted velocity of its boundary neighbours) along the wall
    and away from it (the ways its contact line moves: sliding, receding off the wall), the
    hold its share of the contact line carries, |l_i| F in N (F the solid's hold per unit
    length, baker/wetting.py), and whether it is held at all (inside a patch the line's share
    is 0, and the particle is still held with its patch). Zero and False for every other
    particle. x: the step's start (its neighbour lists); v: the velocity after it."""
    fb_start, fb_nbr = nb.fb[0], nb.fb[1]
    near, first, wall, line = layer
    xb, psi, vb, hold = bnd.x, bnd.psi, bnd.v, bnd.pinning
    h = const.h
    n = x.shape[0]
    slip = np.zeros((n, 3))
    cap = np.zeros(n)
    on = np.zeros(n, np.bool_)
    for i in prange(n):
        b = near[i]
        if not first[i] or hold[b] <= 0.0:
            continue
        wsum = ux = uy = uz = 0.0
        for k in range(fb_start[i], fb_start[i + 1]):
            c = fb_nbr[k]
            w = psi[c] * cubic_w(np.sqrt(offset(x, i, xb, c)[3]), h)
            wsum += w
            ux += w * vb[c, 0]
            uy += w * vb[c, 1]
            uz += w * vb[c, 2]
        if wsum == 0.0:
            continue
        wx, wy, wz = wall[i, 0], wall[i, 1], wall[i, 2]
        ux, uy, uz = v[i, 0] - ux / wsum, v[i, 1] - uy / wsum, v[i, 2] - uz / wsum
        # Towards the wall is the pressure's business; along it and away from it is the line's
        # moving: a held patch keeps its particles where they are (its line stays put).
        un = min(ux * wx + uy * wy + uz * wz, 0.0)
        slip[i, 0] = ux - un * wx
        slip[i, 1] = uy - un * wy
        slip[i, 2] = uz - un * wz
        cap[i] = np.sqrt(line[i, 0] ** 2 + line[i, 1] ** 2 + line[i, 2] ** 2) * hold[b]
        on[i] = True
    return slip, cap, on


def footprints(held: np.ndarray, nb) -> np.ndarray:
    """The wetted patches of pinning solids: connected sets of first-layer particles (`held`,
    N bools) that are each other's neighbours, as each held particle's patch label (the
    smallest index in its patch; -1 off them). One drop's base is one patch; two drops whose
    bases touch are one. Labels spread as minima over neighbours until none changes."""
    start, nbr = nb.ff[0], nb.ff[1]
    label = np.where(held, np.arange(len(held)), -1)
    changed = True
    while changed:
        label, changed = _spread_patch_label(held, label, start, nbr)
    return label


@njit(cache=True, parallel=True)
def _spread_patch_label(held, label, start, nbr):
    """One sweep of footprints: each held particle takes the smallest label among itself, its
    held neighbours and its label's own label (pointer jumping, so a patch n particles across
    settles in far fewer than n sweeps); whether any label changed."""
    n = held.shape[0]
    out = label.copy()
    moved = np.zeros(n, np.bool_)
    for i in prange(n):
        if not held[i]:
            continue
        best = min(label[i], label[label[i]])
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if held[j] and label[j] < best:
                best = label[j]
        out[i] = best
        moved[i] = best != label[i]
    return out, moved.any()


def footprint_pinning(slip, cap, held, m, dt, nb) -> np.ndarray:
    """Velocity change of the first-layer particles from the hysteresis' static friction, held
    by whole patches (footprints): the wall must take the impulse J = sum m u_i of a patch's
    slips u_i (slip, on the `held` particles) to hold it; where |J| <= C dt, C the sum of its
    particles' line holds (cap; Furmidge's w sigma (cos theta_R - cos theta_A) for a round
    base), every slip is cancelled, so the patch and its line stay put; else each slip is cut
    by C dt / |J| (kinetic friction C). Coulomb's law on the patch as one body: it only ever
    shrinks a slip, so it never adds energy (docs/method.md, Wetting). The sums per patch are
    NumPy's, in particle order, so they do not depend on the thread count."""
    dv = np.zeros_like(slip)
    if not held.any():
        return dv
    count = len(held)
    where = footprints(held, nb)[held]
    impulse = np.stack([np.bincount(where, m * slip[held, c], count) for c in range(3)], 1)
    size = np.linalg.norm(impulse, axis=1)
    hold = np.bincount(where, cap[held], count) * dt
    take = np.where(size <= hold, 1.0, hold / np.where(size > 0.0, size, 1.0))
    dv[held] = -take[where, None] * slip[held]
    return dv


# -- the non-pressure terms, one pair function each ---------------------------------------------
# Each returns the acceleration of particle i due to one neighbour, as a 3-tuple; x_ij = x_i - x_j,
# v_ij = v_i - v_j, grad = grad W(x_ij). nonpressure_acceleration adds them in a fixed order.

VISCOSITY_EPS = 0.01  # eta^2 / h^2 in the denominator |x_ij|^2 + eta^2 (keeps r -> 0 finite)


@njit(cache=True, inline="always")
def viscosity_standard_sph(nu, volume, xij, vij, grad, h):
    """The standard SPH viscosity (Monaghan 2005; SPlisHSPlasH's "Standard"):
    2 (d + 2) nu V_j (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) grad W_ij with d = 3, for a neighbour
    of volume V_j = m_j / rho_j."""
    vdotx = vij[0] * xij[0] + vij[1] * xij[1] + vij[2] * xij[2]
    r2 = xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2]
    f = 2.0 * (3 + 2) * nu * volume * vdotx / (r2 + VISCOSITY_EPS * h * h)
    return f * grad[0], f * grad[1], f * grad[2]


@njit(cache=True, inline="always")
def viscosity_morris(nu, volume, xij, vij, grad, h):
    """Morris, Fox and Zhu 1997's viscosity: 2 nu V_j (x_ij . grad W_ij) / (|x_ij|^2 + 0.01 h^2)
    v_ij. Its continuum limit is nu lap v alone, where the standard form's is
    nu (lap v + 2 grad div v) (Espanol and Revenga 2003): it has no bulk (grad div) part
    (fluid.viscosity_form = "morris"; docs/method.md, "Damping of a ringing drop").
    The pair force is along v_ij, not x_ij: equal and opposite, but with a torque."""
    xdotg = xij[0] * grad[0] + xij[1] * grad[1] + xij[2] * grad[2]
    r2 = xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2]
    f = 2.0 * nu * volume * xdotg / (r2 + VISCOSITY_EPS * h * h)
    return f * vij[0], f * vij[1], f * vij[2]


@njit(cache=True, inline="always")
def viscosity_pair(morris, nu, volume, xij, vij, grad, h):
    """The fluid-fluid viscosity of the scene's fluid.viscosity_form."""
    if morris:
        return viscosity_morris(nu, volume, xij, vij, grad, h)
    return viscosity_standard_sph(nu, volume, xij, vij, grad, h)


@njit(cache=True, inline="always")
def friction_standard_sph(nu_b, psi_b, rho0, xib, vib, grad, h):
    """Friction against a boundary particle: the viscosity of viscosity_standard_sph with the
    boundary's own kinematic viscosity nu_b and the boundary particle's volume psi_b / rho0
    (Akinci 2012's boundary mass psi_b = rho0 V_b); v_ib = v_i - v_b."""
    return viscosity_standard_sph(nu_b, psi_b / rho0, xib, vib, grad, h)


@njit(cache=True, inline="always")
def cohesion_akinci2013(delta, k_ij, m_j, xij, r, h):
    """Seed eqs. (1), (2) and (5), after Akinci et al. 2013: -delta K_ij m_j C(r) x_ij / r, with
    Akinci's spline C (kernels.cohesion_c) and K_ij = 2 rho0 / (rho_i + rho_j)."""
    if r <= 1e-12 * h:
        return 0.0, 0.0, 0.0
    c = -delta * k_ij * m_j * cohesion_c(r, h) / r
    return c * xij[0], c * xij[1], c * xij[2]


@njit(cache=True, inline="always")
def cohesion_density_slope(delta, k_ij, m_j, xij, r, h):
    """Cohesion of cohesion_akinci2013's form on the density kernel's slope,
    kernels.cohesion_density_c, instead of Akinci's spline (the `density` cohesion spline)."""
    if r <= 1e-12 * h:
        return 0.0, 0.0, 0.0
    c = -delta * k_ij * m_j * cohesion_density_c(r, h) / r
    return c * xij[0], c * xij[1], c * xij[2]


@njit(cache=True, inline="always")
def curvature_akinci2013(chi, k_ij, n_i, n_j):
    """Seed eqs. (3) and (5), after Akinci et al. 2013: -chi K_ij (n_i - n_j), with the surface
    normals n of seed eq. (4) (surface_normals)."""
    return (
        -(chi * k_ij * (n_i[0] - n_j[0])),
        -(chi * k_ij * (n_i[1] - n_j[1])),
        -(chi * k_ij * (n_i[2] - n_j[2])),
    )


@njit(cache=True, inline="always")
def adhesion_liu(gamma, psi_b, xib, r, h):
    """Seed eqs. (6) and (7) (Liu et al.; Akinci 2013's adhesion form with the seed's own spline g,
    kernels.adhesion_g): -gamma psi_b g(r) x_ib / r."""
    if r <= 1e-12 * h:
        return 0.0, 0.0, 0.0
    g = -gamma * psi_b * adhesion_g(r, h) / r
    return g * xib[0], g * xib[1], g * xib[2]


@njit(cache=True, parallel=True)
def nonpressure_acceleration(x, v, rho, normals, bnd, const, nb):
    """Gravity + viscosity + cohesion (along Akinci's spline, or the density slope's with
    `const.density_spline`) + curvature over fluid neighbours, then friction + adhesion
    over boundary neighbours (a term whose coefficient is 0 adds nothing)."""
    ff_start, ff_nbr, ff_grad = nb.ff
    fb_start, fb_nbr, fb_grad = nb.fb
    xb, psi, b_adhesion, b_friction, vb = bnd.x, bnd.psi, bnd.adhesion, bnd.friction, bnd.v
    m, rho0, h, nu, morris = const.m, const.rho0, const.h, const.nu, const.morris
    cohesion, curvature, density_spline = const.cohesion, const.curvature, const.density_spline
    gx, gy, gz = const.gravity
    n = x.shape[0]
    a = np.empty((n, 3))
    for i in prange(n):
        ax, ay, az = gx, gy, gz
        n_i = (normals[i, 0], normals[i, 1], normals[i, 2])
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            if j == i:
                continue
            xij = (x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2])
            vij = (v[i, 0] - v[j, 0], v[i, 1] - v[j, 1], v[i, 2] - v[j, 2])
            r = np.sqrt(xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2])
            grad = (ff_grad[k, 0], ff_grad[k, 1], ff_grad[k, 2])
            # m / rho_j of the standard form with rho_j -> (rho_i + rho_j) / 2: equal at rest
            # density, and the pair forces become equal and opposite, so momentum is conserved.
            volume = 2.0 * m / (rho[i] + rho[j])
            fx, fy, fz = viscosity_pair(morris, nu, volume, xij, vij, grad, h)
            ax += fx
            ay += fy
            az += fz
            k_ij = 2.0 * rho0 / (rho[i] + rho[j])
            if density_spline:
                fx, fy, fz = cohesion_density_slope(cohesion, k_ij, m, xij, r, h)
            else:
                fx, fy, fz = cohesion_akinci2013(cohesion, k_ij, m, xij, r, h)
            ax += fx
            ay += fy
            az += fz
            n_j = (normals[j, 0], normals[j, 1], normals[j, 2])
            fx, fy, fz = curvature_akinci2013(curvature, k_ij, n_i, n_j)
            ax += fx
            ay += fy
            az += fz
        for k in range(fb_start[i], fb_start[i + 1]):
            b = fb_nbr[k]
            xib = (x[i, 0] - xb[b, 0], x[i, 1] - xb[b, 1], x[i, 2] - xb[b, 2])
            if b_friction[b] > 0.0:
                vib = (v[i, 0] - vb[b, 0], v[i, 1] - vb[b, 1], v[i, 2] - vb[b, 2])
                grad = (fb_grad[k, 0], fb_grad[k, 1], fb_grad[k, 2])
                fx, fy, fz = friction_standard_sph(b_friction[b], psi[b], rho0, xib, vib, grad, h)
                ax += fx
                ay += fy
                az += fz
            if b_adhesion[b] > 0.0:
                r = np.sqrt(xib[0] * xib[0] + xib[1] * xib[1] + xib[2] * xib[2])
                fx, fy, fz = adhesion_liu(b_adhesion[b], psi[b], xib, r, h)
                ax += fx
                ay += fy
                az += fz
        a[i, 0] = ax
        a[i, 1] = ay
        a[i, 2] = az
    return a


@njit(cache=True, parallel=True)
def predict_advection(v, a, rho, bnd, const, dt, nb):
    """v_adv = v + dt a, and IISPH's d_ii = -dt^2 / rho_i^2 S_i with
    S_i = sum_j m grad W_ij + sum_b psi_b grad W_ib; also returns S_i and
    Q_i = sum_j |grad W_ij|^2, which pressure_jacobi reads instead of the boundary lists."""
    ff_start, _, ff_grad = nb.ff
    fb_start, fb_nbr, fb_grad = nb.fb
    psi = bnd.psi
    m = const.m
    n = v.shape[0]
    v_adv = np.empty((n, 3))
    d_ii = np.empty((n, 3))
    grad_sum = np.empty((n, 3))
    grad_sq = np.empty(n)
    for i in prange(n):
        for c in range(3):
            v_adv[i, c] = v[i, c] + dt * a[i, c]
        sx = sy = sz = 0.0
        q = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            gx, gy, gz = ff_grad[k, 0], ff_grad[k, 1], ff_grad[k, 2]
            sx += m * gx
            sy += m * gy
            sz += m * gz
            q += gx * gx + gy * gy + gz * gz
        for k in range(fb_start[i], fb_start[i + 1]):
            p = psi[fb_nbr[k]]
            sx += p * fb_grad[k, 0]
            sy += p * fb_grad[k, 1]
            sz += p * fb_grad[k, 2]
        f = -dt * dt / (rho[i] * rho[i])
        d_ii[i, 0] = f * sx
        d_ii[i, 1] = f * sy
        d_ii[i, 2] = f * sz
        grad_sum[i, 0] = sx
        grad_sum[i, 1] = sy
        grad_sum[i, 2] = sz
        grad_sq[i] = q
    return v_adv, d_ii, grad_sum, grad_sq


@njit(cache=True, parallel=True)
def predict_density(v_adv, d_ii, rho, bnd, const, dt, nb):
    """rho_adv = rho + dt (sum_j m (v_adv_i - v_adv_j) . grad W_ij + sum_b psi_b (v_adv_i - v_b)
    . grad W_ib) (Ihmsen 2014 eq. 4 with moving boundaries, as Akinci 2012), and IISPH's
    a_ii = sum_j m (d_ii - d_ji) . grad W_ij + sum_b psi_b d_ii . grad W_ib."""
    ff_start, ff_nbr, ff_grad = nb.ff
    fb_start, fb_nbr, fb_grad = nb.fb
    psi, vb = bnd.psi, bnd.v
    m = const.m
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
            b = fb_nbr[k]
            p = psi[b]
            gx, gy, gz = fb_grad[k, 0], fb_grad[k, 1], fb_grad[k, 2]
            drho += p * (
                (v_adv[i, 0] - vb[b, 0]) * gx
                + (v_adv[i, 1] - vb[b, 1]) * gy
                + (v_adv[i, 2] - vb[b, 2]) * gz
            )
            aii += p * (d_ii[i, 0] * gx + d_ii[i, 1] * gy + d_ii[i, 2] * gz)
        rho_adv[i] = rho[i] + dt * drho
        a_ii[i] = aii
    return rho_adv, a_ii


@njit(cache=True, parallel=True)
def sum_dij_pj(pr, p, d_ii, dt, nb):
    """IISPH's sum_j d_ij p_j = -dt^2 sum_j pr_j grad W_ij, with pr_j = m p_j / rho_j^2 computed
    once a particle by the caller instead of once a pair, and c_i = d_ii p_i + sum_j d_ij p_j,
    the vector that pressure_jacobi gathers from the neighbours."""
    ff_start, ff_nbr, ff_grad = nb.ff
    n = ff_start.shape[0] - 1
    out = np.empty((n, 3))
    c = np.empty((n, 3))
    for i in prange(n):
        sx = sy = sz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            f = pr[ff_nbr[k]]
            sx += f * ff_grad[k, 0]
            sy += f * ff_grad[k, 1]
            sz += f * ff_grad[k, 2]
        out[i, 0] = -dt * dt * sx
        out[i, 1] = -dt * dt * sy
        out[i, 2] = -dt * dt * sz
        c[i, 0] = d_ii[i, 0] * p[i] + out[i, 0]
        c[i, 1] = d_ii[i, 1] * p[i] + out[i, 1]
        c[i, 2] = d_ii[i, 2] * p[i] + out[i, 2]
    return out, c


@njit(cache=True, parallel=True)
def pressure_jacobi(p, dij_pj, c, system, const, dt, nb):
    """One relaxed Jacobi update of IISPH (Ihmsen 2014, eq. 13), pressures clamped to >= 0.

    Ihmsen's sum s_i = sum_j m (sum_j d_ij p_j - d_jj p_j - sum_{k != i} d_jk p_k) . grad W_ij
    + sum_b psi_b (sum_j d_ij p_j) . grad W_ib, with sum_{k != i} d_jk p_k = dij_pj_j - d_ji p_i
    and d_ji = -dt^2 m / rho_i^2 grad W_ji, regrouped as
    s_i = dij_pj_i . S_i - m sum_j c_j . grad W_ij + dt^2 m^2 / rho_i^2 p_i Q_i
    (S_i, Q_i from predict_advection, c_j from sum_dij_pj): per pair it reads one vector, and the
    boundary lists not at all. The same sum in another order: equal to round-off, not bitwise.

    Returns the new pressures and each particle's relative density error predicted with the old
    pressures (counted only where the new pressure is positive, as SPlisHSPlasH does)."""
    ff_start, ff_nbr, ff_grad = nb.ff
    rho, rho_adv, a_ii, grad_sum, grad_sq = system
    m, rho0, omega = const.m, const.rho0, const.relaxation
    n = p.shape[0]
    p_new = np.empty(n)
    err = np.empty(n)
    for i in prange(n):
        cg = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            cg += c[j, 0] * ff_grad[k, 0] + c[j, 1] * ff_grad[k, 1] + c[j, 2] * ff_grad[k, 2]
        dji_f = dt * dt * m / (rho[i] * rho[i])
        s = (
            dij_pj[i, 0] * grad_sum[i, 0]
            + dij_pj[i, 1] * grad_sum[i, 1]
            + dij_pj[i, 2] * grad_sum[i, 2]
            - m * cg
            + m * dji_f * p[i] * grad_sq[i]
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
def pressure_acceleration(p, rho, bnd, const, nb):
    """a_p = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij - sum_b psi_b p_i/rho_i^2 grad W_ib."""
    ff_start, ff_nbr, ff_grad = nb.ff
    fb_start, fb_nbr, fb_grad = nb.fb
    psi = bnd.psi
    m = const.m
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


@njit(cache=True, inline="always")
def _nearest_boundary(p, lo, hi, fb_nbr, xb):
    """The boundary particle among fb_nbr[lo:hi] nearest to point p (-1 if there is none)."""
    best = -1
    best_d2 = 1e300
    for k in range(lo, hi):
        b = fb_nbr[k]
        dx = p[0] - xb[b, 0]
        dy = p[1] - xb[b, 1]
        dz = p[2] - xb[b, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best_d2:
            best_d2 = d2
            best = b
    return best


@njit(cache=True, inline="always")
def _height(p, xb, normal, b):
    """How far p lies in front of boundary particle b, along b's normal."""
    return (
        (p[0] - xb[b, 0]) * normal[b, 0]
        + (p[1] - xb[b, 1]) * normal[b, 1]
        + (p[2] - xb[b, 2]) * normal[b, 2]
    )


@njit(cache=True, parallel=True)
def keep_out_of_solids(x, x_start, v, bnd, min_gap, nb):
    """Collision safety net: a particle nearer than min_gap to the surface (along the normal of its
    nearest boundary particle) is moved back to min_gap and loses its velocity into the wall
    (relative to the wall's: a moving wall carries it along its normal).

    The surface is the one the particle came from: its nearest boundary particle, unless it
    started the step behind that particle's plane (x_start, where the step's lists were built),
    in which case the one nearest to where it started. A particle that jumped past the
    mid-plane of a board one spacing thick in one step is nearest to the far face, whose normal
    points away from it; projecting along that normal would push it out through the far face.

    Pressure alone lets a fast particle slip through a one-layer wall in a few steps; this keeps
    every particle on the fluid side. It touches only particles already penetrating."""
    fb_start, fb_nbr, _ = nb.fb
    xb, normal, vb = bnd.x, bnd.normal, bnd.v
    n = x.shape[0]
    x_new = x.copy()
    v_new = v.copy()
    for i in prange(n):
        lo, hi = fb_start[i], fb_start[i + 1]
        best = _nearest_boundary(x[i], lo, hi, fb_nbr, xb)
        if best < 0:
            continue
        if _height(x_start[i], xb, normal, best) < 0.0:
            best = _nearest_boundary(x_start[i], lo, hi, fb_nbr, xb)
        nx, ny, nz = normal[best, 0], normal[best, 1], normal[best, 2]
        if nx == 0.0 and ny == 0.0 and nz == 0.0:
            continue
        s = _height(x[i], xb, normal, best)
        if s < min_gap:
            push = min_gap - s
            x_new[i, 0] += push * nx
            x_new[i, 1] += push * ny
            x_new[i, 2] += push * nz
            vn = (
                (v[i, 0] - vb[best, 0]) * nx
                + (v[i, 1] - vb[best, 1]) * ny
                + (v[i, 2] - vb[best, 2]) * nz
            )
            if vn < 0.0:
                v_new[i, 0] -= vn * nx
                v_new[i, 1] -= vn * ny
                v_new[i, 2] -= vn * nz
    return x_new, v_new
