"""Implicit surface tension: cohesion, curvature and adhesion by linearised backward Euler, after
Jeske et al. 2023, "Implicit Surface Tension for SPH Fluid Simulation" (ACM TOG).

The forces are capilla's own (passes.nonpressure_acceleration: cohesion along the scene's spline,
Akinci's curvature term on the normals of seed eq. (4), the seed's adhesion), with the same
coefficients and so the same calibration of `sigma` (baker/tension.py) and of contact angles
(baker/wetting.py). What changes is where they are evaluated: at the step's end positions
x + dt v', linearised about the step's start,

    v' = v + dt a(x) + dt^2 J v'   =>   (I + dt^2 K) v' = v + dt a(x),   K ~ -J,

a the step's non-pressure acceleration (every term) plus the last pressure acceleration (a
known force, so that what the solve filters is the imbalance: a drop at rest stays at rest with
its tension applied as is), and J the Jacobian of the tension's acceleration. K is the part of
-J that resists motion, taken pair by pair (each pair's block of -J with its negative stiffness
dropped), so that the system is symmetric positive definite and conjugate gradients solve it.
An explicit step is stable only while dt omega_c stays about 1 (the capillary bound), this one
at any dt. Linearised about the start alone the step's end misses the tension's balance where
it ends (a resting drop's Laplace pressure 17-19 % high at dt omega_c = 0.6), so the step is
solved once more linearised about its predicted end x1 = x + dt v'_0 (`corrected`, one
quasi-Newton step: the tension and K made again at x1, the correction e of (I + dt^2 K1) e =
dt (a + the tension at x1) - dv0 solved from zero). The acceleration handed on to the pressure
solve is (v' - v) / dt less the last pressure acceleration.

K v, matrix-free, as two gathers over the fluid-fluid lists (each prange iteration writes only
its own particle):
- cohesion: sum_j C_ij (v_i - v_j), C_ij = delta K_ij m (max(c'(r), 0) x^ x^T + |c(r)| / r
  (I - x^ x^T)), the pair force -delta K_ij m c(r) x^ differentiated: the stretch of a pair whose
  pull weakens with distance (c' < 0, most of them) softens, which only the pressure resists;
  the turn of a pair inside Akinci's repulsive core (c < 0, r < 0.27 h) is taken by its size,
  so that the block stays positive;
- curvature: a_i = -chi sum_j K_ij (n_i - n_j) with n_i = mu sum_j V_j grad W_ij moves by
  dn_i = mu sum_j V_ij H_ij (v_i - v_j) (H the Hessian of W, its positive part max(W'', 0)
  x^ x^T: W' / r < 0 across; V_ij = 2 m / (rho_i + rho_j)), plus the wetting solids' share of
  the normals, whose particles the step holds still. The term's K is chi L D (L the Laplacian
  of weights K_ij, D that of dn), symmetric only where L and D commute (on the lattice); the
  system takes its symmetric part (L D + D L) / 2, the same on the rest lattice;
- adhesion: solid_i v_i, solid_i = sum_b gamma psi_b (|g'(r)| x^ x^T + g(r) / r (I - x^ x^T)),
  the seed's pair force -gamma psi_b g(r) x^ differentiated (the solids held still).
The preconditioner is the inverse of each particle's 3x3 diagonal block. The dot products are
NumPy's sums in particle order, so the solve gives the same bits at any thread count.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from baker.kernels import PI, adhesion_g, cohesion_c, cohesion_density_c
from baker.passes import (
    adhesion_liu,
    cohesion_akinci2013,
    cohesion_density_slope,
    curvature_akinci2013,
)

# The conjugate gradients stop when the preconditioned residual's norm is below TOLERANCE of the
# right-hand side's (the step's velocity change), or after MAX_ITERATIONS. 1e-2: the correction
# at the predicted end (corrected) solves the nonlinear residual, the first solve's error in it;
# at 1e-3 (SPlisHSPlasH's default for Jeske et al.) the resting drop's Laplace pressure is 1.08
# of 2 sigma / R, the ringing drop's period 1.003 of Rayleigh's, at 1e-2 1.10 and 0.996 for 2.4
# products a step fewer (docs/method.md, "Implicit surface tension"). Without the correction
# 1e-2 moved the ringing drop's period by 7-16 %.
TOLERANCE = 1e-2
MAX_ITERATIONS = 100
# The correction (corrected) stops at CORRECTION_TOLERANCE of the step's change: at 1e-2 the
# ringing drop's swing ratio is 0.92 (Lamb's decay for its viscosity: about 0.91), at 1e-3 0.95
# and at 1e-1 0.81, the resting drop's Laplace pressure 1.08, 1.10 and 1.07 of 2 sigma / R (the
# first solve at 1e-3 in these; docs/method.md, "Implicit surface tension").
CORRECTION_TOLERANCE = 1e-2


class Linearised(NamedTuple):
    """The linearised tension of one step's start, for any dt: per fluid-fluid pair (nb.ff's
    entries) and particle. A pair's blocks are radial x^ x^T + tangential (I - x^ x^T) along its
    unit vector x^, kept as the vector and the two numbers (8 floats a pair instead of 2 x 6)."""

    unit: np.ndarray  # (P,3) x^ = x_ij / r
    pair: np.ndarray  # (P,5) cohesion C_ij radial, tangential (1/s^2); curvature mu V_ij H_ij+
    # radial, tangential (1/m^2); chi K_ij (m/s^2), the weight of the curvature's Laplacian L
    wall: np.ndarray  # (N,6) 1/m^2, the wetting solids' share of D's diagonal (xx yy zz xy xz yz)
    solid: np.ndarray  # (N,6) 1/s^2, the adhesion's stiffness (the solids held still)
    diagonal: np.ndarray  # (N,6) 1/s^2, each particle's diagonal block of K


class TensionSystem(NamedTuple):
    """I + dt^2 K at one dt: the Linearised parts and the preconditioner, each particle's
    diagonal block of I + dt^2 K inverted."""

    unit: np.ndarray
    pair: np.ndarray
    wall: np.ndarray
    solid: np.ndarray
    inverse: np.ndarray  # (N,3,3)


@njit(cache=True, inline="always")
def cubic_w_slopes(r, h):
    """(W'(r), W''(r)) of the cubic spline (kernels.cubic_w)."""
    q = r / h
    sigma = 8.0 / (PI * h * h * h)
    if q <= 0.5:
        return sigma * (18.0 * q * q - 12.0 * q) / h, sigma * (36.0 * q - 12.0) / (h * h)
    if q <= 1.0:
        t = 1.0 - q
        return -sigma * 6.0 * t * t / h, sigma * 12.0 * t / (h * h)
    return 0.0, 0.0


@njit(cache=True, inline="always")
def cohesion_slope(r, h, density_spline):
    """dc/dr of the cohesion spline (kernels.cohesion_density_c or kernels.cohesion_c)."""
    if r <= 0.0 or r > h:
        return 0.0
    if density_spline:
        return -h / 24.0 * cubic_w_slopes(r, h)[1]
    base = 32.0 / (PI * h**9)
    s = 3.0 * base * (h - r) ** 2 * r * r * (h - 2.0 * r)
    return s if r > 0.5 * h else 2.0 * s


@njit(cache=True, inline="always")
def _along(radial, tangential, ux, uy, uz, vx, vy, vz):
    """(radial x^ x^T + tangential (I - x^ x^T)) v, x^ = u."""
    f = (radial - tangential) * (ux * vx + uy * vy + uz * vz)
    return tangential * vx + f * ux, tangential * vy + f * uy, tangential * vz + f * uz


@njit(cache=True, inline="always")
def _times(b, vx, vy, vz):
    """The symmetric block b (xx yy zz xy xz yz) times the vector v."""
    return (
        b[0] * vx + b[3] * vy + b[4] * vz,
        b[3] * vx + b[1] * vy + b[5] * vz,
        b[4] * vx + b[5] * vy + b[2] * vz,
    )


@njit(cache=True, inline="always")
def _add_block(out, row, radial, tangential, ux, uy, uz):
    """out[row] += radial x^ x^T + tangential (I - x^ x^T) as xx yy zz xy xz yz."""
    d = radial - tangential
    out[row, 0] += tangential + d * ux * ux
    out[row, 1] += tangential + d * uy * uy
    out[row, 2] += tangential + d * uz * uz
    out[row, 3] += d * ux * uy
    out[row, 4] += d * ux * uz
    out[row, 5] += d * uy * uz


@njit(cache=True, inline="always")
def _invert(b, out, i):
    """out[i] = the inverse of the symmetric 3x3 matrix b (xx yy zz xy xz yz), by its cofactors."""
    xx, yy, zz, xy, xz, yz = b[0], b[1], b[2], b[3], b[4], b[5]
    c00 = yy * zz - yz * yz
    c01 = xz * yz - xy * zz
    c02 = xy * yz - xz * yy
    f = 1.0 / (xx * c00 + xy * c01 + xz * c02)
    out[i, 0, 0] = c00 * f
    out[i, 0, 1] = c01 * f
    out[i, 1, 0] = c01 * f
    out[i, 0, 2] = c02 * f
    out[i, 2, 0] = c02 * f
    out[i, 1, 1] = (xx * zz - xz * xz) * f
    out[i, 1, 2] = (xy * xz - xx * yz) * f
    out[i, 2, 1] = out[i, 1, 2]
    out[i, 2, 2] = (xx * yy - xy * xy) * f


@njit(cache=True, inline="always")
def _pair(i, j, k, x, rho, normals, coef, unit, pair, diag, a):  # wide: one pair's share
    """Pair k (i, j) of pair_blocks (coef: m, rho0, h, mu, delta, chi, density spline or not):
    its unit vector and five numbers into the system's unit[k]
    and pair[k], its share of i's diagonal sums into diag (rows 0-2: sum C, sum H, sum w H; row
    3, column 0: sum w) and its tension acceleration on i into a (cohesion and curvature, the
    pair functions of passes.nonpressure_acceleration)."""
    m, rho0, h, mu, delta, chi = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5]
    dens = coef[6] > 0.0
    dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
    r = np.sqrt(dx * dx + dy * dy + dz * dz)
    if r <= 1e-12 * h:
        return
    ux, uy, uz = dx / r, dy / r, dz / r
    unit[k, 0], unit[k, 1], unit[k, 2] = ux, uy, uz
    k_ij = 2.0 * rho0 / (rho[i] + rho[j])
    c = cohesion_density_c(r, h) if dens else cohesion_c(r, h)
    s = delta * k_ij * m
    cr, ct = s * max(cohesion_slope(r, h, dens), 0.0), s * abs(c) / r
    d2 = cubic_w_slopes(r, h)[1]
    s = mu * 2.0 * m / (rho[i] + rho[j])
    hr, ht, w = s * max(d2, 0.0), 0.0, chi * k_ij
    pair[k, 0], pair[k, 1], pair[k, 2], pair[k, 3], pair[k, 4] = cr, ct, hr, ht, w
    _add_block(diag, 0, cr, ct, ux, uy, uz)
    _add_block(diag, 1, hr, ht, ux, uy, uz)
    _add_block(diag, 2, w * hr, w * ht, ux, uy, uz)
    diag[3, 0] += w
    xij = (dx, dy, dz)
    n_i = (normals[i, 0], normals[i, 1], normals[i, 2])
    n_j = (normals[j, 0], normals[j, 1], normals[j, 2])
    if dens:
        f = cohesion_density_slope(delta, k_ij, m, xij, r, h)
    else:
        f = cohesion_akinci2013(delta, k_ij, m, xij, r, h)
    g = curvature_akinci2013(chi, k_ij, n_i, n_j)
    for q in range(3):
        a[i, q] += f[q] + g[q]


