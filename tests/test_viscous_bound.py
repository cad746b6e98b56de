"""The viscous time-step bound (time_step.viscous, baker/timestep.py) and the radius-scaled default
viscosity (scene.default_viscosity).

omega_v = 57.0 nu / h^2 is the fastest decay rate of the explicit viscosity on the rest lattice;
forward Euler is stable below omega_v dt = 2 (bench/viscous_dt.py measured 2.05-2.09 on a drop
and 2.6 on a block in a tank, the same at r = 5 cm and r = 1 mm).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_sph as ref

from baker import scene_io, timestep
from baker.boundary import lattice_sum_w
from baker.scene import default_viscosity
from baker.solver import Simulation


def ball(nu: float, r: float = 0.05, **time_step) -> Simulation:
    """A zero-gravity ball of 257 particles without surface tension, with 1 mm/s random velocities:
    only the viscosity acts, and its fastest mode grows from the noise when dt is too long."""
    doc = {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-1, -1, -1], "max": [1, 1, 1]}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 8 * r}],
        },
        "time_step": time_step,
    }
    sim = Simulation(scene_io.validate(doc), ".")
    rng = np.random.default_rng(1)
    sim.state.v = sim.state.v + rng.normal(0.0, 1e-3, sim.state.v.shape)
    return sim


def max_speed(sim: Simulation) -> float:
    return float(np.sqrt((sim.state.v**2).sum(axis=1).max()))


def test_viscous_rate_is_that_of_the_viscosity_force():
    """The fastest lattice mode (alternate planes moving by +-u along z): the reference viscosity
    acceleration of the middle particle is -omega_v u, and omega_v = 57.0 nu / h^2 at any size."""
    for r in (0.05, 0.001):
        h, s, rho0, nu = 4 * r, 2 * r, 1000.0, 0.3
        m = rho0 / lattice_sum_w(s, h)
        rate = timestep.viscous_rate(m, rho0, h, s)
        assert rate * h * h == pytest.approx(56.99, rel=1e-3)
        k = np.arange(-4, 5)
        x = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * s
        v = np.zeros_like(x)
        v[:, 2] = 1e-3 * (-1.0) ** np.round(x[:, 2] / s)
        a = ref.viscosity(x, v, np.full(len(x), rho0), m, h, nu)
        mid = len(x) // 2
        assert a[mid] == pytest.approx(-nu * rate * v[mid], rel=1e-6, abs=1e-12 * nu * rate)


def test_choose_takes_the_viscous_bound_when_it_is_the_smallest():
    ts = scene_io.validate(
        {"fluid": {"source": [{"shape": "sphere", "center": [0, 0, 4], "radius": 0.5}]}}
    ).time_step
    size = timestep.choose(ts, 0.2, 0.0, 0.0, 0.0, omega_capillary=100.0, omega_viscous=1000.0)
    assert size.viscous_bound == pytest.approx(1e-3) and size.dt == pytest.approx(1e-3)
    off = ts.model_copy(update={"viscous": 0.0})
    assert math.isinf(timestep.choose(off, 0.2, 0.0, 0.0, 0.0, 0.0, 1000.0).viscous_bound)


def test_viscous_bound_limits_dt_and_keeps_a_viscous_drop_calm():
    """nu = 0.5 m^2/s at r = 5 cm: 1 / omega_v = 1.4 ms, below every other bound. With the bound
    every step is limited by it and the noise decays; without it (dt_max = 3 / omega_v, which is
    what the force bound would allow a drop at rest) the fastest mode grows until particles fly."""
    calm = ball(0.5, dt_max=0.05)
    omega = calm.omega_viscous
    assert omega == pytest.approx(57.0 * 0.5 / 0.2**2, rel=1e-3)
    v0 = max_speed(calm)
    steps = [calm.step(calm.state.t + 0.05) for _ in range(10)]  # 0.5 s, about 36 steps a frame
    for st in steps:
        assert st.dt <= st.viscous_bound * (1 + 1e-12)
        assert st.viscous_bound < min(st.cfl_bound, st.force_bound, st.capillary_bound, 0.05)
    assert calm.state.removed == 0 and max_speed(calm) < 0.5 * v0
    wild = ball(0.5, dt_max=3.0 / omega, viscous=0.0)
    for _ in range(100):
        wild.step(wild.state.t + 3.0 / omega)
        if not np.isfinite(wild.state.v).all():
            break
    assert not np.isfinite(wild.state.v).all() or max_speed(wild) > 30 * v0


def test_default_viscosity_scales_with_the_radius():
    """0.01 at r = 5 cm; h^2 / nu scales as sqrt(h), like the force bound sqrt(h / g)."""
    assert default_viscosity(0.05) == pytest.approx(0.01)
    assert default_viscosity(0.001) == pytest.approx(0.01 * 0.02**1.5)
    ratios = []
    for r in (0.0005, 0.001, 0.005, 0.05):
        h = 4 * r
        viscous = 1.0 / (57.0 * default_viscosity(r) / h**2)
        force_at_rest = 0.25 * math.sqrt(h / 9.81)
        ratios.append(viscous / force_at_rest)
    # The same at every size (a scaled scene is the same simulation in units), and "twice the
    # force bound of fluid at rest" as scene.default_viscosity says, to its one figure.
    assert ratios == pytest.approx([ratios[0]] * len(ratios), rel=1e-12)
    assert 1.5 <= ratios[0] < 2.5, ratios
    doc = {
        "fluid": {
            "particle_radius": 0.001,
            "source": [{"shape": "sphere", "center": [0, 0, 4], "radius": 0.01}],
        }
    }
    assert scene_io.validate(doc).fluid.viscosity == pytest.approx(default_viscosity(0.001))
    doc["fluid"]["viscosity"] = 0.02
    assert scene_io.validate(doc).fluid.viscosity == 0.02
    resolved = scene_io.resolved_toml(scene_io.validate({**doc, "fluid": {**doc["fluid"]}}))
    assert "viscosity = 0.02" in resolved


def test_a_viscous_bound_below_dt_min_is_a_scene_error():
    with pytest.raises(Exception, match="time_step.viscous"):
        ball(50.0, r=0.001, dt_min=1e-6)
