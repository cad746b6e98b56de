"""Bake benchmark: dam breaks (the full example, ~152K fluid, and 40K matched to SPlisHSPlasH's
block, see bench/vs_splishsplash.py) and small drops (the 515-particle demo drop and a ~5K one),
for a fixed simulated time, adaptive dt and optionally fixed dt (the smallest dt the adaptive run
took). Reports wall and CPU time (CPU: all threads of this process), per step and per pass, with
the load average: on a shared machine, CPU time on one thread is the steadier figure.
bench/scaling.py times every pass and the NumPy between them on 1 and 2 threads.

Prints a JSON line per run and a table; record the figures in bench/RESULTS.md.
    python bench/bake.py [--sizes 40k,full,drop,drop5k] [--modes adaptive,fixed]
        [--sim-time 0.25] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numba
from common import cpu_model

from baker import passes, scene_io
from baker.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
DAM_BREAK = ROOT / "examples/dam_break/scene.toml"
DROP = ROOT / "examples/drop_on_board/scene.toml"
SIZES = {
    "full": (DAM_BREAK, []),
    # The 40K block of bench/vs_splishsplash.py: 16 x 119 x 21 = 39,984 particles.
    "40k": (DAM_BREAK, ["fluid.source[0].max=[1.7, 12.0, 2.2]"]),
    "drop": (DROP, []),
    # The same drop at r = 0.0234 m: about 10x the particles (5K).
    "drop5k": (DROP, ["fluid.particle_radius=0.0234"]),
}
PASSES = (
    "density",
    "surface_normals",
    "nonpressure_acceleration",
    "predict_advection",
    "predict_density",
    "sum_dij_pj",
    "pressure_jacobi",
    "pressure_acceleration",
    "integrate",
    "keep_out_of_solids",
)
GRID = ("count_neighbours", "fill_neighbours", "cell_index", "counting_sort")


def timed_passes(wall: dict[str, float], cpu: dict[str, float]) -> None:
    """Wrap each Numba pass to accumulate its wall and CPU time (where the time goes)."""
    import baker.grid as grid_module

    def wrap(module, name):
        fn = getattr(module, name)

        def timed(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn(*args, **kwargs)
            wall[name] = wall.get(name, 0.0) + time.perf_counter() - t0
            cpu[name] = cpu.get(name, 0.0) + time.process_time() - c0
            return out

        setattr(module, name, timed)

    for name in PASSES:
        wrap(passes, name)
    for name in GRID:
        if hasattr(grid_module, name):
            wrap(grid_module, name)


def run(size: str, mode: str, sim_time: float, dt: float | None) -> dict:
    path, overrides = SIZES[size]
    overrides = list(overrides) + [f"time_step.mode={json.dumps(mode)}"]
    if dt is not None:
        overrides.append(f"time_step.dt={dt!r}")
    scene, _ = scene_io.load(path, overrides)
    t0 = time.perf_counter()
    sim = Simulation(scene, path.parent)
    setup_s = time.perf_counter() - t0
    n = len(sim.state.x)
    sim.step(1.0 / scene.scene.fps)  # compile / warm caches outside the timing
    sim = Simulation(scene, path.parent)
    wall_pass.clear()
    cpu_pass.clear()
    steps, iters, particle_steps, dts = 0, 0, 0, []
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    fps = scene.scene.fps
    frame = 1
    while sim.state.t < sim_time - 1e-12:
        target = min(frame / fps, sim_time)
        while sim.state.t < target - 1e-12:
            particle_steps += len(sim.state.x)
            st = sim.step(target)
            steps += 1
            iters += st.iterations
            dts.append(st.dt)
        frame += 1
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "size": size,
        "mode": mode,
        "fluid": n,
        "boundary": sim.boundary.count,
        "sim_time_s": sim_time,
        "steps": steps,
        "mean_iterations": iters / steps,
        "dt_min": min(dts),
        "dt_max": max(dts),
        "wall_s": wall,
        "cpu_s": cpu,
        "ms_per_step": 1000 * wall / steps,
        "cpu_ms_per_step": 1000 * cpu / steps,
        "setup_s": setup_s,
        "fluid_particle_steps_per_s": particle_steps / wall,
        "pass_wall_s": {
            k: round(v, 3) for k, v in sorted(wall_pass.items(), key=lambda kv: -kv[1])
        },
        "pass_cpu_s": {k: round(v, 3) for k, v in sorted(cpu_pass.items(), key=lambda kv: -kv[1])},
        "threads": numba.get_num_threads(),
        "threading_layer": numba.threading_layer(),
        "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }


wall_pass: dict[str, float] = {}
cpu_pass: dict[str, float] = {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-time", type=float, default=0.25)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sizes", default="40k,full")
    ap.add_argument("--modes", default="adaptive,fixed")
    ap.add_argument("--no-pass-times", action="store_true", help="no per-pass timers (overhead)")
    args = ap.parse_args()
    numba.set_num_threads(args.threads)
    if not args.no_pass_times:
        timed_passes(wall_pass, cpu_pass)
    print(
        json.dumps({"cpu": cpu_model("unknown"), "threads": args.threads, "load": os.getloadavg()})
    )
    modes = args.modes.split(",")
    rows = []
    for size in args.sizes.split(","):
        adaptive = run(size, "adaptive", args.sim_time, None)
        print(json.dumps(adaptive), flush=True)
        rows.append(adaptive)
        if "fixed" in modes:
            fixed = run(size, "fixed", args.sim_time, adaptive["dt_min"])
            print(json.dumps(fixed), flush=True)
            fixed["speedup_adaptive"] = fixed["wall_s"] / adaptive["wall_s"]
            rows.append(fixed)
    print(
        f"\n{'size':6} {'mode':8} {'fluid':>7} {'bnd':>6} {'steps':>5} {'iters':>6} "
        f"{'wall s':>8} {'ms/step':>8} {'cpu ms/st':>9} {'fluid p-steps/s':>15} load"
    )
    for r in rows:
        print(
            f"{r['size']:6} {r['mode']:8} {r['fluid']:7d} {r['boundary']:6d} {r['steps']:5d} "
            f"{r['mean_iterations']:6.1f} {r['wall_s']:8.2f} {r['ms_per_step']:8.2f} "
            f"{r['cpu_ms_per_step']:9.2f} {r['fluid_particle_steps_per_s']:15.3g} {r['load'][1]}"
            + (
                f"  fixed/adaptive wall = {r['speedup_adaptive']:.2f}"
                if "speedup_adaptive" in r
                else ""
            )
        )


if __name__ == "__main__":
    main()