@njit(cache=True, inline="always")
def _solid_pair(i, q, x, xb, psi, colour, angle, gamma, coef, wall, solid, a):  # wide: arrays
    """Boundary particle q's share for fluid particle i: the wetting solid's share of D's
    diagonal (wall), the adhesion's stiffness (solid: gamma psi_b (|g'| x^ x^T + g / r (I -
    x^ x^T)), the pair force of passes.adhesion_liu differentiated) and its acceleration."""
    h, mu, chi, rho0 = coef[2], coef[3], coef[5], coef[1]
    dx, dy, dz = x[i, 0] - xb[q, 0], x[i, 1] - xb[q, 1], x[i, 2] - xb[q, 2]
    r = np.sqrt(dx * dx + dy * dy + dz * dz)
    if r <= 1e-12 * h:
        return
    ux, uy, uz = dx / r, dy / r, dz / r
    if chi > 0.0 and angle[q] >= 0.0 and colour[q] > 0.0:
        d2 = cubic_w_slopes(r, h)[1]
        s = mu * colour[q] * psi[q] / rho0
        _add_block(wall, i, s * max(d2, 0.0), 0.0, ux, uy, uz)
    if gamma[q] > 0.0:
        s = gamma[q] * psi[q]
        g = adhesion_g(r, h)
        slope = 0.0 if r <= 0.5 * h or r > h else -0.02 / h**5 * (r - 0.75 * h)
        _add_block(solid, i, s * abs(slope), s * g / r, ux, uy, uz)
        f = adhesion_liu(gamma[q], psi[q], (dx, dy, dz), r, h)
        for c in range(3):
            a[i, c] += f[c]


