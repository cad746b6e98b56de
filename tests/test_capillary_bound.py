"""The capillary time-step bound (time_step.capillary, baker/timestep.py) against strong cohesion.

The cube of examples/cube_to_sphere (768 particles, r = 0.05 m, zero gravity) with cohesion =
curvature = 10: omega_c = 294 1/s. bench/cohesion_dt.py has the whole table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_sph as ref
from conftest import ROOT
from physics_util import principal_axis_ratio

from baker import scene_io, timestep
from baker.boundary import lattice_sum_w
from baker.reference import COHESION_SPLINES, cohesion_slope_np
from baker.solver import Simulation

CUBE = ROOT / "examples/cube_to_sphere/scene.toml"
STRONG = 10.0


def cube(c: float, sim_time: float, fps: float = 24, **time_step) -> Simulation:
    overrides = [
        f"fluid.surface_tension.cohesion={c}",
        f"fluid.surface_tension.curvature={c}",
        f"scene.fps={fps}",
        f"scene.frames=[1, {round(sim_time * fps) + 1}]",
    ] + [f"time_step.{k}={v}" for k, v in time_step.items()]
    scene, _ = scene_io.load(CUBE, overrides)
    return Simulation(scene, CUBE.parent)


def run(sim: Simulation):
    """Every step's stats, and (kinetic energy, fastest particle) per frame of the second half."""
    scene = sim.scene
    first, last = scene.scene.frames
    n0, steps, late = len(sim.state.x), [], []
    for f in range(first + 1, last + 1):
        target = scene.frame_time(f)
        while sim.state.t < target:
            steps.append(sim.step(target))
        v = sim.state.v
        if len(v) < n0 or not np.isfinite(v).all():
            break
        if f > (first + last) / 2:
            speed2 = (v**2).sum(axis=1)
            late.append((0.5 * sim.mass * speed2.sum(), math.sqrt(speed2.max())))
    return steps, np.array(late)


def shape(x: np.ndarray) -> tuple[float, float]:
    """(principal-axis ratio, largest distance from the centroid in m)."""
    return principal_axis_ratio(x), float(np.linalg.norm(x - x.mean(axis=0), axis=1).max())


def test_bound_is_off_without_surface_tension_or_capillary():
    assert timestep.capillary_frequency(0.0, 0.0, 1.0, 1000.0, 0.2, 0.2, 0.1) == 0.0
    sim = cube(0.0, 1 / 24, capillary=1.0)
    assert sim.omega_capillary == 0.0
    ts = sim.scene.time_step
    assert math.isinf(timestep.choose(ts, 0.2, 1.0, 1.0, 0.0, 0.0).capillary_bound)
    off = ts.model_copy(update={"capillary": 0.0})
    assert math.isinf(timestep.choose(off, 0.2, 1.0, 1.0, 0.0, 300.0).capillary_bound)
    on = timestep.choose(ts, 0.2, 0.0, 0.0, 0.0, 300.0)  # at rest: only capillary and dt_max
    assert on.capillary_bound == pytest.approx(1 / 300) and on.dt == pytest.approx(1 / 300)


def test_omega_c_adds_the_two_terms_and_scales_with_their_coefficients():
    args = (1.0, 1000.0, 0.2, 0.2, 0.1)  # mass, rho0, h, mu, spacing
    coh = timestep.capillary_frequency(1.0, 0.0, *args)
    curv = timestep.capillary_frequency(0.0, 1.0, *args)
    assert timestep.capillary_frequency(4.0, 0.0, *args) == pytest.approx(2 * coh)
    assert timestep.capillary_frequency(0.0, 9.0, *args) == pytest.approx(3 * curv)
    assert timestep.capillary_frequency(2.0, 3.0, *args) ** 2 == pytest.approx(
        2 * coh**2 + 3 * curv**2
    )
    # cohesion: 12 neighbours at sqrt(2) s and 8 at sqrt(3) s are springs; C' = 0 at s and at h
    r = np.array([0.1 * math.sqrt(2)] * 12 + [0.1 * math.sqrt(3)] * 8)
    assert coh**2 == pytest.approx(np.abs(cohesion_slope_np(r, 0.2)).sum())
    grid = np.linspace(1e-4, 0.2, 20001)
    for c, dcdr in COHESION_SPLINES.values():  # each spline's slope is its derivative
        slope = dcdr(grid, 0.2)
        numeric = np.gradient(c(grid, 0.2), grid)
        assert np.abs(slope - numeric)[2:-2].max() < 1e-4 * np.abs(slope).max()
    # The density spline's springs: its slope does not vanish on the shells, so the same
    # coefficient gives a larger omega_c (77.7 against 74.7 here).
    dens = timestep.capillary_frequency(1.0, 0.0, *args, spline="density")
    r_all = np.concatenate([[0.1] * 6, r])
    assert dens**2 == pytest.approx(np.abs(COHESION_SPLINES["density"][1](r_all, 0.2)).sum())


