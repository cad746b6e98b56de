"""Small scenes and the loops that run them, for the physics tests; bench/drop_scale.py runs the
drop on a board (drop_scene, settle) over sizes and coefficients."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baker import scene_io
from baker.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]


def tank_scene(r=0.025, fluid_max=(0.6, 0.6, 0.4), tank=(0.6, 0.6, 0.7), **extra) -> dict:
    doc = {
        "scene": {"domain": {"min": [-0.1, -0.1, -0.1], "max": [t + 0.1 for t in tank]}},
        "fluid": {
            "particle_radius": r,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "box", "min": [0, 0, 0], "max": list(fluid_max)}],
        },
        "boundary": [{"shape": "box", "min": [0, 0, 0], "max": list(tank), "inside": True}],
    }
    for key, value in extra.items():
        scene_io.apply_override(doc, f"{key}={value}")
    return doc


def simulate(doc: dict, frames: int, scene_dir: Path = Path("."), on_frame=None):
    """Run `frames` frames; returns the simulation and the list of every step's stats."""
    scene = scene_io.validate(doc)
    sim = Simulation(scene, scene_dir)
    steps = []
    first = scene.scene.frames[0]
    for f in range(first + 1, first + frames + 1):
        target = scene.frame_time(f)
        while sim.state.t < target:
            steps.append(sim.step(target))
        if on_frame:
            on_frame(f, sim)
    return sim, steps


def principal_axis_ratio(x: np.ndarray) -> float:
    c = x - x.mean(axis=0)
    ev = np.linalg.eigvalsh(c.T @ c / len(x))
    return float(np.sqrt(ev.min() / ev.max()))


def drop_scene(
    r: float,
    cohesion=None,
    curvature=None,
    adhesion=0.0,
    friction=0.0,
    nu=None,
    sigma=None,
    height=0.55,
    capillary=None,
):
    """The ball of radius R = 10 r, its bottom `height` R above a board 6 R wide and 0.6 R thick."""
    R = 10 * r
    fluid = {
        "particle_radius": r,
        "source": [{"shape": "sphere", "center": [0, 0, (1 + height) * R], "radius": R}],
    }
    given = (("cohesion", cohesion), ("curvature", curvature), ("sigma", sigma))
    tension = {k: v for k, v in given if v is not None}
    if tension:
        fluid["surface_tension"] = tension
    if nu is not None:
        fluid["viscosity"] = nu
    board = {"shape": "box", "min": [-3 * R, -3 * R, -0.6 * R], "max": [3 * R, 3 * R, 0.0]}
    if adhesion:
        board["adhesion"] = adhesion
    if friction:
        board["friction"] = friction
    doc = {
        "scene": {"domain": {"min": [-5 * R, -5 * R, -R], "max": [5 * R, 5 * R, 5 * R]}},
        "fluid": fluid,
        "boundary": [board],
    }
    if capillary is not None:
        doc["time_step"] = {"capillary": capillary}
    return doc


def settle(doc: dict, sim_time: float, relax: float = 0.0):
    """Run `sim_time` seconds at 24 fps; returns (sim, steps). With `relax` > 0 the drop first
    runs that long without gravity and starts from rest in the shape it relaxed to (a start
    without the lattice-filled ball's jolt); the steps and sim_time count from there."""
    sim = Simulation(scene_io.validate(doc), ROOT)
    frame = 1 / 24

    def run(until: float, steps: list) -> None:
        while sim.state.t < until - 1e-12:
            target = min(until, (round(sim.state.t / frame) + 1) * frame)
            while sim.state.t < target - 1e-12:
                steps.append(sim.step(target))

    if relax > 0:
        gravity = sim.gravity.copy()
        sim.gravity[:] = 0.0
        run(relax, [])
        sim.state.v[:] = 0.0
        sim.gravity[:] = gravity
    steps: list = []
    run(sim.state.t + sim_time, steps)
    return sim, steps