@njit(cache=True, parallel=True)
def pair_blocks(x, rho, normals, bnd, const, nb):  # wide: the step's state and bundles
    """The step's Linearised arrays (module doc) at its start x, and the tension's explicit
    acceleration there. unit and pair are float32: they make an approximate Jacobian, and half
    the bytes are half of what each product reads."""
    ff_start, ff_nbr, _ = nb.ff
    fb_start, fb_nbr, _ = nb.fb
    xb, psi, colour, angle, gamma = bnd.x, bnd.psi, bnd.colour, bnd.angle, bnd.adhesion
    rho0, h, mu, chi = const.rho0, const.h, const.mu, const.curvature
    # The pair's scalars as an array: a prange body cannot take `const` (its gravity is a tuple).
    coef = np.array(
        [const.m, rho0, h, mu, const.cohesion, chi, 1.0 if const.density_spline else 0.0]
    )
    n = x.shape[0]
    pairs = ff_nbr.shape[0]
    unit = np.zeros((pairs, 3), np.float32)
    pair = np.zeros((pairs, 5), np.float32)
    wall = np.zeros((n, 6))
    solid = np.zeros((n, 6))
    diagonal = np.empty((n, 6))
    accel = np.zeros((n, 3))
    for i in prange(n):
        diag = np.zeros((4, 6))
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            if j != i:
                _pair(i, j, k, x, rho, normals, coef, unit, pair, diag, accel)
        for k in range(fb_start[i], fb_start[i + 1]):
            _solid_pair(i, fb_nbr[k], x, xb, psi, colour, angle, gamma, coef, wall, solid, accel)
        # The diagonal block of K: sum C + solid_i + l_i (sum H + wall_i) + sum w H, l_i = sum w
        # (the diagonal of L D, and of D L).
        for c6 in range(6):
            diagonal[i, c6] = (
                diag[0, c6] + solid[i, c6] + diag[3, 0] * (diag[1, c6] + wall[i, c6]) + diag[2, c6]
            )
    return unit, pair, wall, solid, diagonal, accel


