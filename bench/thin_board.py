"""A ball of fluid fired at a thin board: does the wall hold by itself, or only through the net?

A ball of radius R = 10 r (515 particles, r = 1 mm by default: a 2 cm drop, a raindrop's speed)
starts two spacings above a square board 12 R wide and is fired straight down at it, gravity off.
The board is a box boundary `thickness` spacings thick (sampled as a hollow shell, its two faces
`thickness` spacings apart), or `--plane`: an open mesh square (one layer, no normals, so no
collision net: pressure alone). Each run lasts until the ball's centre would have travelled 4 R
past the board's surface, by which time it has flattened into a sheet.

Measured over the run, after every step (positions after the safety net):
- crossed: particles that were at some step inside the board's footprint and below its mid-plane
  (those that end there, and those that went on through), and how many are below it at the end;
- the net: particles moved by passes.keep_out_of_solids per step (StepStats.kept_out), most in
  one step, total, and as a share of the particle-steps from first contact on (the ball starts
  within h of the board: the whole run);
- the closest approach: the lowest particle in the footprint, in spacings above the board's top
  face (fluid at rest sits at +1; the net holds particles at +0.5; below 0 is inside the board).

`--no-net` runs with the net off (solver.COLLISION_GAP set to -inf in this process only): what the
pressure solve does alone; `--gap G` runs the net at G spacings instead of 0.5 (this process only).

    python bench/thin_board.py [--thickness 1,2,4] [--speeds 2,5,10] [--radius 0.001]
                               [--cfl 0.2,0.6] [--no-net | --both] [--plane] [--gravity]
                               [--gap 0.5] [--threads 1]

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--thickness", default="1,2,4", help="board thicknesses in spacings")
    ap.add_argument("--speeds", default="2,5,10", help="m/s")
    ap.add_argument("--radius", type=float, default=0.001, help="particle radius r, m")
    ap.add_argument("--cfl", default="0.2", help="time_step.cfl values (0.2 is the default)")
    ap.add_argument("--no-net", action="store_true", help="collision safety net off")
    ap.add_argument("--both", action="store_true", help="each case with the net and without")
    ap.add_argument("--plane", action="store_true", help="also the open plane mesh (no net)")
    ap.add_argument("--gravity", action="store_true")
    ap.add_argument("--gap", type=float, help="solver.COLLISION_GAP in spacings (0.5 in baker)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from common import use_threads

    use_threads(args.threads)
    if args.gap is not None:
        from baker import solver

        solver.COLLISION_GAP = args.gap
    nets = (True, False) if args.both else (not args.no_net,)
    cases = [
        (float(t), float(v), net, False, float(c))
        for c in args.cfl.split(",")
        for v in args.speeds.split(",")
        for t in args.thickness.split(",")
        for net in nets
    ]
    if args.plane:
        cases += [
            (0.0, float(v), False, True, float(c))
            for c in args.cfl.split(",")
            for v in args.speeds.split(",")
        ]
    rows = []
    for t, v, net, plane, c in cases:
        m = fire(args.radius, t, v, net, plane, args.gravity, c)
        rows.append(m)
        print(m, flush=True)
    print()
    print(
        "| board (spacings) | v m/s | cfl | net | crossed mid-plane | below at end | net moves "
        "(most in a step) | share of impact particle-steps | closest approach (spacings) "
        "| steps | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for m in rows:
        print(
            f"| {m['thickness']} | {m['speed']:g} | {m['cfl']:g} | {'on' if m['net'] else 'off'} "
            f"| {m['crossed']} of {m['particles']} | {m['below_at_end']} "
            f"| {m['kept_out_total']:,} ({m['kept_out_max']}) | {100 * m['kept_out_share']:.2f} % "
            f"| {m['closest']:+.2f} | {m['steps']} | {m['cpu_s']:.1f} |"
        )


if __name__ == "__main__":
    main()
