"""Small scenes and a loop that runs them, for the physics tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baker import scene_io
from baker.solver import Simulation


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