@njit(cache=True, parallel=True)
def inverse_blocks(diagonal, dt):
    """The preconditioner at dt: each particle's diagonal block of I + dt^2 K, inverted."""
    n = diagonal.shape[0]
    inverse = np.empty((n, 3, 3))
    dt2 = dt * dt
    for i in prange(n):
        block = np.empty(6)
        for c6 in range(6):
            block[c6] = dt2 * diagonal[i, c6] + (1.0 if c6 < 3 else 0.0)
        _invert(block, inverse, i)
    return inverse


def linearise(x, rho, normals, bnd, const, nb) -> tuple[Linearised, np.ndarray]:
    """The tension linearised at the step's start x (module doc), and its acceleration there:
    what every dt of the step shares."""
    *parts, tension = pair_blocks(x, rho, normals, bnd, const, nb)
    return Linearised(*parts), tension


def at_step(lin: Linearised, dt: float) -> TensionSystem:
    """I + dt^2 K of `lin` at dt: the pair blocks shared, only the preconditioner made anew."""
    return TensionSystem(lin.unit, lin.pair, lin.wall, lin.solid, inverse_blocks(lin.diagonal, dt))


@njit(cache=True, parallel=True)
def _first_gather(v, unit, pair, wall, solid, nb):
    """Per particle: C v = sum_j C_ij (v_i - v_j) + solid_i v_i, D v and L v."""
    ff_start, ff_nbr, _ = nb.ff
    n = v.shape[0]
    cv = np.empty((n, 3))
    dv = np.empty((n, 3))
    lv = np.empty((n, 3))
    for i in prange(n):
        vix, viy, viz = v[i, 0], v[i, 1], v[i, 2]
        cx = cy = cz = dx = dy = dz = lx = ly = lz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            wx, wy, wz = vix - v[j, 0], viy - v[j, 1], viz - v[j, 2]
            ux, uy, uz = unit[k, 0], unit[k, 1], unit[k, 2]
            a = _along(pair[k, 0], pair[k, 1], ux, uy, uz, wx, wy, wz)
            b = _along(pair[k, 2], pair[k, 3], ux, uy, uz, wx, wy, wz)
            w = pair[k, 4]
            cx, cy, cz = cx + a[0], cy + a[1], cz + a[2]
            dx, dy, dz = dx + b[0], dy + b[1], dz + b[2]
            lx, ly, lz = lx + w * wx, ly + w * wy, lz + w * wz
        b = _times(wall[i], vix, viy, viz)
        e = _times(solid[i], vix, viy, viz)
        cv[i, 0], cv[i, 1], cv[i, 2] = cx + e[0], cy + e[1], cz + e[2]
        dv[i, 0], dv[i, 1], dv[i, 2] = dx + b[0], dy + b[1], dz + b[2]
        lv[i, 0], lv[i, 1], lv[i, 2] = lx, ly, lz
    return cv, dv, lv


