"""Surface tension in N/m: the cohesion and curvature coefficients from sigma, by a fit to the
model's measured surface tension (bench/surface_tension_fit.py; docs/method.md has the data).

sigma acts on the density spline (kernels.cohesion_density_c), not Akinci's: with Akinci's spline
a settled drop is a soft solid held by cohesion, whose core pressure is 0.47-0.78 of 2 sigma / R
and depends on how it came to rest. On the density spline the pressure solve absorbs cohesion in
the bulk: a torsional kick swings back a third to a half as far (-0.18 to -0.23 of it against
-0.37 to -0.70), and the pressure jump is 0.93-1.14 of 2 sigma / R, reproducible, going as 1 / R.

Units fix the scaling. The coefficients give accelerations (cohesion delta rho0, curvature
chi mu / h) independent of the particle size, and the jump they make over a surface layer ~h
thick at curvature 1/R is rho0 h^2 (.) / R. With cohesion and curvature in a fixed ratio,
delta rho0 = RATIO chi mu / h,

    sigma = SIGMA_PER_CURVATURE rho0 h mu chi

with one dimensionless constant, fitted to the Laplace pressure and the l = 2 period of
zero-gravity drops of R = 10, 12 and 16 particle radii (the value whose largest error in either,
pressure jump or period, is least: 12 %). RATIO trades the two
measures against thin jets: at delta rho0 = 250 chi mu / h the pressure jump and the period gave
the same sigma (0.94-1.05), but the curvature term then sprayed a jet five particles across
(examples/tap_drip lost 417 of 965 particles at r = 5 mm); at 500 no jet sprays, and the period
gives 0.71-0.90 of the pressure's sigma (docs/method.md).
"""

from __future__ import annotations

SIGMA_PER_CURVATURE = 6.61  # sigma / (rho0 h mu chi) on the density spline, at RATIO (fit: 6.614)
RATIO = 500.0  # delta rho0 / (chi mu / h) when sigma sets both


def coefficients(sigma: float, rest_density: float, h: float, mu: float) -> tuple[float, float]:
    """(cohesion delta, curvature chi) whose measured surface tension is sigma (N/m), in RATIO,
    for cohesion on the density spline."""
    chi = sigma / (SIGMA_PER_CURVATURE * rest_density * h * mu)
    return RATIO * chi * mu / (h * rest_density), chi
