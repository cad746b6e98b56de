"""Adaptive time steps, seed eqs. (8)-(10), landing exactly on output frame times.

Deviation from the seed: eq. (9) prints lambda_f h / f_max, which has units of s^2; we use
Monaghan's form lambda_f sqrt(h / a_max).

The capillary bound. Akinci's cohesion and curvature terms are explicit and stiff: a drop that has
settled has small accelerations, so the force bound lets dt grow until the surface-tension
oscillations go unstable (symplectic Euler needs omega dt < 2), and it only shrinks dt again once
the drop has started to boil. The bound dt <= capillary / omega_c (on by default) caps dt at a fixed
fraction of that limit, where omega_c is the fastest surface-tension oscillation on the rest
lattice (spacing, support h; computed once):

    omega_c^2 = delta m sum_j |C'(r_j)|  +  chi mu (m / rho0) lambda_max

The cohesion part counts every lattice neighbour j as a spring of stiffness delta m |C'(r_j)|
(C' vanishes at the rest spacing h/2 itself, so the exact lattice linearisation would miss what a
disordered fluid feels). lambda_max is the largest eigenvalue of the curvature term linearised on
the lattice: for a displacement wave of wave vector q, a_i = -chi sum_j (n_i - n_j) with
n_i = mu sum_k m/rho0 grad W_ik gives omega^2 = chi mu m/rho0 A(q) B(q), A = sum_j (1 - cos q.r_j),
B = sum_j (1 - cos q.r_j) Hess W(r_j). Measured on a zero-gravity cube (bench/cohesion_dt.py), a
fixed dt goes unstable at omega_c dt = 2.3-2.9 (cohesion 1-100, curvature 0-3 times cohesion; the
symplectic Euler limit of one spring is 2), while the force bound alone lets a calm drop reach
omega_c dt = 2.7-3.9. capillary = 1 keeps every such drop calm. On the density spline (cohesion
along (h / 24) |dW/dr|, whose slope does not vanish at h/2) the same spring count gives omega_c;
there a fixed dt stays stable to omega_c dt = 3.1-4.8 (cohesion 5 and 20, curvature 0-2 times
cohesion; bench/cohesion_dt.py --spline density), so capillary = 1 is further from the edge.

The viscous bound. The viscosity (and the boundary friction) is explicit as well: v_adv = v + dt
a_visc(v) is forward Euler on a diffusion, stable while dt lambda_max < 2, where lambda_max is the
fastest decay rate of the viscosity operator. On the rest lattice, a velocity wave v_j = u
cos(q.r_j) gives a_i = -M(q) u with M(q) = 2(d+2) nu m/rho0 sum_j (1 - cos q.r_j) |W'(r_j)| r_j
r_j^T / (r_j (r_j^2 + 0.01 h^2)); its largest eigenvalue (at q = pi/spacing along an axis) is
omega_v = 57.0 nu / h^2 for the cubic spline at h = 4r, so forward Euler's limit is 0.0351 h^2 /
nu. The adaptive step keeps dt <= viscous / omega_v (on by default), with nu the largest of the
fluid viscosity and any boundary friction: a wall stands in for the fluid missing on its side
(that is what the boundary volumes are calibrated for), so a particle next to a wall whose
friction equals nu sees about the rate of one inside the fluid. Measured with a fixed dt
(bench/viscous_dt.py): docs/method.md has the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baker.reference import (
    COHESION_SPLINES,
    cubic_dwdr_np,
    cubic_hessian_np,
    lattice_offsets,
)
from baker.scene import TimeStep


@dataclass(frozen=True)
class StepSize:
    dt: float
    cfl_bound: float  # s, lambda_v h / v_max (inf at rest)
    force_bound: float  # s, lambda_f sqrt(h / a_max)
    capillary_bound: float  # s (inf when disabled)
    viscous_bound: float  # s, viscous / omega_v (inf when disabled or without viscosity)


def _lattice_neighbours(spacing: float, h: float) -> np.ndarray:
    """Offsets (K,3) of the cubic lattice nodes within h of a node, the node itself excluded."""
    g = lattice_offsets(spacing, h * (1 + 1e-9))
    return g[np.linalg.norm(g, axis=1) > 0]


def _wave_vectors(spacing: float, samples: int = 9) -> np.ndarray:
    """Wave vectors q (Q,3) sampling [0, pi/spacing]^3, `samples` per axis."""
    axis = np.linspace(0.0, np.pi / spacing, samples)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)


def curvature_eigenvalue(spacing: float, h: float, samples: int = 9) -> float:
    """lambda_max (1/m^5) of the linearised curvature term on the rest lattice, per chi mu m/rho0:
    the largest eigenvalue of A(q) B(q) over wave vectors q in [0, pi/spacing]^3."""
    g = _lattice_neighbours(spacing, h)
    hess = cubic_hessian_np(g, h)
    c = 1.0 - np.cos(_wave_vectors(spacing, samples) @ g.T)  # (Q,K)
    b = np.einsum("qk,kab->qab", c, hess)
    return float((c.sum(1)[:, None] * np.linalg.eigvalsh(b)).max())


def capillary_frequency(
    cohesion: float,
    curvature: float,
    mass: float,
    rest_density: float,
    h: float,
    mu: float,
    spacing: float,
    spline: str = "akinci2013",
) -> float:
    """omega_c (1/s), the fastest surface-tension oscillation on the rest lattice (module doc),
    cohesion acting along `spline` (reference.COHESION_SPLINES); 0 when both terms are off."""
    omega2 = 0.0
    if cohesion > 0:
        r = np.linalg.norm(_lattice_neighbours(spacing, h), axis=1)
        slopes = np.abs(COHESION_SPLINES[spline][1](r, h))
        omega2 += cohesion * mass * float(slopes.sum())
    if curvature > 0:
        omega2 += curvature * mu * mass / rest_density * curvature_eigenvalue(spacing, h)
    return math.sqrt(omega2)


def viscous_rate(mass: float, rest_density: float, h: float, spacing: float) -> float:
    """omega_v / nu (1/m^2): the fastest decay rate of the viscosity operator on the rest lattice
    per unit kinematic viscosity (module doc); 57.0 / h^2 for the cubic spline at spacing h / 2."""
    g = _lattice_neighbours(spacing, h)
    r = np.linalg.norm(g, axis=1)
    stiff = 2.0 * (3 + 2) * mass / rest_density * np.abs(cubic_dwdr_np(r, h))
    stiff /= r * (r * r + 0.01 * h * h)
    springs = stiff[:, None, None] * g[:, :, None] * g[:, None, :]
    m = np.einsum("qk,kab->qab", 1.0 - np.cos(_wave_vectors(spacing) @ g.T), springs)
    return float(np.linalg.eigvalsh(m).max())


def choose(
    ts: TimeStep,
    h: float,
    v_max: float,
    a_max: float,
    remaining: float,
    omega_capillary: float = 0.0,
    omega_viscous: float = 0.0,
) -> StepSize:
    """The next dt: min of the bounds and dt_max, then shortened so that whole steps fill the time
    left to the next frame evenly (no sliver step before a frame)."""
    cfl = ts.cfl * h / v_max if v_max > 0 else math.inf
    force = ts.force * math.sqrt(h / a_max) if a_max > 0 else math.inf
    cap = ts.capillary / omega_capillary if ts.capillary > 0 and omega_capillary > 0 else math.inf
    visc = ts.viscous / omega_viscous if ts.viscous > 0 and omega_viscous > 0 else math.inf
    if ts.mode == "fixed":
        dt = ts.dt
    else:
        dt = min(cfl, force, cap, visc, ts.dt_max)
    if remaining > 0 and math.isfinite(dt) and dt > 0:
        steps = max(1, math.ceil(remaining / dt - 1e-9))
        dt = remaining / steps
    return StepSize(
        dt=dt, cfl_bound=cfl, force_bound=force, capillary_bound=cap, viscous_bound=visc
    )