@njit(cache=True, parallel=True)
def _second_gather(v, cv, dv, lv, unit, pair, wall, dt, nb):  # wide: the system's parts
    """(I + dt^2 K) v from the first gather: v + dt^2 (C v + (L D v + D L v) / 2)."""
    ff_start, ff_nbr, _ = nb.ff
    n = v.shape[0]
    out = np.empty((n, 3))
    dt2 = dt * dt
    for i in prange(n):
        sx = sy = sz = 0.0
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            w = pair[k, 4]
            b = _along(
                pair[k, 2],
                pair[k, 3],
                unit[k, 0],
                unit[k, 1],
                unit[k, 2],
                lv[i, 0] - lv[j, 0],
                lv[i, 1] - lv[j, 1],
                lv[i, 2] - lv[j, 2],
            )
            sx += w * (dv[i, 0] - dv[j, 0]) + b[0]
            sy += w * (dv[i, 1] - dv[j, 1]) + b[1]
            sz += w * (dv[i, 2] - dv[j, 2]) + b[2]
        b = _times(wall[i], lv[i, 0], lv[i, 1], lv[i, 2])
        out[i, 0] = v[i, 0] + dt2 * (cv[i, 0] + 0.5 * (sx + b[0]))
        out[i, 1] = v[i, 1] + dt2 * (cv[i, 1] + 0.5 * (sy + b[1]))
        out[i, 2] = v[i, 2] + dt2 * (cv[i, 2] + 0.5 * (sz + b[2]))
    return out


def apply(v: np.ndarray, system: TensionSystem, dt: float, nb) -> np.ndarray:
    """(I + dt^2 K) v, matrix-free (module doc)."""
    s = system
    cv, dv, lv = _first_gather(v, s.unit, s.pair, s.wall, s.solid, nb)
    return _second_gather(v, cv, dv, lv, s.unit, s.pair, s.wall, dt, nb)


@njit(cache=True, parallel=True)
def precondition(r, inverse):
    """z_i = inverse_i r_i."""
    n = r.shape[0]
    z = np.empty((n, 3))
    for i in prange(n):
        for p in range(3):
            z[i, p] = (
                inverse[i, p, 0] * r[i, 0] + inverse[i, p, 1] * r[i, 1] + inverse[i, p, 2] * r[i, 2]
            )
    return z


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """sum a * b in NumPy's fixed order (not BLAS, whose threads may regroup it)."""
    return float(np.sum(a * b))


