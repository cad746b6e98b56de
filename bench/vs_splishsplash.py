"""capilla against SPlisHSPlasH (pysplishsplash 2.19.0) on the same dam-break scenes, side by side.

Same scene means: the same 12 m x 12 m x 8 m box (Z up), the same fluid block (SPlisHSPlasH's
FluidBlock puts round(L / 2r) - 1 particles per axis from 2r inside the block, which is where
capilla's box source keeps its lattice nodes: both hold the same positions, and the script checks
the counts), r = 0.05 and support h = 4r (cubic spline), IISPH to a mean density error of 0.1 %
(SPlisHSPlasH's maxError is in percent) with 2 to 100 iterations, the same CFL (capilla
dt <= cfl h / v_max with cfl = 0.2, SPlisHSPlasH dt = cflFactor 0.4 (2r) / v_max with
cflFactor = 1: both 0.8 r / v_max), dt_max 5 ms, standard viscosity 0.01 m^2/s, Akinci 2013
cohesion and curvature 0.2 each, adhesion 0.01 (capilla's is the seed's spline, SPlisHSPlasH's
Akinci's). Boundary particles: each samples the box itself (Akinci 2012); both counts are printed.

The error measures differ, so the tolerances are matched in meaning, not in number. Both take
the mean over all fluid particles of a predicted relative density error, counted where the new
pressure is positive, but capilla (passes.pressure_jacobi) predicts it with the pressure the
iteration started from, SPlisHSPlasH (TimeStepIISPH::pressureSolveIteration, read in its source)
with the one it has just computed: with relaxation omega = 0.5 its figure is (1 - omega) = half
of capilla's for the same state. So SPlisHSPlasH gets maxError = (1 - omega) x 0.1 % = 0.05 %
for capilla's 0.1 %; --nominal gives both the same number (0.1) instead.

Each engine runs in its own process, alternating, on the same number of threads
(NUMBA_NUM_THREADS / OMP_NUM_THREADS, both with passive OpenMP waiting), from t = 0 to
--sim-time; set-up and compilation are not timed, nor the first step (SPlisHSPlasH samples its
boundary inside it). The SPlisHSPlasH venv (/work/venvs/splish) is made on first use.

    .venv/bin/python bench/vs_splishsplash.py [--sizes 40k,152k] [--threads 2] [--rounds 2]
        [--sim-time 0.1]
Prints one JSON line per run and a table with the ratio of fluid particle-steps per second.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import cpu_model

ROOT = Path(__file__).resolve().parents[1]
DAM_BREAK = ROOT / "examples/dam_break/scene.toml"
SPLISH_VENV = Path("/work/venvs/splish")
SPLISH_VERSION = "2.19.0"
# pysplishsplash's wheel links libGL through the system's GL dispatch library, which must be
# loaded first on this image or the import fails.
GL_DISPATCH = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0"

R = 0.05
BOX = (12.0, 12.0, 8.0)
BLOCKS = {"40k": (1.7, 12.0, 2.2), "152k": (2.6, 12.0, 5.2)}
TENSION, ADHESION, VISCOSITY, MAX_ERROR, DT_MAX = 0.2, 0.01, 0.01, 0.001, 0.005
OMEGA = 0.5  # Jacobi relaxation of both (capilla's solver.relaxation, SPlisHSPlasH's constant)


def expected_count(block: tuple[float, float, float]) -> int:
    n = 1
    for length in block:
        n *= round(length / (2 * R)) - 1
    return n


# -- workers (each runs in its own process) ---------------------------------------------------


def run_capilla(size: str, sim_time: float) -> dict:
    import numba
    import numpy as np

    from baker import scene_io
    from baker.solver import Simulation

    block = BLOCKS[size]
    overrides = [
        f"fluid.particle_radius={R}",
        f"fluid.source[0].max={list(block)}",
        f"fluid.viscosity={VISCOSITY}",
        f"fluid.surface_tension.cohesion={TENSION}",
        f"fluid.surface_tension.curvature={TENSION}",
        f"boundary[0].adhesion={ADHESION}",
        f"solver.max_density_error={MAX_ERROR}",
        "solver.min_iterations=2",
        "solver.max_iterations=100",
        "time_step.cfl=0.2",
        f"time_step.dt_max={DT_MAX}",
    ]
    scene, _ = scene_io.load(DAM_BREAK, overrides)
    t0 = time.perf_counter()
    sim = Simulation(scene, DAM_BREAK.parent)
    setup_s = time.perf_counter() - t0
    sim.step(sim_time)  # compile (or load the cache) outside the timing
    sim = Simulation(scene, DAM_BREAK.parent)
    n = len(sim.state.x)
    # After each step: wall clock, simulated time, fluid particles, iterations, CPU.
    per_step = []
    while sim.state.t < sim_time - 1e-12:
        k = len(sim.state.x)
        st = sim.step(sim_time)
        per_step.append((time.perf_counter(), sim.state.t, k, st.iterations, time.process_time()))
    assert np.isfinite(sim.state.x).all()
    # As for SPlisHSPlasH (whose first step cannot be told apart from its set-up): steps 2 to N.
    steps, timed = len(per_step), per_step[1:]
    wall = per_step[-1][0] - per_step[0][0]
    timed_sim_s = per_step[-1][1] - per_step[0][1]
    return {
        "engine": "capilla",
        "fluid": n,
        "boundary": sim.boundary.count,
        "steps": steps,
        "mean_iterations": sum(s[3] for s in per_step) / steps,
        "mean_iterations_timed": sum(s[3] for s in timed) / len(timed),
        "mean_dt": sim.state.t / steps,
        "sim_time_s": sim.state.t,
        "wall_s": wall,
        "cpu_s": per_step[-1][4] - per_step[0][4],
        "timed_sim_s": timed_sim_s,
        "setup_s": setup_s,
        "fluid_particle_steps_per_s": sum(s[2] for s in timed) / wall,
        "threads": numba.get_num_threads(),
        "threading_layer": numba.threading_layer(),
    }


def splish_scene(size: str, folder: Path, sim_time: float, nominal: bool) -> Path:
    """SPlisHSPlasH's JSON scene for `size`, with absolute paths (its loader needs them here)."""
    models = SPLISH_VENV / "bin/data/models"
    scene = {
        "Configuration": {
            "particleRadius": R,
            "simulationMethod": 3,  # IISPH
            "gravitation": [0.0, 0.0, -9.81],
            "timeStepSize": DT_MAX,
            "cflMethod": 1,
            "cflFactor": 1.0,
            "cflMaxTimeStepSize": DT_MAX,
            "kernel": 0,  # cubic spline
            "gradKernel": 0,
            "boundaryHandlingMethod": 0,  # Akinci 2012 boundary particles
            "stopAt": sim_time,
            "enablePartioExport": False,
            "enableVTKExport": False,
            "IISPH": {
                "minIterations": 2,
                "maxIterations": 100,
                # in percent, of an error that is (1 - omega) of capilla's (module docstring)
                "maxError": 100 * MAX_ERROR * (1.0 if nominal else 1.0 - OMEGA),
            },
        },
        "Materials": [
            {
                "id": "Fluid",
                "density0": 1000.0,
                "viscosityMethod": 1,  # standard
                "Standard viscosity": {"viscosity": VISCOSITY},
                "surfaceTensionMethod": 2,  # Akinci 2013
                "surfaceTension": TENSION,
                "surfaceTensionBoundary": ADHESION,
            }
        ],
        "RigidBodies": [
            {
                "geometryFile": str(models / "UnitBox.obj"),
                "translation": [BOX[0] / 2, BOX[1] / 2, BOX[2] / 2],
                "rotationAxis": [1, 0, 0],
                "rotationAngle": 0,
                "scale": list(BOX),
                "isDynamic": False,
                "isWall": True,
                "mapInvert": True,
            }
        ],
        "FluidBlocks": [
            {"denseMode": 0, "start": [0.0, 0.0, 0.0], "end": list(BLOCKS[size]), "id": "Fluid"}
        ],
    }
    path = folder / f"dam_break_{size}.json"
    path.write_text(json.dumps(scene, indent=1))
    return path


