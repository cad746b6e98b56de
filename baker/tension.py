"""Surface tension in N/m: Akinci's cohesion and curvature coefficients from sigma, by a fit to the
model's measured surface tension (bench/surface_tension_fit.py; docs/method.md has the data).

Units fix the scaling. Cohesion delta (m^4/(kg s^2)) gives accelerations delta rho0 and curvature
chi (m/s^2) ones of chi mu / h, independent of the particle size; the pressure jump they make
over a surface layer ~h thick at curvature 1/R is rho0 h^2 (.) / R, so

    sigma = rho0 h^2 (A_COHESION delta rho0 + A_CURVATURE chi mu / h)

with dimensionless A's. They were fitted (least squares in relative error) to the period of the
l = 2 oscillation of a zero-gravity drop of radius R = 8 r (269 particles) released as a prolate
ellipsoid (Rayleigh: omega^2 = 8 sigma / (rho0 R^3)), for seven pairs of coefficients. With
cohesion and curvature in the examples' ratio the fit is within 17 % of every measured drop from
R = 8 r to 12 r (cohesion = curvature = 0.5 to 3); curvature three times the cohesion
is 35 % off. The pressure inside a resting drop (Laplace, as the virial of every pair force)
is 0.47-0.78 of 2 sigma / R at R = 8 r to 16 r, not the 15 % asked for: the settled drop is a
soft solid held by cohesion, whose locked-in stress depends on how it came to rest, and the
oscillation's sigma includes its shear stiffness (docs/method.md). sigma is therefore the
surface tension that sets how fast drops of a few hundred to a thousand particles pull round:
a physical starting point, not a measurement.

Given sigma, the two coefficients keep the examples' ratio (delta = chi at rho0 = 1000 kg/m^3 and
mu = h, i.e. delta rho0 = RATIO chi mu / h).
"""

from __future__ import annotations

A_COHESION = 0.00487  # sigma / (rho0^2 h^2 delta), fitted at R = 8 r
A_CURVATURE = 7.08  # sigma / (rho0 h mu chi), fitted at R = 8 r
RATIO = 1000.0  # delta rho0 / (chi mu / h) when sigma sets both


def effective_sigma(
    cohesion: float, curvature: float, rest_density: float, h: float, mu: float
) -> float:
    """The fitted surface tension (N/m) of the coefficients at support h and normal scale mu."""
    return (
        rest_density
        * h
        * h
        * (A_COHESION * cohesion * rest_density + A_CURVATURE * curvature * mu / h)
    )


def coefficients(sigma: float, rest_density: float, h: float, mu: float) -> tuple[float, float]:
    """(cohesion delta, curvature chi) whose fitted surface tension is sigma (N/m), in RATIO."""
    curvature_accel = sigma / (rest_density * h * h * (RATIO * A_COHESION + A_CURVATURE))
    return RATIO * curvature_accel / rest_density, curvature_accel * h / mu
