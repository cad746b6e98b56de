"""Surface tension in N/m: the cohesion and curvature coefficients from sigma.

sigma = SIGMA_PER_CURVATURE rho0 h mu chi, with cohesion and curvature in a fixed RATIO and
cohesion on the density spline (kernels.cohesion_density_c), where the pressure solve absorbs
cohesion in the bulk and a settled drop flows (on Akinci's spline it is a soft solid). The one
constant is fitted to the Laplace pressure and the l = 2 period of zero-gravity drops
(bench/surface_tension_fit.py); docs/method.md ("Surface tension in N/m") has the derivation, the
data and why RATIO is 500.
"""

from __future__ import annotations

SIGMA_PER_CURVATURE = 6.61  # sigma / (rho0 h mu chi) on the density spline, at RATIO (fit: 6.614)
RATIO = 500.0  # delta rho0 / (chi mu / h) when sigma sets both
# Akinci's spline, by its oscillation fit: sigma = rho0 h^2 (A delta rho0 + B chi mu / h)
# (bench/laplace_sigma.py --spline akinci2013, docs/method.md).
AKINCI_COHESION, AKINCI_CURVATURE = 0.00487, 7.08


def coefficients(sigma: float, rest_density: float, h: float, mu: float) -> tuple[float, float]:
    """(cohesion delta, curvature chi) whose measured surface tension is sigma (N/m), in RATIO,
    for cohesion on the density spline."""
    chi = sigma / (SIGMA_PER_CURVATURE * rest_density * h * mu)
    return RATIO * chi * mu / (h * rest_density), chi


def sigma_of_coefficients(
    delta: float, chi: float, rest_density: float, h: float, mu: float, spline: str
) -> float:
    """N/m: the surface tension that cohesion delta and curvature chi measure on `spline`; on the
    density spline, the curvature's share at RATIO scaled to the pair (coefficients inverted)."""
    if spline == "akinci2013":
        return (
            rest_density
            * h
            * h
            * (AKINCI_COHESION * delta * rest_density + AKINCI_CURVATURE * chi * mu / h)
        )
    cohesion_share = delta * h * rest_density / (RATIO * mu)
    return SIGMA_PER_CURVATURE * rest_density * h * mu * 0.5 * (chi + cohesion_share)