def run_splish(size: str, sim_time: float, nominal: bool) -> dict:
    import pysplishsplash as sph

    with tempfile.TemporaryDirectory(prefix="splish_") as tmp:
        folder = Path(tmp)
        scene = splish_scene(size, folder, sim_time, nominal)
        base = sph.Exec.SimulatorBase()
        base.init(
            sceneFile=str(scene.resolve()),
            useGui=False,
            initialPause=False,
            useCache=False,
            outputDir=str(folder / "out"),
            stopAt=sim_time,
        )
        base.initSimulation()
        sim = sph.Simulation.getCurrent()
        fluid = sim.getFluidModel(0)
        step = sim.getTimeStep()
        # After each step: wall clock, simulated time, fluid particles, iterations, CPU.
        per_step = []

        def after_step():
            its = step.getValueInt(sph.TimeStepIISPH.SOLVER_ITERATIONS)
            t = sph.TimeManager.getCurrent().getTime()
            k = fluid.numActiveParticles()
            per_step.append((time.perf_counter(), t, k, its, time.process_time()))

        base.setTimeStepCB(after_step)
        n = fluid.numActiveParticles()
        checks = {
            "kernel": sim.getValueInt(sph.Simulation.KERNEL_METHOD),
            "grad_kernel": sim.getValueInt(sph.Simulation.GRAD_KERNEL_METHOD),
            "method": sim.getValueInt(sph.Simulation.SIMULATION_METHOD),
            "max_error_percent": step.getValueFloat(sph.TimeStepIISPH.MAX_ERROR),
            "cfl_factor": sim.getValueFloat(sph.Simulation.CFL_FACTOR),
            "cfl_method": sim.getValueInt(sph.Simulation.CFL_METHOD),
            "support_radius": sim.getSupportRadius(),
            "surface_tension_method": fluid.getValueInt(sph.FluidModel.SURFACE_TENSION_METHOD),
            "viscosity_method": fluid.getValueInt(sph.FluidModel.VISCOSITY_METHOD),
        }
        # runSimulation samples the boundary before its first step: the timing starts after it.
        base.runSimulation()  # steps until stopAt, calling after_step after each
        boundary = sum(
            sim.getBoundaryModel(i).numberOfParticles() for i in range(sim.numberOfBoundaryModels())
        )
        t_end = sph.TimeManager.getCurrent().getTime()
        finite = all(
            all(abs(c) < 1e6 for c in fluid.getPosition(i)) for i in range(0, n, max(1, n // 1000))
        )
        base.cleanup()
        if not finite:
            raise SystemExit("SPlisHSPlasH blew up")
        steps = len(per_step)
        timed = per_step[1:]
        wall = per_step[-1][0] - per_step[0][0]
        timed_sim_s = per_step[-1][1] - per_step[0][1]
        return {
            "engine": "splishsplash",
            "fluid": n,
            "boundary": boundary,
            "steps": steps,
            "mean_iterations": sum(s[3] for s in per_step) / steps,
            "mean_iterations_timed": sum(s[3] for s in timed) / len(timed),
            "mean_dt": t_end / steps,
            "sim_time_s": t_end,
            "wall_s": wall,
            "cpu_s": per_step[-1][4] - per_step[0][4],
            "timed_sim_s": timed_sim_s,
            "fluid_particle_steps_per_s": sum(s[2] for s in timed) / wall,
            "threads": int(os.environ.get("OMP_NUM_THREADS", "0")),
            "checks": checks,
        }


# -- the driver -------------------------------------------------------------------------------


def ensure_splish_venv() -> Path:
    python = SPLISH_VENV / "bin/python"
    probe = [
        str(python),
        "-c",
        "import importlib.metadata as m; print(m.version('pysplishsplash'))",
    ]
    if python.exists():
        got = subprocess.run(probe, capture_output=True, text=True)
        if got.returncode == 0 and got.stdout.strip() == SPLISH_VERSION:
            return python
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", "--clear", str(SPLISH_VENV)], check=True)
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", f"pysplishsplash=={SPLISH_VERSION}", "numpy<2"],
        check=True,
    )
    return python


def worker(
    engine: str, size: str, sim_time: float, threads: int, python: str, nominal: bool
) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    # Both engines run on OpenMP; capilla's threads wait passively (baker/__init__.py), so
    # SPlisHSPlasH's do too: spinning threads are many times slower on a shared machine.
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if engine == "splishsplash":
        env["LD_PRELOAD"] = GL_DISPATCH
    cmd = [python, str(Path(__file__).resolve()), "--worker", engine, "--sizes", size]
    cmd += ["--sim-time", repr(sim_time)] + (["--nominal"] if nominal else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise SystemExit(f"{engine} {size} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="40k,152k")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="alternating capilla/SPlisHSPlasH pairs")
    ap.add_argument("--sim-time", type=float, default=0.1, help="simulated seconds per run")
    ap.add_argument(
        "--nominal", action="store_true", help="SPlisHSPlasH's maxError = 0.1 as well (see above)"
    )
    ap.add_argument("--worker", choices=["capilla", "splishsplash"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        if args.worker == "capilla":
            out = run_capilla(args.sizes, args.sim_time)
        else:
            out = run_splish(args.sizes, args.sim_time, args.nominal)
        print(json.dumps(out), flush=True)
        return
    splish = str(ensure_splish_venv())
    python = {"capilla": sys.executable, "splishsplash": splish}
    wait = os.environ.get("OMP_WAIT_POLICY", "PASSIVE")
    print(
        json.dumps(
            {
                "cpu": cpu_model(),
                "threads": args.threads,
                "omp_wait_policy": wait,
                "load": load_average(),
            }
        )
    )
    rows = []
    for size in args.sizes.split(","):
        for k in range(args.rounds):
            order = ["capilla", "splishsplash"] if k % 2 == 0 else ["splishsplash", "capilla"]
            for engine in order:
                r = worker(engine, size, args.sim_time, args.threads, python[engine], args.nominal)
                r.update(size=size, round=k, load_after=load_average())
                if r["fluid"] != expected_count(BLOCKS[size]):
                    raise SystemExit(
                        f"{engine} {size}: {r['fluid']} fluid particles, expected "
                        f"{expected_count(BLOCKS[size])}"
                    )
                print(json.dumps(r), flush=True)
                rows.append(r)
    print(
        f"\n{'size':5} {'engine':13} {'fluid':>7} {'bnd':>7} {'steps':>5} {'iters':>6} "
        f"{'mean dt':>8} {'wall s':>7} {'p-steps/s':>10} load"
    )
    for r in rows:
        print(
            f"{r['size']:5} {r['engine']:13} {r['fluid']:7d} {r['boundary']:7d} {r['steps']:5d} "
            f"{r['mean_iterations']:6.2f} {r['mean_dt']:8.2e} {r['wall_s']:7.2f} "
            f"{r['fluid_particle_steps_per_s']:10.3g} {r['load_after'][0]}"
        )
    for size in args.sizes.split(","):
        for k in range(args.rounds):
            pair = {r["engine"]: r for r in rows if r["size"] == size and r["round"] == k}
            ratio = (
                pair["capilla"]["fluid_particle_steps_per_s"]
                / pair["splishsplash"]["fluid_particle_steps_per_s"]
            )
            c, p = pair["capilla"], pair["splishsplash"]
            sim_rate = (c["timed_sim_s"] / c["wall_s"]) / (p["timed_sim_s"] / p["wall_s"])
            cpu = (p["cpu_s"] / (p["steps"] - 1)) / (c["cpu_s"] / (c["steps"] - 1))
            print(
                f"{size} round {k}: capilla / SPlisHSPlasH fluid particle-steps/s = {ratio:.2f}; "
                f"simulated time per wall second = {sim_rate:.2f}; "
                f"CPU time a step, SPlisHSPlasH / capilla = {cpu:.2f}"
            )


if __name__ == "__main__":
    main()
