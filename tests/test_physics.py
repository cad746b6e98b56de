"""Physics on small scenes: calm start, rest, surface tension, adhesion, momentum, time steps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT
from physics_util import principal_axis_ratio, simulate, tank_scene

from baker import scene_io
from baker.solver import Simulation


def test_calm_start_next_to_walls():
    sim = Simulation(scene_io.validate(tank_scene()), ROOT)
    rho = sim.fluid_density() / sim.rho0
    x = sim.state.x
    lo, hi, d = x.min(0), x.max(0), sim.scene.spacing
    at = np.stack(
        [
            x[:, 0] < lo[0] + d / 2,
            x[:, 0] > hi[0] - d / 2,
            x[:, 1] < lo[1] + d / 2,
            x[:, 1] > hi[1] - d / 2,
            x[:, 2] < lo[2] + d / 2,
        ],
        1,
    )
    walls = at[:, :2].any(1).astype(int) + at[:, 2:4].any(1) + at[:, 4]
    below_surface = x[:, 2] < hi[2] - 2 * d
    # A calm start: next to the walls the fluid reads rho0 within the solver's density tolerance,
    # so the first pressure solve has nothing to push off the walls (the calibration's goal,
    # baker/boundary.py).
    tolerance = sim.scene.solver.max_density_error
    for n, where, least in ((1, "a face", 100), (2, "an edge", 20), (3, "a corner", 4)):
        near = (walls == n) & below_surface
        assert near.sum() >= least
        assert np.abs(rho[near] - 1).max() < tolerance, f"fluid at {where} not at rho0"
    # Nowhere overdense at t = 0: no start-up jet.
    assert rho.max() < 1 + tolerance


@pytest.mark.slow
def test_resting_block_in_tank():
    doc = tank_scene(**{"scene.frames": "[1, 25]"})
    sim, steps = simulate(doc, 24)
    settled = steps[len(steps) // 2 :]
    max_err = sim.scene.solver.max_density_error
    assert np.mean([s.density_error for s in settled]) < max_err
    assert max(s.iterations for s in settled) < sim.scene.solver.max_iterations
    x = sim.state.x
    assert len(x) == len(sim.state.ids) and sim.state.removed == 0
    assert (x > 0).all() and (x[:, :2] < 0.6).all(), "a particle left the tank"
    assert steps[-1].v_max < 0.3  # settled, no sloshing from the start


@pytest.mark.slow
def test_cube_becomes_round_with_surface_tension():
    """The 1.2 x 0.8 x 0.8 m block (principal-axis ratio 0.66 at t = 0) in zero gravity: with
    surface tension it rounds past 0.9 in 1.5 s; without, it keeps its t = 0 shape."""
    path = ROOT / "examples/cube_to_sphere/scene.toml"

    def shape(x):
        return principal_axis_ratio(x), np.linalg.norm(x - x.mean(0), axis=1).max()

    ratios = {}
    for coh in (0.0, 2.0):
        scene, doc = scene_io.load(
            path,
            [
                f"fluid.surface_tension.cohesion={coh}",
                f"fluid.surface_tension.curvature={coh}",
                "scene.frames=[1, 37]",
            ],
        )
        start = shape(Simulation(scene, path.parent).state.x)
        sim, steps = simulate(doc, 36, path.parent)
        assert sim.state.t == pytest.approx(scene.frame_time(37)) and len(steps) >= 36
        assert sim.state.removed == 0
        ratios[coh] = (start, shape(sim.state.x))
    (ratio0, spread0), (ratio, spread) = ratios[0.0]
    assert 0.6 < ratio0 < 0.7  # an elongated block to begin with
    assert abs(ratio - ratio0) < 0.01 and abs(spread - spread0) < 0.01 * spread0, ratios
    (tension_ratio0, _), (tension_ratio, tension_spread) = ratios[2.0]
    assert tension_ratio0 == ratio0
    assert tension_ratio >= 0.9, ratios
    assert tension_spread < 0.75 * spread0  # compact: no corner sticks out


def test_momentum_conserved_without_gravity_and_boundary():
    doc = {
        "scene": {
            "gravity": [0, 0, 0],
            "domain": {"min": [-3, -3, -3], "max": [3, 3, 3]},
            "frames": [1, 4],
        },
        "fluid": {
            "particle_radius": 0.05,
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.4}],
        },
    }
    scene = scene_io.validate(doc)
    sim = Simulation(scene, ROOT)
    rng = np.random.default_rng(5)
    sim.state.v = rng.normal(0, 0.3, sim.state.x.shape)
    p0 = sim.state.v.sum(0)
    for f in range(2, 5):
        while sim.state.t < scene.frame_time(f):
            sim.step(scene.frame_time(f))
    drift = np.abs(sim.state.v.sum(0) - p0).max()
    assert drift < 1e-9 * len(sim.state.v), drift


def test_adaptive_steps_respect_bounds_and_land_on_frames():
    doc = tank_scene(
        r=0.03, fluid_max=(0.24, 0.6, 0.48), **{"scene.frames": "[1, 13]", "time_step.dt_max": 0.02}
    )
    times = {}
    sim, steps = simulate(doc, 12, on_frame=lambda f, s: times.__setitem__(f, s.state.t))
    dts = np.array([s.dt for s in steps])
    assert dts.max() / dts.min() > 1.5, "dt should follow the flow"
    for s in steps:
        assert s.dt <= s.cfl_bound * (1 + 1e-12)
        assert s.dt <= s.force_bound * (1 + 1e-12)
        assert s.dt <= sim.scene.time_step.dt_max * (1 + 1e-12)
    for f, t in times.items():
        assert abs(t - sim.scene.frame_time(f)) < 1e-9


BOARD_LO, BOARD_HI = np.array([-1.5, -1.5, 0.9]), np.array([1.5, 1.5, 1.1])


@pytest.fixture(scope="module")
def drop_runs():
    """Both drop-on-board scenes for one simulated second, with per-frame checks."""
    out = {}
    for name in ("scene.toml", "scene_no_tension.toml"):
        path = ROOT / "examples/drop_on_board" / name
        _, doc = scene_io.load(path, ["scene.frames=[1, 25]"])
        inside = []

        def check(f, sim, inside=inside):
            x = sim.state.x
            inside.append(int(np.all((x > BOARD_LO) & (x < BOARD_HI), axis=1).sum()))

        sim, _ = simulate(doc, 24, path.parent, on_frame=check)
        x = sim.state.x
        spread = np.percentile(np.linalg.norm(x[:, :2] - np.median(x[:, :2], 0), axis=1), 90)
        out[name] = dict(inside=inside, sim=sim, spread=spread)
    return out


@pytest.mark.parametrize("name", ["scene.toml", "scene_no_tension.toml"])
@pytest.mark.slow
def test_drop_on_board_never_leaks(drop_runs, name):
    assert max(drop_runs[name]["inside"]) == 0, "a fluid particle ended up inside the board"


@pytest.mark.slow
def test_drop_stays_on_board_and_spreads_less_with_surface_tension(drop_runs):
    tension = drop_runs["scene.toml"]
    loose = drop_runs["scene_no_tension.toml"]
    x = tension["sim"].state.x
    assert tension["sim"].state.removed == 0
    on_board = (x[:, 2] > BOARD_HI[2]) & np.all(np.abs(x[:, :2]) < 1.5, axis=1)
    assert on_board.mean() == 1.0
    # A slightly flattened drop: lower than the falling ball's 1 m diameter, but more than three
    # particle layers (0.1 m each) high: still a drop, not a film.
    height = x[:, 2].max() - BOARD_HI[2]
    assert 3 * 0.1 < height < 2 * 0.5, height
    assert tension["spread"] < 0.5 * loose["spread"], (tension["spread"], loose["spread"])


# Martin & Moyce (1952), Table 2: surge front Z = x / a against T = t sqrt(2 g / a).
MARTIN_MOYCE = [
    (0.84, 1.22),
    (1.19, 1.44),
    (1.43, 1.67),
    (1.63, 1.89),
    (1.83, 2.11),
    (1.98, 2.33),
    (2.20, 2.56),
    (2.51, 3.00),
    (2.83, 3.44),
    (3.11, 3.89),
]


@pytest.mark.slow
def test_dam_break_front_against_martin_moyce():
    """A 0.15 m x 0.30 m column in a thin slab (quasi-2D), r = 7.5 mm, nu = 0.01, dt_max 1 ms."""
    a, depth = 0.15, 0.06
    doc = {
        "scene": {
            "fps": 200,
            "frames": [1, 60],
            "gravity": [0, 0, -9.81],
            "domain": {"min": [-0.05, -0.05, -0.05], "max": [0.65, depth + 0.05, 0.4]},
        },
        "fluid": {
            "particle_radius": 0.0075,
            "viscosity": 0.01,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "box", "min": [0, 0, 0], "max": [a, depth, 2 * a]}],
        },
        "boundary": [{"shape": "box", "min": [0, 0, 0], "max": [0.6, depth, 0.35], "inside": True}],
        "time_step": {"dt_max": 0.001},
    }
    history = []

    def front(f, sim):
        x = sim.state.x
        assert np.all((x > 0) & (x < [0.6, depth, 0.35]), axis=1).all(), "fluid left the tank"
        lead = np.sort(x[:, 0])[-5:].mean()  # the few particles that lead, not one outlier
        history.append((sim.state.t * np.sqrt(2 * 9.81 / a), lead / a))

    sim, _ = simulate(doc, 59, on_frame=front)
    assert sim.state.removed == 0
    h = np.array(history)
    errors = [abs(np.interp(T, h[:, 0], h[:, 1]) - Z) / Z for T, Z in MARTIN_MOYCE if 1 <= T <= 3]
    assert len(errors) == 8
    assert max(errors) < 0.15, errors


@pytest.mark.slow
def test_dam_break_example_never_leaks_at_a_coarse_resolution():
    """examples/dam_break at r = 0.2 m (1,740 particles): the surge hits the far wall and climbs
    it within 1.5 s; no particle ever leaves the 12 m x 12 m x 8 m box."""
    path = ROOT / "examples/dam_break/scene.toml"
    _, doc = scene_io.load(path, ["fluid.particle_radius=0.2", "scene.frames=[1, 37]"])
    tank_lo, tank_hi = np.zeros(3), np.array([12.0, 12.0, 8.0])
    fronts = []

    def check(f, sim):
        x = sim.state.x
        assert np.all((x > tank_lo) & (x < tank_hi)), f"fluid left the tank by frame {f}"
        fronts.append(x[:, 0].max())

    sim, _ = simulate(doc, 36, path.parent, on_frame=check)
    assert sim.state.removed == 0
    assert max(fronts) > 11.0, "the surge never reached the far wall"
