"""Surface tension in N/m: the cohesion and curvature coefficients from sigma, by a fit to the
model's measured surface tension (bench/surface_tension_fit.py; docs/method.md has the data).

sigma acts on the density spline (kernels.cohesion_density_c), not Akinci's: with Akinci's spline
a settled drop is a soft solid held by cohesion, whose core pressure is 0.47-0.78 of 2 sigma / R
and depends on how it came to rest. On the density spline the pressure solve absorbs cohesion in
the bulk, the drop stays a liquid (a torsional kick decays without swinging back), and its
pressure jump and its l = 2 period give the same sigma.

Units fix the scaling. The coefficients give accelerations (cohesion delta rho0, curvature
chi mu / h) independent of the particle size, and the jump they make over a surface layer ~h
thick at curvature 1/R is rho0 h^2 (.) / R. With cohesion and curvature in a fixed ratio,
delta rho0 = RATIO chi mu / h,

    sigma = SIGMA_PER_CURVATURE rho0 h mu chi

with one dimensionless constant, fitted (geometric mean) to the Laplace pressure and the l = 2
period of zero-gravity drops of R = 10, 12 and 16 particle radii. RATIO is where the two measures
agree: more cohesion stiffens the oscillation beyond the pressure jump (docs/method.md).
"""

from __future__ import annotations

SIGMA_PER_CURVATURE = 2.74  # sigma / (rho0 h mu chi) on the density spline, at RATIO (fit: 2.739)
RATIO = 250.0  # delta rho0 / (chi mu / h) when sigma sets both


def coefficients(sigma: float, rest_density: float, h: float, mu: float) -> tuple[float, float]:
    """(cohesion delta, curvature chi) whose measured surface tension is sigma (N/m), in RATIO,
    for cohesion on the density spline."""
    chi = sigma / (SIGMA_PER_CURVATURE * rest_density * h * mu)
    return RATIO * chi * mu / (h * rest_density), chi
