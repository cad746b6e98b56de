"""What a deforming obstacle costs a step against the same obstacle moved rigidly: a plate under a
layer of fluid in a tank, once heaving rigidly (keyframes) and once flexing with a travelling wave
(a vertex animation, baker/deforming.py), at a fixed dt so both runs take the same steps. Prints
JSON and a table.

    python bench/deforming.py [--radius 0.0125] [--steps 60] [--threads 1]

Both runs re-pose the plate's particles, rebuild their grid and search them as a second boundary
set every step (baker/moving.py); the deforming one also places them on the posed triangles
(baker/deforming.py's `ride`), recomputes their volumes from their own neighbours and checks the
resampling rule. `walls_ms` is the time a step spends inside Walls.move_to and Walls.pairs (the
static search included). Same amplitude and frequency for both, so the fluid moves alike.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from common import cpu_model, cpu_times, steal_share, use_threads

AMPLITUDE, WAVELENGTH, FREQUENCY = 0.02, 0.4, 2.0  # m, m, Hz


def write_plate(folder: Path, spacing: float) -> tuple[dict, dict]:
    """The plate's rest mesh and its animation; the boundary tables of the rigid and the
    deforming plate."""
    from baker import deform_file

    box = trimesh.creation.box(extents=[0.7, 0.3, 0.05])
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 2 * spacing)
    v = np.asarray(v) + [0.4, 0.2, 0.08]
    trimesh.Trimesh(v, f, process=False).export(folder / "plate.ply")
    times = np.linspace(0.0, 1.0, 51)
    k, om = 2 * np.pi / WAVELENGTH, 2 * np.pi * FREQUENCY
    poses = [v + [[0, 0, AMPLITUDE]] * np.sin(k * v[:, :1] - om * t) for t in times]
    deform_file.save(folder / "plate.npz", times, np.stack(poses), f)
    keys = [
        {"time": float(t), "translation": [0.0, 0.0, AMPLITUDE * float(np.sin(-om * t))]}
        for t in times
    ]
    plate = {"name": "plate", "shape": "mesh", "path": "plate.ply"}
    return dict(plate, keyframe=keys), dict(plate, deform="plate.npz")


def scene(radius: float, plate: dict):
    from baker import scene_io

    tank = {"name": "tank", "shape": "box", "min": [0, 0, 0], "max": [0.8, 0.4, 0.5]}
    return scene_io.validate(
        {
            "scene": {"fps": 50, "frames": [1, 1000]},
            "fluid": {
                "particle_radius": radius,
                "source": [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.8, 0.4, 0.3]}],
            },
            "boundary": [dict(tank, inside=True), plate],
            "time_step": {"mode": "fixed", "dt": 0.001},
        },
        "bench",
    )


def run(radius: float, steps: int, plate: dict, folder: Path) -> dict:
    from baker.solver import Simulation

    sim = Simulation(scene(radius, plate), folder)
    sim.step(0.02)  # compile
    walls = {"s": 0.0}
    for name in ("move_to", "pairs"):
        original = getattr(sim.walls, name)

        def timed(*a, _f=original):
            t0 = time.perf_counter()
            out = _f(*a)
            walls["s"] += time.perf_counter() - t0
            return out

        setattr(sim.walls, name, timed)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(sim.state.t + 0.5)
    wall = time.perf_counter() - t0
    return {
        "plate": "deforming" if "deform" in plate else "rigid",
        "fluid": len(sim.state.x),
        "boundary": sim.walls.count,
        "plate_particles": sim.walls.count - sim.boundary.n_static,
        "steps": steps,
        "step_ms": 1e3 * wall / steps,
        "walls_ms": 1e3 * walls["s"] / steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--radius", type=float, default=0.0125)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    use_threads(args.threads)
    before, start = cpu_times(), time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    with tempfile.TemporaryDirectory() as tmp:
        rigid, deforming = write_plate(Path(tmp), 2 * args.radius)
        # Interleaved, each twice, the faster of the two kept: the machine is often shared.
        runs = [
            run(args.radius, args.steps, p, Path(tmp)) for _ in range(2) for p in (rigid, deforming)
        ]
    rows = [
        min((r for r in runs if r["plate"] == kind), key=lambda r: r["step_ms"])
        for kind in ("rigid", "deforming")
    ]
    meta = {
        "cpu": cpu_model(),
        "threads": args.threads,
        "load": os.getloadavg(),
        "steal_share": round(steal_share(before, cpu_times()), 4),
        "date": f"{start}-{time.strftime('%H:%M UTC', time.gmtime())}",
    }
    print(json.dumps({"meta": meta, "rows": rows}))
    print("| plate | fluid | boundary (plate) | ms a step | of it walls ms |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['plate']} | {r['fluid']:,} | {r['boundary']:,} ({r['plate_particles']:,}) | "
            f"{r['step_ms']:.1f} | {r['walls_ms']:.1f} |"
        )


if __name__ == "__main__":
    main()
