"""A ball of fluid fired at a thin board, and what the board let through: the scene and the run
of tests/test_thin_board.py, which bench/thin_board.py runs over thicknesses, speeds and time
steps; and, at the end, a 5 mm water drop hitting a wetting board (tests/test_impact.py,
bench/impact.py: wetting_impact).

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


# A drop that wets the board: a 5 mm water drop at a low Weber number onto a board with a contact
# angle, gravity on (tests/test_impact.py, bench/impact.py). D_0 = 5 mm whatever the resolution:
# `radius` particle radii set r = 2.5 mm / radius.
WATER_SIGMA = 0.072  # N/m
WATER_NU = 1e-6  # m^2/s
WATER_RHO = 1000.0  # kg/m^3
DROP_DIAMETER = 0.005  # m


def impact_speed(weber: float, diameter: float = DROP_DIAMETER) -> float:
    """m/s: the speed v of We = rho v^2 D / sigma."""
    return math.sqrt(weber * WATER_SIGMA / (WATER_RHO * diameter))


def pasandideh_fard(weber: float, reynolds: float, theta_deg: float) -> float:
    """beta_max = D_max / D_0 = sqrt((We + 12) / (3 (1 - cos theta_a) + 4 We / sqrt(Re)))
    (Pasandideh-Fard, Qiao, Chandra & Mostaghimi 1996, eq. 6: surface energy and viscous
    dissipation in a boundary layer against the drop's kinetic energy)."""
    c = math.cos(math.radians(theta_deg))
    return math.sqrt((weber + 12.0) / (3.0 * (1.0 - c) + 4.0 * weber / math.sqrt(reynolds)))


def wetting_drop_scene(
    radius: float, weber: float, theta: float, viscosity: float = WATER_NU, friction: float = 0.0
):
    """The 5 mm drop of `radius` particle radii one spacing above a board (top face z = 0, 8 D_0
    wide, 4 spacings thick) of contact angle theta and `friction` (m^2/s; 0 free slip), fired
    down so that it arrives at `weber` (the start speed less what gravity adds over that
    spacing)."""
    r = 0.5 * DROP_DIAMETER / radius
    s, big_r = 2 * r, 0.5 * DROP_DIAMETER
    v = impact_speed(weber)
    start = math.sqrt(max(v * v - 2 * 9.81 * s, 0.0))
    half = 4 * DROP_DIAMETER
    return {
        "scene": {
            "name": "impact",
            "gravity": [0.0, 0.0, -9.81],
            "domain": {"min": [-half, -half, -8 * s], "max": [half, half, 3 * DROP_DIAMETER]},
        },
        "fluid": {
            "particle_radius": r,
            "viscosity": viscosity,
            "surface_tension": {"sigma": WATER_SIGMA},
            "source": [
                {
                    "shape": "sphere",
                    "center": [0.0, 0.0, big_r + s],
                    "radius": big_r,
                    "velocity": [0.0, 0.0, -start],
                }
            ],
        },
        "boundary": [
            {
                "shape": "box",
                "name": "board",
                "min": [-half, -half, -4 * s],
                "max": [half, half, 0.0],
                "contact_angle": theta,
                "friction": friction,
            }
        ],
    }


def footprint(x, spacing: float) -> dict:
    """What the drop looks like on the board now: base diameter (m: twice the largest distance
    from the drop's axis of the first layer's particles, those below 1.5 spacings, within a
    spacing of the liquid's floor at s / 2, plus a spacing for the surface half a spacing beyond
    their centres), particles on the board (above its top face, inside its 8 D_0 footprint), and
    the centre's thickness (m: the highest particle within a spacing of the axis, plus half a
    spacing, over the liquid's floor at z = s / 2)."""
    import numpy as np

    half = 4 * DROP_DIAMETER
    on = (x[:, 2] > 0.0) & (np.abs(x[:, 0]) < half) & (np.abs(x[:, 1]) < half)
    if not on.any():
        return {"base": 0.0, "on_board": 0, "centre": 0.0}
    axis = x[on, :2].mean(axis=0)
    rho = np.linalg.norm(x[:, :2] - axis, axis=1)
    low = on & (x[:, 2] < 1.5 * spacing)  # the first layer sits one spacing over the board
    base = 2 * float(rho[low].max()) + spacing if low.any() else 0.0
    near = on & (rho < spacing)
    centre = float(x[near, 2].max()) if near.any() else 0.0  # (top + s / 2) - s / 2
    return {"base": base, "on_board": int(on.sum()), "centre": centre}


def wetting_impact(
    radius: float = 10.0,
    weber: float = 7.0,
    theta: float = 90.0,
    duration: float = 0.08,
    every: float = 0.0005,
    viscosity: float = WATER_NU,
    friction: float = 0.0,
) -> dict:
    """The drop of wetting_drop_scene for `duration` s, its footprint every `every` s: the series
    (t, base, on_board, centre), the impact's We and Re from the drop's mean speed when it first
    comes within h of the board, D_0 from its volume, and the measures of the spread and recoil."""
    from baker import scene_io, solver

    doc = wetting_drop_scene(radius, weber, theta, viscosity, friction)
    with tempfile.TemporaryDirectory() as tmp:
        sim = solver.Simulation(scene_io.validate(doc), Path(tmp))
        s = sim.scene.spacing
        n0 = len(sim.state.x)
        d0 = (6 * n0 * s**3 / math.pi) ** (1 / 3)
        series, arrival = [], None
        c0 = time.process_time()
        t_next = 0.0
        while sim.state.t < duration - 1e-12:
            target = min(t_next + every, duration)
            while sim.state.t < target * (1 - 1e-12):
                sim.step(target)
                if arrival is None and sim.state.x[:, 2].min() < 2 * s:  # within h of the face
                    arrival = (sim.state.t, -float(sim.state.v[:, 2].mean()))
            t_next = target
            f = footprint(sim.state.x, s)
            series.append((sim.state.t, f["base"], f["on_board"], f["centre"]))
        cpu = time.process_time() - c0
    return summarise(series, arrival, n0, d0, s, theta, viscosity) | {
        "radius": radius,
        "steps": sim.state.steps,
        "cpu_s": cpu,
    }


def summarise(series, arrival, n0, d0, spacing, theta, viscosity) -> dict:
    """beta_max measured (the widest base over D_0) and Pasandideh-Fard's at the arrival's We
    and Re, the recoil (how far the base shrank after its widest, as a share of it: the narrowest
    base after the maximum), particles kept on the board at the end, the thinnest centre."""
    t_hit, v_hit = arrival if arrival is not None else (math.nan, math.nan)
    bases = [row[1] for row in series]
    k = max(range(len(bases)), key=bases.__getitem__)
    after = min(bases[k:])
    weber = WATER_RHO * v_hit * v_hit * d0 / WATER_SIGMA
    reynolds = v_hit * d0 / viscosity
    return {
        "particles": n0,
        "d0": d0,
        "spacing": spacing,
        "t_hit": t_hit,
        "v_hit": v_hit,
        "weber": weber,
        "reynolds": reynolds,
        "beta_max": bases[k] / d0,
        "t_max": series[k][0],
        "beta_pf": pasandideh_fard(weber, reynolds, theta),
        "recoil": 1.0 - after / bases[k],
        "t_recoil": series[k + bases[k:].index(after)][0],
        "kept": series[-1][2] / n0,
        "kept_min": min(row[2] for row in series) / n0,
        "thinnest": min(row[3] for row in series) / spacing,
        "series": series,
    }