def test_curvature_eigenvalue_is_that_of_the_curvature_force():
    """Alternate lattice planes by +-eps along z (the fastest mode): the reference curvature
    acceleration of the middle particle is -chi mu m/rho0 lambda_max u."""
    h, s, rho0, chi = 0.2, 0.1, 1000.0, 3.0
    m = rho0 / lattice_sum_w(s, h)
    k = np.arange(-4, 5)
    x = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * s
    u = np.zeros_like(x)
    u[:, 2] = 1e-5 * (-1.0) ** np.round(x[:, 2] / s)
    x = x + u
    rho = np.full(len(x), rho0)  # this mode leaves densities unchanged to first order
    n = ref.normals(x, rho, m, h, h)
    none = np.zeros(0)
    a = ref.nonpressure(
        x, 0 * x, rho, n, np.zeros((0, 3)), none, none, none, m, rho0, h, 0, 0, chi, [0, 0, 0]
    )
    mid = len(x) // 2
    expected = -chi * h * m / rho0 * timestep.curvature_eigenvalue(s, h) * u[mid]
    assert np.allclose(a[mid], expected, rtol=1e-3, atol=1e-6 * abs(expected[2]))


@pytest.mark.slow
def test_fixed_dt_limit_is_a_few_over_omega_c():
    """omega_c is the right scale: a fixed dt of 1.5 / omega_c keeps the drop, 3.3 / omega_c
    (past the measured limit of 2.7-2.8 at this coefficient) throws particles out."""
    omega = cube(STRONG, 1 / 24).omega_capillary
    assert omega == pytest.approx(294, rel=0.01)
    results = {}
    for k in (1.5, 3.3):
        sim = cube(STRONG, 2.0, fps=10, mode='"fixed"', dt=k / omega)
        _, late = run(sim)
        results[k] = (sim, late)
    calm, late = results[1.5]
    assert calm.state.removed == 0 and late[:, 1].max() < 1.5
    ratio, spread = shape(calm.state.x)
    assert ratio > 0.9 and spread < 0.6
    wild, late = results[3.3]
    blown_up = wild.state.removed > 0 or not np.isfinite(wild.state.v).all()
    assert blown_up or late[:, 0].mean() > 10 * results[1.5][1][:, 0].mean()


@pytest.mark.slow
def test_force_bound_alone_lets_a_strong_drop_boil_the_capillary_bound_settles_it():
    """dt_max 0.05 s, so that only the bounds limit dt. The force bound follows the drop's
    accelerations: once the drop is calm it lets dt past the stability limit, the surface
    oscillations grow until the accelerations cut dt again, and the drop never settles. With
    capillary = 1, dt <= 1 / omega_c on every step and the drop settles, round and compact."""
    force = cube(STRONG, 3.0, dt_max=0.05, capillary=0.0)
    f_steps, f_late = run(force)
    capped = cube(STRONG, 3.0, dt_max=0.05, capillary=1.0)
    c_steps, c_late = run(capped)
    omega = capped.omega_capillary
    assert force.state.removed == capped.state.removed == 0  # boiling, not blowing up
    assert max(s.dt for s in f_steps) * omega > 2.9  # past the fixed-dt limit (about 2.8)
    assert all(s.dt <= (1 / omega) * (1 + 1e-12) for s in c_steps)
    assert np.mean([s.dt for s in c_steps]) > 0.9 / omega  # the bound limits (frames split it)
    assert f_late[:, 0].mean() > 3 * c_late[:, 0].mean()  # kinetic energy of the second half
    # The fastest particle's speed, averaged over the frames of the second half: boiling 1.2-1.5
    # m/s, settled 0.45-0.57, their ratio 2.3-3.2, over 46 pairs of runs whose initial positions
    # differ by up to 1e-12 m. Its maximum over those frames is chaotic, set by the one frame in
    # which a pair of surface particles snaps: 0.55-1.43 m/s in 44 such settled runs.
    assert f_late[:, 1].mean() > 2 * c_late[:, 1].mean()
    assert c_late[:, 1].mean() < 0.8
    ratio, spread = shape(capped.state.x)
    assert ratio > 0.93 and spread < 0.6  # the block was 0.74 m corner to centre
