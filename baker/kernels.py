"""SPH kernels as Numba device functions (support h; r is a distance in metres).

- cubic spline W (Monaghan's B-spline normalised to support h) and its gradient,
- Akinci et al. 2013 cohesion spline C(r), seed eq. (2), and capilla's density-slope cohesion
  spline (h / 24) |dW/dr| (used with `fluid.surface_tension.sigma`; docs/method.md),
- the seed's adhesion spline g(r), eq. (7).
The seed is Liu, Ye, Ban, Wang: "Surface Tension Fluid Simulation with Adapting Time Steps".
"""

from __future__ import annotations

import math

from numba import njit

PI = math.pi


@njit(cache=True, inline="always")
def cubic_w(r: float, h: float) -> float:
    q = r / h
    sigma = 8.0 / (PI * h * h * h)
    if q <= 0.5:
        return sigma * (6.0 * q * q * q - 6.0 * q * q + 1.0)
    if q <= 1.0:
        t = 1.0 - q
        return sigma * 2.0 * t * t * t
    return 0.0


@njit(cache=True, inline="always")
def cubic_grad_factor(r: float, h: float) -> float:
    """dW/dr / r, so that grad W(x_ij) = factor * x_ij (zero at r = 0)."""
    if r <= 1e-12 * h:
        return 0.0
    q = r / h
    sigma = 8.0 / (PI * h * h * h)
    if q <= 0.5:
        dwdq = sigma * (18.0 * q * q - 12.0 * q)
    elif q <= 1.0:
        t = 1.0 - q
        dwdq = -sigma * 6.0 * t * t
    else:
        return 0.0
    return dwdq / (h * r)


@njit(cache=True, inline="always")
def cohesion_c(r: float, h: float) -> float:
    """Akinci 2013 cohesion spline: repulsive (< 0) near 0, attractive (> 0) up to h."""
    if r <= 0.0 or r > h:
        return 0.0
    base = 32.0 / (PI * h**9)
    t = (h - r) ** 3 * r**3
    if r > 0.5 * h:
        return base * t
    return base * (2.0 * t - h**6 / 64.0)


@njit(cache=True, inline="always")
def cohesion_density_c(r: float, h: float) -> float:
    """Cohesion along the density kernel's slope, (h / 24) |dW/dr| (equal to Akinci's C at h / 2,
    attractive everywhere). Deviation from the seed: a pair force of this shape is what a uniform
    negative pressure gives on SPH densities, so in the bulk the pressure solve absorbs it and a
    settled drop flows; Akinci's spline makes it a soft solid (docs/method.md)."""
    return -cubic_grad_factor(r, h) * r * h / 24.0


@njit(cache=True, inline="always")
def adhesion_g(r: float, h: float) -> float:
    """The seed's adhesion spline, eq. (7): zero at h/2 and h, peak h^2/16 * 0.01/h^5 at 3h/4."""
    if r <= 0.5 * h or r > h:
        return 0.0
    d = r - 0.75 * h
    return 0.01 / h**5 * (-(d * d) + h * h / 16.0)
