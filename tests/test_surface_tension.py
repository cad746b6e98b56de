"""Surface tension in N/m: fluid.surface_tension.sigma sets the cohesion and curvature coefficients
from the fit of baker/tension.py (measured by bench/surface_tension_fit.py), with cohesion on the
density spline; a resting drop's pressure and its l = 2 period both give sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tension_measures import (
    akinci_coefficients,
    first_period,
    lattice_ellipsoid,
    make_sim,
    pair_forces,
    quadrupole,
    resting_core,
    viscous_decay_rate,
    volume_radius,
)

from baker import scene_io, tension
from baker.errors import SceneError

WATER = 0.072


def doc(r: float = 0.000625, radius: float = 0.005, nu: float = 1e-5, **st) -> dict:
    return {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": st,
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": radius}],
        },
    }


def test_sigma_excludes_the_coefficients_and_the_error_names_both_keys():
    for key in ("cohesion", "curvature"):
        with pytest.raises(SceneError) as e:
            scene_io.validate(doc(sigma=WATER, **{key: 2.0}))
        assert "fluid.surface_tension.sigma" in str(e.value)
        assert f"fluid.surface_tension.{key}" in str(e.value)
    with pytest.raises(SceneError, match="sigma"):
        scene_io.validate(doc(sigma=-1.0))
    with pytest.raises(SceneError) as e:
        scene_io.validate(doc(sigma=WATER, spline="akinci2013"))
    assert "fluid.surface_tension.sigma" in str(e.value)
    assert "fluid.surface_tension.spline" in str(e.value)


def test_sigma_sets_both_coefficients_by_the_fit_and_round_trips():
    scene = scene_io.validate(doc(sigma=WATER))
    h = scene.support_radius
    delta, chi = scene.fluid.surface_tension.coefficients(1000.0, h)
    assert delta > 0 and chi > 0
    assert delta * 1000.0 == pytest.approx(tension.RATIO * chi)  # mu = h
    assert tension.SIGMA_PER_CURVATURE * 1000.0 * h * h * chi == pytest.approx(WATER)
    assert scene.fluid.surface_tension.cohesion_spline == "density"
    # Units: at fixed sigma the coefficients go as 1 / h^2 (accelerations, not forces).
    d2, c2 = scene.fluid.surface_tension.coefficients(1000.0, 2 * h)
    assert (d2, c2) == pytest.approx((delta / 4, chi / 4))
    # The resolved scene keeps sigma alone, and loads again to the same coefficients.
    text = scene_io.resolved_toml(scene)
    assert "sigma = 0.072" in text and "cohesion" not in text and "curvature" not in text
    again = scene_io.parse_document(text, ".toml", "resolved")
    assert scene_io.validate(again).fluid.surface_tension.coefficients(1000.0, h) == (delta, chi)
    # Without sigma, the coefficients are what the scene says.
    plain = scene_io.validate(doc(cohesion=2.0, curvature=3.0)).fluid.surface_tension
    assert plain.coefficients(1000.0, h) == (2.0, 3.0)
    assert plain.cohesion_spline == "akinci2013"
    chosen = scene_io.validate(doc(cohesion=2.0, spline="density")).fluid.surface_tension
    assert chosen.cohesion_spline == "density"


# The 5 mm water drop at R = 12 r and 16 r (tension.py fits the Laplace pressure at 10, 12, 16 r).
R12, R16 = 0.005 / 12, 0.005 / 16
# sigma's stated accuracy (docs/method.md, "Tested"): a resting drop's pressure within 15 % of
# 2 sigma / R, its l = 2 period within 15 % of Rayleigh's.
WITHIN = 0.15


@pytest.mark.slow
def test_water_drop_of_5_mm_oscillates_at_rayleighs_period_and_decays():
    """R = 5 mm, sigma = 0.072 N/m, released as a prolate ellipsoid (e = 0.15) of 2,155 particles
    (R = 16 r) in zero gravity: Rayleigh's l = 2 period 2 pi / sqrt(8 sigma / (rho0 R^3)) is
    92 ms. (The period comes out 6-13 % long at 10-16 r: docs/method.md.)"""
    scene = {**doc(r=R16, sigma=WATER), "time_step": {"dt_max": 0.002}}
    sim = make_sim(scene, lattice_ellipsoid(0.005, 2 * R16, 0.15))
    R = volume_radius(sim)
    assert abs(R - 0.005) < R16  # the 5 mm drop: the lattice places its surface to half a spacing
    assert sim.cohesion > 0 and sim.curvature > 0 and sim.cohesion_spline == "density"
    ts, qs = [0.0], [quadrupole(sim.state.x)]
    while sim.state.t < 0.17 - 1e-12:
        sim.step(min(0.17, sim.state.t + 0.001))
        ts.append(sim.state.t)
        qs.append(quadrupole(sim.state.x))
    period, decay = first_period(np.array(ts), np.array(qs))
    rayleigh = 2 * math.pi / math.sqrt(8 * WATER / (1000.0 * R**3))
    assert period == pytest.approx(rayleigh, rel=WITHIN)
    assert decay < 0.95  # the second swing is smaller than the first
    assert np.isfinite(sim.state.x).all()


# Akinci's spline at the coefficients of the same oscillation sigma at 12 r (2.169 / 2.169).
_DELTA, _CHI = akinci_coefficients(WATER, 1000.0, 4 * R12, 4 * R12)
AKINCI_WATER_12R = {"cohesion": _DELTA, "curvature": _CHI, "spline": "akinci2013"}


@pytest.mark.slow
@pytest.mark.parametrize("spline", ["density", "akinci2013"])
def test_resting_water_drop_holds_the_laplace_pressure(spline):
    """A 5 mm zero-gravity ball (R = 12 r, sigma = 0.072 N/m) settles (nu = 5e-5 m^2/s, as
    bench/surface_tension_fit.py): the pressure of its core, the virial of every pair force (the
    measure's forces are the baker's: the next test), is 2 sigma / R = 29 Pa within 15 %. The
    same ball on Akinci's spline, at the coefficients of the same oscillation sigma, is a soft
    solid whose core holds less (docs/method.md): it misses 2 sigma / R by more than 15 %, so
    the check tells the two apart."""
    st = {"sigma": WATER} if spline == "density" else AKINCI_WATER_12R
    sim = make_sim({**doc(r=R12, nu=5e-5, **st), "time_step": {"dt_max": 0.002}})
    assert sim.cohesion_spline == spline
    R = volume_radius(sim)
    assert abs(R - 0.005) < R12  # the 5 mm drop: the lattice places its surface to half a spacing
    samples, _ = resting_core(sim)
    ratio = np.mean([w["total"] for w in samples]) / (2 * WATER / R)
    assert (abs(ratio - 1) < WITHIN) == (spline == "density"), ratio


@pytest.mark.parametrize(
    "spline, form", [("density", "monaghan"), ("akinci2013", "monaghan"), ("density", "morris")]
)
def test_the_laplace_measures_pair_forces_are_the_bakers(spline, form):
    """bench/surface_tension_fit.py's pair_forces (the pair terms whose virial is the drop's
    mechanical pressure) sum, for every particle, to the accelerations of passes.py, on a shaken,
    moving state with arbitrary pressures: the measurement sees the forces the baker applies."""
    from baker import passes

    st = {"sigma": WATER} if spline == "density" else {"cohesion": 1.0, "curvature": 1.0}
    scene = doc(r=0.001, **st)
    scene["fluid"]["viscosity_form"] = form
    sim = make_sim(scene)
    assert sim.cohesion_spline == spline
    st = sim.state
    rng = np.random.default_rng(3)
    n = len(st.x)
    st.x = st.x + rng.uniform(-0.3, 0.3, (n, 3)) * 2 * 0.001
    st.v = rng.normal(0.0, 0.05, (n, 3))
    st.p = rng.uniform(0.0, 200.0, n)
    i, j, xij, forces = pair_forces(sim)
    assert set(forces) == {"pressure", "cohesion", "curvature", "viscosity"}

    def summed(f):
        return np.stack([np.bincount(i, c, n) - np.bincount(j, c, n) for c in f.T], 1) / sim.mass

    order, nb = sim._neighbours(st.x)
    x, v, p = st.x[order], st.v[order], st.p[order]
    walls = sim.walls.particles
    const = sim.constants._replace(gravity=(0.0, 0.0, 0.0))
    rho = passes.density(x, walls, const, nb)
    normals = passes.surface_normals(rho, const, nb)
    a_np = passes.nonpressure_acceleration(x, v, rho, normals, walls, const, nb)
    a_p = passes.pressure_acceleration(p, rho, walls, const, nb)
    a_mine = summed(forces["cohesion"] + forces["curvature"] + forces["viscosity"])[order]
    scale = np.abs(a_np).max()
    assert scale > 0 and np.abs(a_mine - a_np).max() < 1e-9 * scale
    # Each term on its own is not negligible in this state (so each one is checked).
    for name in ("cohesion", "curvature", "viscosity"):
        assert np.abs(summed(forces[name])).max() > 1e-3 * scale
    a_p_mine = summed(forces["pressure"])[order]
    assert np.abs(a_p_mine - a_p).max() < 1e-9 * np.abs(a_p).max()


@pytest.mark.parametrize("per_radius", [10, 16])
def test_the_viscosity_damps_the_l2_modes_own_flow_within_2x_of_lamb(per_radius):
    """Lamb's damping of a drop's l = 2 oscillation, 1 / tau = (l - 1)(2 l + 1) nu / R^2 =
    5 nu / R^2 (Lamb 1932, Hydrodynamics section 355), is the dissipation 2 mu e:e of the mode's
    irrotational flow. The baker's viscosity (passes.viscosity_standard_sph) on that flow over the
    5 mm drop's lattice sphere gives it within 2x (the issue's tolerance; about 1.3x at 10 and 16 r,
    all of it in the surface shell where the kernel is cut): the operator is right for the mode. A
    ringing drop still decays 7-14x faster at 16 r, under either viscosity form at most sizes
    (docs/method.md, "Damping of a ringing drop"; bench/ringing.py): particle-scale motion that
    the mode feeds, not the mode's flow, takes the excess, so no test of the ringing drop's own
    decay within 2x stands here."""
    r = 0.005 / per_radius
    sim = make_sim(doc(r=r, nu=1e-6, sigma=WATER))
    R = volume_radius(sim)
    rate = viscous_decay_rate(sim)
    lamb = 5 * 1e-6 / R**2
    assert 0.5 < rate / lamb < 2.0, (rate, lamb)