def solve(
    rhs: np.ndarray,
    system: TensionSystem,
    dt: float,
    nb,
    scale: np.ndarray | None = None,
    tolerance: float = TOLERANCE,
) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients on (I + dt^2 K) v = rhs from v = 0 (whose first
    iteration is the best multiple of the preconditioned rhs, without a product to start), to
    TOLERANCE of the preconditioned norm of `scale` (default: rhs); (v, iterations)."""
    v = np.zeros_like(rhs)
    r = rhs.copy()
    z = precondition(r, system.inverse)
    p = z.copy()
    rz = _dot(r, z)
    ref = rz if scale is None else _dot(scale, precondition(scale, system.inverse))
    goal = tolerance * tolerance * ref
    iterations = 0
    while iterations < MAX_ITERATIONS and rz > goal:
        ap = apply(p, system, dt, nb)
        alpha = rz / _dot(p, ap)
        v += alpha * p
        r -= alpha * ap
        z = precondition(r, system.inverse)
        rz, rz_old = _dot(r, z), rz
        p = z + (rz / rz_old) * p
        iterations += 1
    return v, iterations


def acceleration(v, a_free, lin: Linearised, tension, dt: float, nb):  # wide: step state
    """The non-pressure acceleration with the tension implicit, from a_free, the rest (gravity,
    viscosity, friction; and any known force, such as the last pressure acceleration) and the
    step's linearised tension (`linearise`): dv / dt with (I + dt^2 K) (v + dv) = v + dt (a_free
    + the tension at x) (module doc), solved for the change dv, so that the solve's tolerance is
    one of the step's change, not of v; and the solver's iterations."""
    if len(v) == 0:
        return a_free, 0
    system = at_step(lin, dt)
    rhs = dt * (a_free + tension) - (apply(v, system, dt, nb) - v)
    dv, iterations = solve(rhs, system, dt, nb)
    return dv / dt, iterations


def corrected(accel, v, a_free, x, rho, wall_normals, bnd, const, dt: float, nb):  # wide: state
    """One Newton step on the backward-Euler equations from `accel` (acceleration's): with
    dv0 = dt accel and x1 = x + dt (v + dv0) the predicted end positions, the tension and K
    are made again at x1 (the normals' fluid share too, their wetting solids' share
    `wall_normals` kept from the step's start) and (I + dt^2 K1) e = dt (a_free + the tension at
    x1) - dv0 solved for the correction e, to TOLERANCE of the step's change dv0: the
    residual is the nonlinear one, so the step's end balances the tension where it ends, not
    where it began (docs/method.md: the Laplace pressure at long steps). (dv / dt, iterations)."""
    if len(v) == 0:
        return accel, 0
    dv0 = dt * accel
    x1 = x + dt * (v + dv0)
    normals = wall_normals
    if const.curvature > 0:
        normals = normals + normals_at(x1, rho, const.m, const.mu, const.h, nb)
    lin, tension = linearise(x1, rho, normals, bnd, const, nb)
    system = at_step(lin, dt)
    residual = dt * (a_free + tension) - dv0
    e, iterations = solve(residual, system, dt, nb, scale=dv0, tolerance=CORRECTION_TOLERANCE)
    return accel + e / dt, iterations


@njit(cache=True, parallel=True)
def normals_at(x, rho, m, mu, h, nb):
    """Seed eq. (4)'s fluid share (passes.surface_normals) at positions x on the step's lists
    and densities: surface_normals reads the gradients the lists hold, those of the step's
    start. Pairs that moved beyond h drop out; pairs that came within it stay unseen."""
    ff_start, ff_nbr, _ = nb.ff
    n = x.shape[0]
    out = np.zeros((n, 3))
    for i in prange(n):
        for k in range(ff_start[i], ff_start[i + 1]):
            j = ff_nbr[k]
            dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r <= 1e-12 * h or r > h:
                continue
            f = mu * m / rho[j] * cubic_w_slopes(r, h)[0] / r
            out[i, 0] += f * dx
            out[i, 1] += f * dy
            out[i, 2] += f * dz
    return out
