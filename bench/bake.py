"""Bake benchmark: the dam break (full example, ~152K fluid, and a ~40K version) for a fixed
simulated time, adaptive and fixed dt (fixed = the smallest dt the adaptive run took).

Prints a JSON line per run and a table; record the figures in bench/RESULTS.md.
    python bench/bake.py [--sim-time 0.25] [--threads 2] [--sizes full,40k]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numba

from baker import passes, scene_io
from baker.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples/dam_break/scene.toml"
# ~40K: the same 12 m box with a column of a third of the depth.
SIZES = {"full": [], "40k": ["fluid.source[0].max=[2.6, 3.2, 5.2]"]}


def timed_passes(totals: dict[str, float]) -> None:
    """Wrap each Numba pass to accumulate its wall time in `totals` (where the time goes)."""
    import baker.grid as grid_module

    def wrap(module, name):
        fn = getattr(module, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            totals[name] = totals.get(name, 0.0) + time.perf_counter() - t0
            return out

        setattr(module, name, timed)

    for name in (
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
    ):
        wrap(passes, name)
    for name in ("count_neighbours", "fill_neighbours", "cell_index", "counting_sort"):
        wrap(grid_module, name)


def run(size: str, mode: str, sim_time: float, dt: float | None) -> dict:
    overrides = list(SIZES[size]) + [f"time_step.mode={json.dumps(mode)}"]
    if dt is not None:
        overrides.append(f"time_step.dt={dt!r}")
    scene, _ = scene_io.load(SCENE, overrides)
    t0 = time.perf_counter()
    sim = Simulation(scene, SCENE.parent)
    setup_s = time.perf_counter() - t0
    n = len(sim.state.x)
    sim.step(1.0 / scene.scene.fps)  # compile / warm caches outside the timing
    sim = Simulation(scene, SCENE.parent)
    totals.clear()
    steps, iters, dts = 0, 0, []
    t0 = time.perf_counter()
    fps = scene.scene.fps
    frame = 1
    while sim.state.t < sim_time - 1e-12:
        target = min(frame / fps, sim_time)
        while sim.state.t < target - 1e-12:
            st = sim.step(target)
            steps += 1
            iters += st.iterations
            dts.append(st.dt)
        frame += 1
    wall = time.perf_counter() - t0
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
        "setup_s": setup_s,
        "fluid_particle_steps_per_s": n * steps / wall,
        "pass_s": {k: round(v, 3) for k, v in sorted(totals.items(), key=lambda kv: -kv[1])},
        "threads": numba.get_num_threads(),
    }


totals: dict[str, float] = {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-time", type=float, default=0.25)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sizes", default="40k,full")
    args = ap.parse_args()
    numba.set_num_threads(args.threads)
    timed_passes(totals)
    rows = []
    for size in args.sizes.split(","):
        adaptive = run(size, "adaptive", args.sim_time, None)
        print(json.dumps(adaptive), flush=True)
        fixed = run(size, "fixed", args.sim_time, adaptive["dt_min"])
        print(json.dumps(fixed), flush=True)
        fixed["speedup_adaptive"] = fixed["wall_s"] / adaptive["wall_s"]
        rows += [adaptive, fixed]
    print(
        f"\n{'size':5} {'mode':8} {'fluid':>7} {'bnd':>6} {'steps':>5} {'iters':>6} "
        f"{'wall s':>8} {'fluid p-steps/s':>15}"
    )
    for r in rows:
        print(
            f"{r['size']:5} {r['mode']:8} {r['fluid']:7d} {r['boundary']:6d} {r['steps']:5d} "
            f"{r['mean_iterations']:6.1f} {r['wall_s']:8.2f} "
            f"{r['fluid_particle_steps_per_s']:15.3g}"
            + (
                f"  fixed/adaptive wall = {r['speedup_adaptive']:.2f}"
                if "speedup_adaptive" in r
                else ""
            )
        )


if __name__ == "__main__":
    main()
