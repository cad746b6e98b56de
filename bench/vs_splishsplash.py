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

--splish-solver dfsph runs SPlisHSPlasH's DFSPH (Bender & Koschier 2015; its default and fastest
solver) on the same scene instead: its density error is predicted with the pressure each iteration
starts from, as capilla's is, so it gets the same 0.1 %, with its divergence solve at its default
0.1 %. DFSPH's step is dearer and its pressure solve cheaper, so compare it in simulated seconds
per wall second and CPU second (the table's sim/wall and the CPU ratios), not per step.

Each engine runs in its own process, alternating, on the same number of threads
(NUMBA_NUM_THREADS / OMP_NUM_THREADS, both with passive OpenMP waiting), from t = 0 to the end of
the last window; set-up and compilation are not timed. The SPlisHSPlasH venv (bench/.venvs/
splishsplash, or under $CAPILLA_BENCH_VENVS) is made on first use.

Timing windows (--windows A:B,C:D, simulated seconds). Each process reads its wall and CPU
clocks after every step (SPlisHSPlasH's time-step callback, capilla's loop around
Simulation.step); a window times the steps that start in [A, B), from the end of the step before
the first to the end of the last, so the steps between windows run but are not timed. A window
from 0 starts with step 2, as SPlisHSPlasH samples its boundary inside its first step. Per window
and engine: steps, mean pressure iterations, dt range, fluid particle-steps per wall second,
simulated seconds per wall second (dt can differ: SPlisHSPlasH's CFL step falls below 5 ms from
about t = 0.47 s at 40K and earlier at 152K), CPU time a step and a simulated second, and the
state the solver works on (rho_max / rho0 and the mean share of fluid above rho0, both of the
density at the start of each step: read after the clocks, not timed).

Why two windows (2026-12-20, bench/iisph_iterations.py): SPlisHSPlasH's
unscaled Akinci wall volumes (V_b = 1 / sum W: 95.5 m^3 over 121,148 particles against capilla's
67.1 m^3 over 86,402) make its wall layers read up to 1.13-1.21 rho0 in steps 1-4, and steps 1-2
(38 and 18 iterations at 40K; 48 and 44 at 152K) push the fluid off the walls. The block is left
expanded and mostly without pressure, so SPlisHSPlasH sits at its 2-iteration minimum for steps
3-33: the first 0.1 s is its cheapest stretch (40K, one thread: 0.22-0.31 s of CPU a step at 2
iterations, against 0.51 s at 7.3 in steps 61-100; capilla 0.114 and 0.145 s). Mean iterations
capilla / SPlisHSPlasH, 40K: steps 2-20 4.63 / 2.84, 21-60 6.22 / 4.00, 61-100 8.00 / 7.30. At
152K SPlisHSPlasH's first window is its step 2 (44 iterations) and eight steps at 2. Capilla's
solver with SPlisHSPlasH's boundary volumes and a_ii gives SPlisHSPlasH's counts (38, 19, 2, ...),
so the gap is the boundary's start, not the solver. The default therefore reports both the start
window (0-0.1 s, the figure compared before) and a settled one (0.3-0.5 s, steps 61-100 at 40K).
At 152K the deep column is still loading at 0.3-0.4 s in SPlisHSPlasH (79 % of its fluid above
rho0 against capilla's 92 %): compare the state columns before reading that window's ratio.

    .venv/bin/python bench/vs_splishsplash.py [--sizes 40k,152k] [--threads 2] [--rounds 2]
        [--windows 0:0.1,0.3:0.5] [--src DIR]
    (the old single window: --sim-time 0.1, or --skip S --sim-time T for the window S:T)
--src DIR imports capilla's baker from DIR (`git archive HEAD baker | tar -x -C DIR`), so that a
working tree in the middle of an edit does not change what is measured. Prints one JSON line per
run and a table per window with the ratios, capilla / SPlisHSPlasH. Each run also records the
machine's steal share (/proc/stat: CPU time the hypervisor gave to other guests, 0-33 % on this
VM on 2026-12-20 within minutes): wall rates fall with it and CPU time a step does not, so
compare wall ratios of runs at similar steal and CPU ratios always. SPlisHSPlasH 2.19 blew up
in 2 of 13 runs (the 152K block before 0.5 s, the 40K block at 0.05 s: fluid hundreds of metres
outside the box); its run then stops there, says so, and its windows time only the steps before.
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

from common import cpu_model, cpu_times, steal_share, venv_folder

ROOT = Path(__file__).resolve().parents[1]
DAM_BREAK = ROOT / "examples/dam_break/scene.toml"
SPLISH_VENV = venv_folder("splishsplash")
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


def parse_windows(text: str) -> list[tuple[float, float]]:
    """'0:0.1,0.3:0.5' -> [(0.0, 0.1), (0.3, 0.5)], simulated seconds."""
    out = []
    for part in text.split(","):
        a, b = (float(x) for x in part.split(":"))
        if not 0 <= a < b:
            raise SystemExit(f"window {part!r}: need 0 <= start < end")
        out.append((a, b))
    return out


# s: step times that land on a window edge up to rounding (SPlisHSPlasH's clock is float32: a few
# 1e-6 s off by t = 0.5 s), far below any dt here (>= 1 ms)
EPS = 1e-5


def summarise_windows(per_step: list[dict], windows: list[tuple[float, float]]) -> list[dict]:
    """Per window, the steps that start in [a, b), timed from the end of the step before.

    per_step[i]: after step i+1, its end time "t", the clocks "wall" and "cpu" (probe time left
    out), fluid count "n", "iterations", "dt", "rho_max" and "above" (share of fluid above rho0)."""
    out = []
    for a, b in windows:
        # Step i starts at per_step[i - 1]["t"]; the first step has no start clock.
        idx = [i for i in range(1, len(per_step)) if a - EPS <= per_step[i - 1]["t"] < b - EPS]
        w: dict = {"window": [a, b], "steps": len(idx)}
        if idx:
            start, end = per_step[idx[0] - 1], per_step[idx[-1]]
            rows = [per_step[i] for i in idx]
            wall, cpu, sim_s = (
                end["wall"] - start["wall"],
                end["cpu"] - start["cpu"],
                end["t"] - start["t"],
            )
            w.update(
                t_start=start["t"],
                t_end=end["t"],
                mean_iterations=sum(r["iterations"] for r in rows) / len(rows),
                iterations=[r["iterations"] for r in rows],
                dt_min=min(r["dt"] for r in rows),
                dt_max=max(r["dt"] for r in rows),
                wall_s=wall,
                cpu_s=cpu,
                sim_s=sim_s,
                fluid_particle_steps_per_s=sum(r["n"] for r in rows) / wall,
                sim_s_per_wall_s=sim_s / wall,
                cpu_s_per_step=cpu / len(rows),
                cpu_s_per_sim_s=cpu / sim_s,
                rho_max=max(r["rho_max"] for r in rows),
                above_rho0=sum(r["above"] for r in rows) / len(rows),
            )
        out.append(w)
    return out


class Clock:
    """Wall and CPU clocks that leave out the time spent in probes (`pause`/`resume`)."""

    def __init__(self) -> None:
        self.off_wall = self.off_cpu = 0.0

    def read(self) -> tuple[float, float, float, float]:
        w, c = time.perf_counter(), time.process_time()
        return w, c, w - self.off_wall, c - self.off_cpu

    def skip_since(self, w: float, c: float) -> None:
        self.off_wall += time.perf_counter() - w
        self.off_cpu += time.process_time() - c


# -- workers (each runs in its own process) ---------------------------------------------------


class BlewUp(Exception):
    """SPlisHSPlasH's fluid left the box by kilometres: stop its run there."""


def run_capilla(size: str, windows: list[tuple[float, float]], src: str | None) -> dict:
    if src:
        sys.path.insert(0, str(Path(src).resolve()))
    import numba
    import numpy as np

    import baker
    from baker import scene_io
    from baker.solver import Simulation

    class Probed(Simulation):
        """Keeps the density each step's pressure solve starts from (no extra work)."""

        def _solve_pressure(self, rho, *args):
            self.last_rho = rho
            return super()._solve_pressure(rho, *args)

    end_time = max(b for _, b in windows)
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
    sim = Probed(scene, DAM_BREAK.parent)
    setup_s = time.perf_counter() - t0
    sim.step(end_time)  # compile (or load the cache) outside the timing
    sim = Probed(scene, DAM_BREAK.parent)
    n = len(sim.state.x)
    rho0 = sim.rho0
    clock = Clock()
    per_step = []
    while sim.state.t < end_time - 1e-12:
        st = sim.step(end_time)
        w, c, wall, cpu = clock.read()
        r = sim.last_rho / rho0
        per_step.append(
            {
                "wall": wall,
                "cpu": cpu,
                "t": st.t,
                "dt": st.dt,
                "n": st.n,
                "iterations": st.iterations,
                "rho_max": float(r.max()),
                "above": float((r > 1).mean()),
            }
        )
        clock.skip_since(w, c)
    assert np.isfinite(sim.state.x).all()
    steps = len(per_step)
    return {
        "engine": "capilla",
        "baker": str(Path(baker.__file__).parent),
        "fluid": n,
        "boundary": sim.boundary.count,
        "steps": steps,
        "mean_iterations": sum(s["iterations"] for s in per_step) / steps,
        "mean_dt": sim.state.t / steps,
        "sim_time_s": sim.state.t,
        "setup_s": setup_s,
        "windows": summarise_windows(per_step, windows),
        "threads": numba.get_num_threads(),
        "threading_layer": numba.threading_layer(),
    }


# SPlisHSPlasH's simulationMethod numbers and each solver's settings block.
SPLISH_METHODS = {"iisph": 3, "dfsph": 4}


def splish_solver_block(solver: str, nominal: bool) -> dict:
    """The pressure solver's settings, to the same mean density error as capilla's 0.1 %."""
    if solver == "iisph":
        return {
            "IISPH": {
                "minIterations": 2,
                "maxIterations": 100,
                # in percent, of an error that is (1 - omega) of capilla's (module docstring)
                "maxError": 100 * MAX_ERROR * (1.0 if nominal else 1.0 - OMEGA),
            }
        }
    # DFSPH's error is the mean compression predicted with the pressure the iteration starts
    # from (TimeStepDFSPH::pressureSolveIteration), capilla's measure: the same 0.1 %. Its
    # divergence solve keeps SPlisHSPlasH's default 0.1 % a step.
    return {
        "DFSPH": {
            "minIterations": 2,
            "maxIterations": 100,
            "maxError": 100 * MAX_ERROR,
            "maxIterationsV": 100,
            "maxErrorV": 0.1,
            "enableDivergenceSolver": True,
        }
    }


def splish_scene(size: str, folder: Path, sim_time: float, nominal: bool, solver: str) -> Path:
    """SPlisHSPlasH's JSON scene for `size`, with absolute paths (its loader needs them here)."""
    models = SPLISH_VENV / "bin/data/models"
    scene = {
        "Configuration": {
            "particleRadius": R,
            "simulationMethod": SPLISH_METHODS[solver],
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
            **splish_solver_block(solver, nominal),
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


def start_splish(sph, scene: Path, folder: Path, stop_at: float):
    """SPlisHSPlasH's simulator on `scene`, headless, initialised and ready to run to stop_at."""
    base = sph.Exec.SimulatorBase()
    base.init(
        sceneFile=str(scene.resolve()),
        useGui=False,
        initialPause=False,
        useCache=False,
        outputDir=str(folder / "out"),
        stopAt=stop_at,
    )
    base.initSimulation()
    return base


def run_splish(size: str, windows: list[tuple[float, float]], nominal: bool, solver: str) -> dict:
    import numpy as np
    import pysplishsplash as sph

    end_time = max(b for _, b in windows)
    with tempfile.TemporaryDirectory(prefix="splish_") as tmp:
        folder = Path(tmp)
        # stopAt a hair early: its float32 clock lands just short of the end and would step again.
        scene = splish_scene(size, folder, end_time - EPS, nominal, solver)
        base = start_splish(sph, scene, folder, end_time - EPS)
        sim = sph.Simulation.getCurrent()
        fluid = sim.getFluidModel(0)
        step = sim.getTimeStep()
        step_class = sph.TimeStepIISPH if solver == "iisph" else sph.TimeStepDFSPH
        rho0 = fluid.getDensity0()
        clock = Clock()
        per_step = []

        try:  # the density field as an array where the wheel hands out its buffer
            np.array(fluid.getFieldBuffer("density"), copy=False)
            density_buffer = True
        except Exception:
            density_buffer = False

        def densities(k: int):
            if density_buffer:
                return np.array(fluid.getFieldBuffer("density"), copy=False)[:k]
            return np.array([fluid.getDensity(i) for i in range(k)])

        def after_step():
            w, c, wall, cpu = clock.read()
            tm = sph.TimeManager.getCurrent()
            k = fluid.numActiveParticles()
            r = densities(k) / rho0  # computed at the start of the step, as capilla's
            per_step.append(
                {
                    "wall": wall,
                    "cpu": cpu,
                    "t": tm.getTime(),
                    "dt": tm.getTimeStepSize(),
                    "n": k,
                    "iterations": step.getValueInt(step_class.SOLVER_ITERATIONS),
                    "rho_max": float(r.max()),
                    "above": float((r > 1).mean()),
                    "extent_m": extent(k),
                }
            )
            clock.skip_since(w, c)
            if not per_step[-1]["extent_m"] < 100:
                raise BlewUp  # runSimulation hands it back: no point stepping on

        def extent(k: int) -> float:
            # Largest coordinate of a sample of the fluid: the box is 12 m, so > 100 m is a blow-up.
            return max(
                max(abs(c) for c in fluid.getPosition(i)) for i in range(0, k, max(1, k // 1000))
            )

        base.setTimeStepCB(after_step)
        n = fluid.numActiveParticles()
        checks = {
            "kernel": sim.getValueInt(sph.Simulation.KERNEL_METHOD),
            "grad_kernel": sim.getValueInt(sph.Simulation.GRAD_KERNEL_METHOD),
            "method": sim.getValueInt(sph.Simulation.SIMULATION_METHOD),
            "max_error_percent": step.getValueFloat(step_class.MAX_ERROR),
            "cfl_factor": sim.getValueFloat(sph.Simulation.CFL_FACTOR),
            "cfl_method": sim.getValueInt(sph.Simulation.CFL_METHOD),
            "support_radius": sim.getSupportRadius(),
            "surface_tension_method": fluid.getValueInt(sph.FluidModel.SURFACE_TENSION_METHOD),
            "viscosity_method": fluid.getValueInt(sph.FluidModel.VISCOSITY_METHOD),
            "density_buffer": density_buffer,
        }
        # runSimulation samples the boundary before its first step: windows from 0 start at step 2.
        try:
            base.runSimulation()  # steps until stopAt, calling after_step after each
        except BlewUp:
            pass
        boundary = sum(
            sim.getBoundaryModel(i).numberOfParticles() for i in range(sim.numberOfBoundaryModels())
        )
        t_end = sph.TimeManager.getCurrent().getTime()
        base.cleanup()
        # SPlisHSPlasH can blow up (152K on 0.5 s, 2026-12-20): say when, keep the steps before.
        blown = [p["t"] for p in per_step if not p["extent_m"] < 100]
        if blown:
            # A window that reaches past the blow-up times only its steps before it.
            per_step = per_step[: next(i for i, p in enumerate(per_step) if p["t"] == blown[0])]
        steps = len(per_step)
        return {
            "engine": "splishsplash",
            "solver": solver,
            "fluid": n,
            "boundary": boundary,
            "steps": steps,
            "mean_iterations": sum(s["iterations"] for s in per_step) / steps,
            "mean_dt": t_end / steps,
            "sim_time_s": t_end,
            "windows": summarise_windows(per_step, windows),
            "threads": int(os.environ.get("OMP_NUM_THREADS", "0")),
            "checks": checks,
            "blew_up_at_s": blown[0] if blown else None,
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


def worker(engine: str, size: str, windows: str, threads: int, python: str, args) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    # Both engines run on OpenMP; capilla's threads wait passively (baker/__init__.py), so
    # SPlisHSPlasH's do too: spinning threads are many times slower on a shared machine.
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if engine == "splishsplash":
        env["LD_PRELOAD"] = GL_DISPATCH
    cmd = [python, str(Path(__file__).resolve()), "--worker", engine, "--sizes", size]
    cmd += ["--windows", windows] + (["--nominal"] if args.nominal else [])
    cmd += ["--splish-solver", args.splish_solver]
    if args.src and engine == "capilla":
        cmd += ["--src", args.src]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise SystemExit(f"{engine} {size} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


DEFAULT_WINDOWS = "0:0.1,0.3:0.5"


def window_text(args) -> str:
    if args.windows:
        return args.windows
    if args.sim_time is not None:  # the old single window (steps 2 to N of [skip, sim_time])
        return f"{args.skip!r}:{args.sim_time!r}"
    if args.skip:
        raise SystemExit("--skip needs --sim-time (or give --windows)")
    return DEFAULT_WINDOWS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="40k,152k")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="alternating capilla/SPlisHSPlasH pairs")
    ap.add_argument(
        "--windows",
        help=f"timed windows of simulated time, a:b,c:d (default {DEFAULT_WINDOWS}); "
        "steps between them run untimed",
    )
    ap.add_argument(
        "--sim-time", type=float, help="one window, --skip to SIM_TIME (the old behaviour)"
    )
    ap.add_argument(
        "--skip", type=float, default=0.0, help="simulated seconds run first, not timed"
    )
    ap.add_argument("--src", help="import capilla's baker from this folder")
    ap.add_argument(
        "--nominal", action="store_true", help="SPlisHSPlasH's maxError = 0.1 as well (see above)"
    )
    ap.add_argument(
        "--splish-solver",
        choices=sorted(SPLISH_METHODS),
        default="iisph",
        help="SPlisHSPlasH's pressure solver (dfsph: its default and fastest)",
    )
    ap.add_argument("--worker", choices=["capilla", "splishsplash"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    text = window_text(args)
    windows = parse_windows(text)
    if args.worker:
        if args.worker == "capilla":
            out = run_capilla(args.sizes, windows, args.src)
        else:
            out = run_splish(args.sizes, windows, args.nominal, args.splish_solver)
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
                "windows": windows,
                "src": args.src,
                "splish_solver": args.splish_solver,
                "load": load_average(),
            }
        )
    )
    rows = []
    for size in args.sizes.split(","):
        for k in range(args.rounds):
            order = ["capilla", "splishsplash"] if k % 2 == 0 else ["splishsplash", "capilla"]
            for engine in order:
                ticks0 = cpu_times()
                r = worker(engine, size, text, args.threads, python[engine], args)
                ticks1 = cpu_times()
                # The hypervisor's share of this VM's CPU time during the run (a shared host
                # slows wall clocks, not CPU clocks): read the wall ratios with it.
                steal = steal_share(ticks0, ticks1)
                r.update(size=size, round=k, load_after=load_average(), steal=round(steal, 3))
                if r["fluid"] != expected_count(BLOCKS[size]):
                    raise SystemExit(
                        f"{engine} {size}: {r['fluid']} fluid particles, expected "
                        f"{expected_count(BLOCKS[size])}"
                    )
                print(json.dumps(r), flush=True)
                if r.get("blew_up_at_s") is not None:
                    print(
                        f"{engine} {size} round {k} blew up at t = {r['blew_up_at_s']:.4f} s: its "
                        "windows time only the steps before",
                        flush=True,
                    )
                rows.append(r)
    print(
        f"\n{'size':5} {'engine':13} {'rnd':>3} {'window':>9} {'steps':>5} {'iters':>6} "
        f"{'dt min':>8} {'wall s':>7} {'CPU ms/st':>9} {'p-steps/s':>10} {'sim/wall':>8} "
        f"{'rho_max':>7} {'>rho0':>6} load steal"
    )
    for r in rows:
        for w in r["windows"]:
            label = f"{w['window'][0]:g}-{w['window'][1]:g}"
            if not w["steps"]:
                print(f"{r['size']:5} {r['engine']:13} {r['round']:3d} {label:>9} no steps")
                continue
            print(
                f"{r['size']:5} {r['engine']:13} {r['round']:3d} {label:>9} {w['steps']:5d} "
                f"{w['mean_iterations']:6.2f} {w['dt_min']:8.2e} {w['wall_s']:7.2f} "
                f"{1000 * w['cpu_s_per_step']:9.1f} {w['fluid_particle_steps_per_s']:10.3g} "
                f"{w['sim_s_per_wall_s']:8.4f} {w['rho_max']:7.3f} {w['above_rho0']:6.2f} "
                f"{r['load_after'][0]} {100 * r['steal']:.0f}%"
            )
    print("\nratios, capilla / SPlisHSPlasH (CPU: SPlisHSPlasH's over capilla's)")
    for size in args.sizes.split(","):
        for k in range(args.rounds):
            pair = {r["engine"]: r for r in rows if r["size"] == size and r["round"] == k}
            both = zip(pair["capilla"]["windows"], pair["splishsplash"]["windows"], strict=True)
            for cw, pw in both:
                label = f"{cw['window'][0]:g}-{cw['window'][1]:g} s"
                if not (cw["steps"] and pw["steps"]):
                    print(f"{size} round {k} {label}: a window without steps")
                    continue
                print(
                    f"{size} round {k} {label}: fluid particle-steps/s "
                    f"{cw['fluid_particle_steps_per_s'] / pw['fluid_particle_steps_per_s']:.2f}; "
                    f"simulated s/wall s {cw['sim_s_per_wall_s'] / pw['sim_s_per_wall_s']:.2f}; "
                    f"CPU a step {pw['cpu_s_per_step'] / cw['cpu_s_per_step']:.2f}; "
                    f"CPU a simulated s {pw['cpu_s_per_sim_s'] / cw['cpu_s_per_sim_s']:.2f}; "
                    f"iterations {cw['mean_iterations']:.2f} / {pw['mean_iterations']:.2f}"
                )


if __name__ == "__main__":
    main()
