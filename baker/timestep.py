"""Adaptive time steps, seed eqs. (8)-(10), landing exactly on output frame times.

dt is the least of dt_max, the CFL bound, the force bound (Monaghan's lambda_f sqrt(h / a_max);
the seed's eq. (9) prints lambda_f h / f_max, whose units are s^2) and two bounds of our own for
explicit terms that are stiff: the capillary bound capillary / omega_c (cohesion and curvature)
and the viscous bound viscous / omega_v (viscosity and boundary friction). omega_c and omega_v are
the fastest oscillation and decay rate of those terms linearised on the rest lattice, computed
once a bake; docs/method.md ("The time-step bounds on the rest lattice") derives them and has
their measured stability limits.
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
    limit: str = "dt_max"  # what set dt: one of LIMITS


# What can set a step's dt (StepSize.limit, stats.jsonl's dt_limit): a bound, dt_max, time_step.dt
# in fixed mode, or "frame" for a step cut to under half of what those allow so that it lands on
# a frame time. A step shortened less, so that whole steps fill the time to the frame evenly, is
# named after the bound: that bound set how many steps the frame takes.
LIMITS = ("cfl", "force", "capillary", "viscous", "dt_max", "fixed", "frame")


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
    """omega_c (1/s), the fastest surface-tension oscillation on the rest lattice (docs/method.md),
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
    per unit kinematic viscosity (docs/method.md); 57.0 / h^2 for the cubic spline at spacing
    h / 2."""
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
        allowed, limit = ts.dt, "fixed"
    else:
        # min() keeps the first of equal bounds, in LIMITS' order.
        allowed, limit = min(
            zip((cfl, force, cap, visc, ts.dt_max), LIMITS[:5], strict=True), key=lambda p: p[0]
        )
    dt = allowed
    if remaining > 0 and math.isfinite(dt) and dt > 0:
        steps = max(1, math.ceil(remaining / dt - 1e-9))
        dt = remaining / steps
        if dt < 0.5 * allowed:
            limit = "frame"
    return StepSize(
        dt=dt,
        cfl_bound=cfl,
        force_bound=force,
        capillary_bound=cap,
        viscous_bound=visc,
        limit=limit,
    )
