"""Adaptive time steps, seed eqs. (8)-(10), landing exactly on output frame times.

Deviation from the seed: eq. (9) prints lambda_f h / f_max, which has units of s^2; we use
Monaghan's form lambda_f sqrt(h / a_max). An optional capillary bound (strong cohesion is stiff:
the force bound alone lets Akinci's spline oscillate before accelerations grow large) limits dt to
capillary / omega_c, where omega_c^2 = delta m n max|C'(r)| is the frequency of a particle held by
n cohesion springs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baker.reference import cohesion_c_np
from baker.scene import TimeStep


@dataclass(frozen=True)
class StepSize:
    dt: float
    cfl_bound: float  # s, lambda_v h / v_max (inf at rest)
    force_bound: float  # s, lambda_f sqrt(h / a_max)
    capillary_bound: float  # s (inf when disabled)


def capillary_frequency(cohesion: float, mass: float, h: float, neighbours: int) -> float:
    """omega_c (1/s) of a particle held by `neighbours` cohesion springs of stiffness delta m C'."""
    if cohesion <= 0:
        return 0.0
    r = np.linspace(1e-6 * h, h, 4001)
    slope = np.abs(np.gradient(cohesion_c_np(r, h), r)).max()
    return math.sqrt(cohesion * mass * neighbours * slope)


def choose(
    ts: TimeStep,
    h: float,
    v_max: float,
    a_max: float,
    remaining: float,
    omega_capillary: float = 0.0,
) -> StepSize:
    """The next dt: min of the bounds and dt_max, then shortened so that whole steps fill the time
    left to the next frame evenly (no sliver step before a frame)."""
    cfl = ts.cfl * h / v_max if v_max > 0 else math.inf
    force = ts.force * math.sqrt(h / a_max) if a_max > 0 else math.inf
    cap = ts.capillary / omega_capillary if ts.capillary > 0 and omega_capillary > 0 else math.inf
    if ts.mode == "fixed":
        dt = ts.dt
    else:
        dt = min(cfl, force, cap, ts.dt_max)
    if remaining > 0 and math.isfinite(dt) and dt > 0:
        steps = max(1, math.ceil(remaining / dt - 1e-9))
        dt = remaining / steps
    return StepSize(dt=dt, cfl_bound=cfl, force_bound=force, capillary_bound=cap)
