"""Adhesion and friction, each alone (no cohesion, no curvature, the other term 0), change a
small bake measurably and in the direction their physics says."""

from __future__ import annotations

import numpy as np
from physics_util import simulate

from baker import scene_io
from baker.solver import Simulation

G = 9.81
FRAMES = 6  # 0.25 s at 24 fps


def hanging(adhesion: float) -> dict:
    """Three layers of fluid (r = 25 mm, 108 particles) just under a ceiling board,
    gravity down: the top layer sits one spacing below the board, inside the adhesion range."""
    return {
        "scene": {
            "frames": [1, 1 + FRAMES],
            "domain": {"min": [-0.5, -0.5, -1], "max": [0.5, 0.5, 0.8]},
        },
        "fluid": {
            "particle_radius": 0.025,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "box", "min": [-0.15, -0.15, 0.35], "max": [0.15, 0.15, 0.5]}],
        },
        "boundary": [
            {
                "shape": "box",
                "min": [-0.3, -0.3, 0.5],
                "max": [0.3, 0.3, 0.6],
                "adhesion": adhesion,
                "friction": 0.0,
            }
        ],
    }


def test_adhesion_alone_holds_fluid_under_a_ceiling():
    falls, _ = simulate(hanging(0.0), FRAMES)
    sticks, _ = simulate(hanging(50.0), FRAMES)
    x0 = np.array([0.35, 0.40, 0.45]).mean()  # mean height at t = 0
    t = FRAMES / 24
    # Without adhesion the block falls freely (within 1 cm over 0.31 m) and leaves the board.
    x = falls.state.x
    assert falls.state.removed == 0 and abs(x[:, 2].mean() - (x0 - G * t**2 / 2)) < 0.01
    assert (x[:, 2] > 0.4).sum() == 0
    # With adhesion the layer next to the board is held there, every particle of it within the
    # adhesion's reach h = 0.1 m of the board (z > 0.4): a hanging film.
    start = Simulation(scene_io.validate(hanging(50.0)), ".").state
    top = start.ids[start.x[:, 2] > 0.425]
    held = sticks.state.x
    assert len(top) > 0 and (held[np.isin(sticks.state.ids, top), 2] > 0.4).all()
    assert held[:, 2].mean() > x[:, 2].mean() + 0.05


def sliding(friction: float) -> dict:
    """A thin block of fluid gliding at 1 m/s over a floor (gravity down, fluid viscosity the
    default): only friction against the floor can slow the whole block."""
    return {
        "scene": {
            "frames": [1, 1 + FRAMES],
            "domain": {"min": [-1, -0.5, -0.2], "max": [1, 0.5, 0.6]},
        },
        "fluid": {
            "particle_radius": 0.025,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [
                {
                    "shape": "box",
                    "min": [-0.5, -0.15, 0.05],
                    "max": [-0.2, 0.15, 0.15],
                    "velocity": [1.0, 0.0, 0.0],
                }
            ],
        },
        "boundary": [
            {
                "shape": "box",
                "min": [-1, -0.5, -0.1],
                "max": [1, 0.5, 0.0],
                "friction": friction,
                "adhesion": 0.0,
            }
        ],
    }


def test_friction_alone_slows_fluid_sliding_on_a_floor():
    free, _ = simulate(sliding(0.0), FRAMES)
    rough, _ = simulate(sliding(0.01), FRAMES)
    # Without friction the floor exerts no tangential force: the block keeps its 1 m/s.
    assert abs(free.state.v[:, 0].mean() - 1.0) < 0.01
    assert free.state.x[:, 0].max() > 0.0  # its front, at -0.25 m, went 1 m/s * 0.25 s on
    # With friction (nu_b = 0.01 m^2/s) it has lost most of its speed, but not reversed.
    vx = rough.state.v[:, 0].mean()
    assert 0.0 < vx < 0.5, vx
    assert rough.state.x[:, 0].max() < free.state.x[:, 0].max() - 0.05
