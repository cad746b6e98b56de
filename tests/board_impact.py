"""A ball of fluid fired at a thin board, and what the board let through: the scene and the run
of tests/test_thin_board.py, which bench/thin_board.py runs over thicknesses, speeds and time
steps.

A ball of radius R = 10 r (515 particles at r = 1 mm: a 2 cm drop, a raindrop's speed) starts two
spacings above a square board 12 R wide and is fired straight down at it, gravity off. The board
is a box boundary `thickness` spacings thick (sampled as a hollow shell, its two faces that far
apart), or an open mesh square (one layer, no normals, so no collision net: pressure alone). A
run lasts until the ball's centre would have travelled 4 R past the board's surface, by which
time it has flattened into a sheet.

Measured over the run, after every step (positions after the safety net):
- crossed: particles that were at some step inside the board's footprint and below its mid-plane
  (those that end there, and those that went on through), and how many are below it at the end;
- the net: particles moved by passes.keep_out_of_solids per step (StepStats.kept_out), most in
  one step, total, and as a share of the particle-steps from first contact on (the ball starts
  within h of the board: the whole run);
- the closest approach: the lowest particle in the footprint, in spacings above the board's top
  face (fluid at rest sits at +1; the net holds particles at +0.5; below 0 is inside the board).

With `net=False` the net is off for the run (solver.COLLISION_GAP = -inf, restored after): what
the pressure solve does alone.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path


def board_scene(
    r: float,
    thickness: float,
    speed: float,
    gravity: bool = False,
    plane: Path | None = None,
    cfl: float | None = None,
) -> dict:
    """The ball (R = 10 r) two spacings above a board 12 R wide whose top face is z = 0, fired
    at -z with `speed`; the board is a box `thickness` spacings thick, or the open mesh `plane`."""
    s, R = 2 * r, 10 * r
    half = 6 * R
    fluid = {
        "particle_radius": r,
        # Measured with these, the defaults until 2026-12-20 (now 5 / 5; bench/RESULTS.md).
        "surface_tension": {"cohesion": 1.0, "curvature": 1.0},
        "source": [
            {
                "shape": "sphere",
                "center": [0.0, 0.0, R + 2 * s],
                "radius": R,
                "velocity": [0.0, 0.0, -speed],
            }
        ],
    }
    if plane is not None:
        board = {"shape": "mesh", "path": str(plane)}
    else:
        board = {"shape": "box", "min": [-half, -half, -thickness * s], "max": [half, half, 0.0]}
    doc = {
        "scene": {
            "gravity": [0.0, 0.0, -9.81 if gravity else 0.0],
            "domain": {"min": [-7 * R, -7 * R, -4 * R], "max": [7 * R, 7 * R, 8 * R]},
        },
        "fluid": fluid,
        "boundary": [board],
    }
    if cfl is not None:
        doc["time_step"] = {"cfl": cfl}
    return doc


def write_plane(folder: Path, half: float) -> Path:
    """A square at z = 0, two triangles (open: no inside, no normals, no net)."""
    path = Path(folder) / "plane.obj"
    path.write_text(
        f"v {-half} {-half} 0\nv {half} {-half} 0\nv {half} {half} 0\nv {-half} {half} 0\n"
        "f 1 2 3\nf 1 3 4\n"
    )
    return path


def fire(
    r: float = 0.001,
    thickness: float = 1.0,
    speed: float = 5.0,
    net: bool = True,
    plane: bool = False,
    gravity: bool = False,
    cfl: float | None = None,
    travel: float = 4.0,
) -> dict:
    """One run, until the ball's centre would have travelled `travel` R past the top face;
    returns its measurements (see the module doc)."""
    import numpy as np

    from baker import scene_io, solver

    s, R = 2 * r, 10 * r
    half = 6 * R
    mid = 0.0 if plane else -0.5 * thickness * s
    gap = solver.COLLISION_GAP
    with tempfile.TemporaryDirectory() as tmp:
        path = write_plane(Path(tmp), half) if plane else None
        doc = board_scene(r, thickness, speed, gravity, path, cfl)
        if not net:
            solver.COLLISION_GAP = -math.inf
        try:
            sim = solver.Simulation(scene_io.validate(doc), Path(tmp))
            n0 = len(sim.state.x)
            t_end = (2 * s + travel * R) / speed
            crossed: set[int] = set()
            lowest = math.inf
            steps, contact = [], None
            t0, c0 = time.perf_counter(), time.process_time()
            while sim.state.t < t_end - 1e-12:
                st = sim.step(t_end)
                steps.append(st)
                x = sim.state.x
                over = (np.abs(x[:, 0]) < half) & (np.abs(x[:, 1]) < half)
                z = x[over, 2]
                if len(z):
                    lowest = min(lowest, float(z.min()))
                    if contact is None and z.min() < 4 * r:  # within h of the top face
                        contact = len(steps) - 1
                    crossed.update(int(i) for i in sim.state.ids[over][z < mid])
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            solver.COLLISION_GAP = gap
    x = sim.state.x
    impact = steps[contact:] if contact is not None else []
    moved = sum(st.kept_out for st in impact)
    return {
        "r": r,
        "thickness": "plane" if plane else thickness,
        "speed": speed,
        "net": net and not plane,
        "gravity": gravity,
        "cfl": sim.scene.time_step.cfl,
        "particles": n0,
        "crossed": len(crossed),
        "below_at_end": int((x[:, 2] < mid).sum()),
        "removed": sum(st.removed for st in steps),
        "kept_out_total": sum(st.kept_out for st in steps),
        "kept_out_max": max((st.kept_out for st in steps), default=0),
        "kept_out_share": moved / max(1, sum(st.n for st in impact)),
        "closest": lowest / s,
        "steps": len(steps),
        "impact_steps": len(impact),
        "wall_s": wall,
        "cpu_s": cpu,
    }
