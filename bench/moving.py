"""What a moving boundary costs a step: a paddle in a tank, once held still and once keyframed
through the fluid, at a fixed dt so both runs take the same steps. Prints JSON and a table.

    python bench/moving.py [--radius 0.0125] [--steps 60] [--threads 2]

The moving run re-poses the paddle's particles, rebuilds their grid, searches them as a second
boundary set and merges the two lists every step (baker/moving.py); the still run has one grid
built at the start. `walls_ms` is the time a step spends inside Walls.move_to and Walls.pairs
(the boundary neighbour search, the static one included).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numba

from baker import scene_io
from baker.solver import Simulation


def scene(radius: float, moving: bool):
    end = [0.9, 0.2, 0.3] if moving else [0.3, 0.2, 0.3]
    return scene_io.validate(
        {
            "scene": {"fps": 50, "frames": [1, 1000]},
            "fluid": {
                "particle_radius": radius,
                "source": [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [1.2, 0.4, 0.25]}],
            },
            "boundary": [
                {
                    "name": "tank",
                    "shape": "box",
                    "min": [0, 0, 0],
                    "max": [1.2, 0.4, 0.6],
                    "inside": True,
                },
                {
                    "name": "paddle",
                    "shape": "box",
                    "min": [-0.05, -0.15, -0.2],
                    "max": [0.05, 0.15, 0.2],
                    "keyframe": [
                        {"time": 0.0, "translation": [0.3, 0.2, 0.3]},
                        {"time": 2.0, "translation": end},
                    ],
                },
            ],
            "time_step": {"mode": "fixed", "dt": 0.001},
        },
        "bench",
    )


def run(radius: float, steps: int, moving: bool) -> dict:
    sim = Simulation(scene(radius, moving), Path("."))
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
    iterations = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        iterations += sim.step(sim.state.t + 0.5).iterations
    wall = time.perf_counter() - t0
    return {
        "moving": moving,
        "fluid": len(sim.state.x),
        "boundary": sim.boundary.count,
        "moving_particles": sim.boundary.count - sim.boundary.n_static,
        "steps": steps,
        "step_ms": 1e3 * wall / steps,
        "walls_ms": 1e3 * walls["s"] / steps,
        "iterations": iterations / steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--radius", type=float, default=0.0125)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    numba.set_num_threads(args.threads)
    # Interleaved, each twice, the faster of the two kept: the machine is often shared.
    runs = [run(args.radius, args.steps, m) for _ in range(2) for m in (False, True)]
    rows = [min((r for r in runs if r["moving"] == m), key=lambda r: r["step_ms"]) for m in (0, 1)]
    meta = {
        "cpu": platform.processor() or platform.machine(),
        "threads": args.threads,
        "load": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    print(json.dumps({"meta": meta, "rows": rows}))
    print("| paddle | fluid | boundary (moving) | ms a step | of it walls ms | iterations |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {'moving' if r['moving'] else 'still'} | {r['fluid']:,} | {r['boundary']:,} "
            f"({r['moving_particles']:,}) | {r['step_ms']:.1f} | {r['walls_ms']:.1f} | "
            f"{r['iterations']:.1f} |"
        )


if __name__ == "__main__":
    main()
