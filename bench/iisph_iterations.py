"""Why does capilla's IISPH take more iterations than SPlisHSPlasH's on the matched dam break?

Runs one side of bench/vs_splishsplash.py's scene (40K or 152K) for --steps steps on one thread
and prints, per step: dt, pressure iterations, the solver's error, and the state the solver
works on: the share of fluid particles denser than rho0, the mean rho / rho0, the share with a
positive pressure after the solve, and the mean pressure. One knob at a time can be changed on
capilla's side, without touching baker/:

  --mass-scale F   fluid mass x F (SPlisHSPlasH's git source has particle volume 0.8 (2r)^3;
                   the 2.19.0 wheel measured has 1.0 (2r)^3, as capilla: the splish side prints it)
  --wall-scale F   boundary psi x F (F = 1 / 0.70 gives Akinci 2012's unscaled volumes)
  --fluid-gap G    the fluid starts G spacings from the walls (1); with --wall-scale 1.4286,
                   G = 1.098 is where lattice fluid by a flat wall reads rho0 (a calm start)
  --pressure-wall-scale F   psi x F in the pressure solve and the pressure force only (the
                   density keeps the calibrated psi; F = 1 / 0.70: Akinci's volumes there)
  --warm F         warm start p = F p_last (capilla and SPlisHSPlasH: 0.5)
  --omega W        Jacobi relaxation (both: 0.5)
  --tol E          max_density_error (0.001); --min-iter N (2)
  --sph-aii        a_ii as SPlisHSPlasH computes it (with a d_bi term for boundary neighbours)
  --dt S           a fixed time step (time_step.mode = fixed)
  --also-dt F      also solve every step's state at dt x F, its pressures thrown away: the
                   iterations a shorter step would need in the same flow
  --precondition sph | walls:F   the Jacobi update divides the exact residual by another
                   diagonal (SPlisHSPlasH's a_ii, or a_ii with the wall volumes x F): the
                   system and the error tested stay capilla's
  --until T        run to T seconds instead of --steps; --window A:B also summarises the steps
                   ending in (A, B] s; --quiet: no line per step

    .venv/bin/python bench/iisph_iterations.py capilla --size 40k --steps 20 [--src DIR] [knobs]
    bench/.venvs/splishsplash/bin/python bench/iisph_iterations.py splish --size 40k --steps 20
(the second runs in the SPlisHSPlasH venv that bench/vs_splishsplash.py makes, common.venv_folder;
it needs LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0, which the
`splish` command sets by re-executing itself). Prints one JSON line per step and a summary.

Finding (2026-12-20): SPlisHSPlasH's fewer iterations over the first
0.1 s are its start-up transient: its unscaled Akinci walls push the fluid off at steps 1-2 (38
and 18 iterations at 40K), leaving it expanded and mostly pressure-free, so steps 3-33 stop at
minIterations (2). Once settled (steps 61-100) it takes 7.3 a step against capilla's 8.0.

Finding (2026-12-22, bench/RESULTS.md "Pressure iterations at 152K"): at 152K, 12.4 against 6.4
in 0.3-0.5 s comes from the wall volumes (capilla's calibrated ones against Akinci's): with
--wall-scale 1.4286 --sph-aii capilla's solver takes 7.2 and follows SPlisHSPlasH's flow; the
time step (--also-dt) and the update's diagonal (--precondition) are not the cause.

Finding (2026-12-22, later, bench/RESULTS.md "Akinci's volumes in the pressure solve alone"): nor
are the wall volumes themselves. Akinci's in the pressure solve alone (--pressure-wall-scale
1.4286) take 12.6 at 152K, and Akinci's everywhere with a calm start (--fluid-gap 1.098
--wall-scale 1.4286) 12.5: the 4.6 came from the kick of overdense walls at the start.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
# --src DIR: import baker from DIR (e.g. `git archive HEAD baker | tar -x -C DIR`), so that a
# working tree in the middle of an edit does not change what is measured.
if "--src" in sys.argv:
    sys.path.insert(0, sys.argv[sys.argv.index("--src") + 1])

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import vs_splishsplash as vs  # noqa: E402  (the scenes of the side-by-side benchmark)


def capilla(args) -> list[dict]:
    import numpy as np

    from baker import passes, scene_io
    from baker.solver import Simulation

    block = SIZES[args.size]
    overrides = [
        f"fluid.particle_radius={vs.R}",
        f"fluid.source[0].max={list(block)}",
        f"fluid.viscosity={vs.VISCOSITY}",
        f"fluid.surface_tension.cohesion={vs.TENSION}",
        f"fluid.surface_tension.curvature={vs.TENSION}",
        f"boundary[0].adhesion={vs.ADHESION}",
        f"solver.max_density_error={args.tol}",
        f"solver.min_iterations={args.min_iter}",
        "solver.max_iterations=100",
        f"solver.relaxation={args.omega}",
        "time_step.cfl=0.2",
        f"time_step.dt_max={vs.DT_MAX}",
    ]
    if args.dt:
        overrides += ["time_step.mode=fixed", f"time_step.dt={args.dt}"]
    # --fluid-gap G: the fluid's first layer G spacings from the floor and the walls it starts at
    # (1: the lattice's one spacing), the tank widened so the far side wall is G spacings away too.
    d = (args.fluid_gap - 1.0) * 2 * vs.R
    width = block[1] + 2 * d
    if d:
        overrides[1] = f"fluid.source[0].max={[block[0] + d, block[1] + d, block[2] + d]}"
        overrides += [f"fluid.source[0].min={[d, d, d]}"]
    if block[1] < 12.0 or d:
        # A slice of the dam break: the tank as wide as the block (its depth and the run of the
        # surge the same, a tenth of the particles at 1.2 m).
        overrides += [f"boundary[0].max=[12.0, {width}, 8.0]"]
        overrides += [f"scene.domain.max=[12.1, {width + 0.1}, 8.1]"]
    scene, _ = scene_io.load(vs.DAM_BREAK, overrides)
    probe: dict = {}

    class Probe(Simulation):
        def _solve_pressure(self, rho, a_np, dt, walls, nb):
            if args.also_dt:
                # The same state solved at dt x F, its pressures thrown away: the iterations a
                # shorter (or longer) step would need here, the flow left as it is.
                _, _, its, _ = self._solve_at(rho, a_np, args.also_dt * dt, walls, nb, {})
                probe["iterations_also_dt"] = its
            return self._solve_at(rho, a_np, dt, walls, nb, probe)

        def _solve_at(self, rho, a_np, dt, walls, nb, probe):
            # Simulation._solve_pressure with the warm-start factor as a knob.
            st, m, const, solver = self.state, self.mass, self.constants, self.scene.solver
            if args.pressure_wall_scale != 1.0:
                walls = walls._replace(psi=walls.psi * args.pressure_wall_scale)
            n = len(st.x)
            v_adv, d_ii, grad_sum, grad_sq = passes.predict_advection(
                st.v, a_np, rho, walls, const, dt, nb
            )
            rho_adv, a_ii = passes.predict_density(v_adv, d_ii, rho, walls, const, dt, nb)
            exact = passes.PressureSystem(rho, rho_adv, a_ii, grad_sum, grad_sq)
            if args.sph_aii:
                # SPlisHSPlasH's a_ii also takes -d_bi . grad W_ib for each boundary neighbour b,
                # as if b moved under i's pressure: -sum_b psi_b dt^2 m / rho_i^2 |grad W_ib|^2.
                fb = nb.fb
                g2 = (fb.grad**2).sum(axis=1) * walls.psi[fb.nbr]
                owner = np.repeat(np.arange(n), np.diff(fb.start))
                a_ii = a_ii - dt * dt * m / (rho * rho) * np.bincount(owner, g2, minlength=n)
            system = passes.PressureSystem(rho, rho_adv, a_ii, grad_sum, grad_sq)
            if args.precondition:
                # Another diagonal D in the update only: p' = p - omega r / D with r the exact
                # residual, so the system solved and the error tested stay capilla's. Handing
                # pressure_jacobi D for a_ii and rho_adv + (a_ii - D) p gives exactly that.
                diag = _diagonal(args.precondition, exact, rho, a_np, dt, walls, nb, const)
            p = args.warm * st.p
            iterations, error, errors = 0, math.inf, []
            while iterations < solver.max_iterations:
                dij_pj, c = passes.sum_dij_pj(m * p / (rho * rho), p, d_ii, dt, nb)
                if args.precondition:
                    shifted = exact._replace(rho_adv=rho_adv + (a_ii - diag) * p, a_ii=diag)
                    system = shifted
                p, err = passes.pressure_jacobi(p, dij_pj, c, system, const, dt, nb)
                iterations += 1
                error = float(err.sum()) / n
                errors.append(error)
                if iterations >= solver.min_iterations and error <= solver.max_density_error:
                    break
            # The error the returned pressures leave, on capilla's own system (its exact a_ii):
            # the same measure for every knob, which --sph-aii's stopping test is not.
            dij_pj, c = passes.sum_dij_pj(m * p / (rho * rho), p, d_ii, dt, nb)
            _, err = passes.pressure_jacobi(p, dij_pj, c, exact, const, dt, nb)
            probe["final_error"] = float(err.sum()) / n
            r = rho / self.rho0
            probe.update(
                # The density the step starts from (the walls' calibrated psi): the error the
                # last step's pressures left, the same measure for every knob.
                over_mean=float(np.maximum(r - 1.0, 0.0).mean()),
                compressed=float((r > 1).mean()),
                rho_mean=float(r.mean()),
                rho_max=float(r.max()),
                rho_adv_over=float((rho_adv > self.rho0).mean()),
                positive_p=float((p > 0).mean()),
                p_mean=float(p.mean()),
                errors=[round(e, 6) for e in errors],
            )
            return v_adv, p, iterations, error

    if args.pressure_wall_scale != 1.0:
        # The pressure force's walls as the solve's (step() calls it outside _solve_pressure).
        force = passes.pressure_acceleration

        def scaled_force(p, rho, bnd, const, nb):
            return force(p, rho, bnd._replace(psi=bnd.psi * args.pressure_wall_scale), const, nb)

        passes.pressure_acceleration = scaled_force
    sim = Probe(scene, vs.DAM_BREAK.parent)
    sim.mass *= args.mass_scale
    sim.walls.psi *= args.wall_scale
    n = len(sim.state.x)
    out = []
    k = 0
    while (sim.state.t < args.until - 1e-12) if args.until else (k < args.steps):
        k += 1
        c0 = time.process_time()
        st = sim.step(10.0)
        out.append(
            {
                "step": k,
                "t": round(st.t, 6),
                "dt": st.dt,
                "iterations": st.iterations,
                "error": st.density_error,
                "cpu_s": round(time.process_time() - c0, 3),
                **probe,
            }
        )
        if not args.quiet:
            print(json.dumps(out[-1]), flush=True)
    assert np.isfinite(sim.state.x).all()
    z = sim.state.x[:, 2]
    import baker

    end = {"fluid": n, "boundary": sim.boundary.count, "z_mean_end": float(z.mean())}
    print(json.dumps({**end, "baker": baker.__file__}))
    return out


def _diagonal(kind: str, exact, rho, a_np, dt, walls, nb, const):
    """--precondition: "sph" is SPlisHSPlasH's a_ii (a -d_bi . grad W_ib term for each
    boundary neighbour); "walls:F" is a_ii computed with the boundary volumes x F."""
    import numpy as np

    from baker import passes

    m, n = const.m, len(rho)
    fb = nb.fb
    if kind == "sph":
        g2 = (fb.grad**2).sum(axis=1) * walls.psi[fb.nbr]
        owner = np.repeat(np.arange(n), np.diff(fb.start))
        return exact.a_ii - dt * dt * m / (rho * rho) * np.bincount(owner, g2, minlength=n)
    scale = float(kind.split(":")[1])
    stiff = walls._replace(psi=walls.psi * scale)
    v = np.zeros((n, 3))
    _, d_ii, _, _ = passes.predict_advection(v, a_np, rho, stiff, const, dt, nb)
    return passes.predict_density(v, d_ii, rho, stiff, const, dt, nb)[1]


def splish(args) -> list[dict]:
    if os.environ.get("LD_PRELOAD") != vs.GL_DISPATCH:
        env = dict(os.environ, LD_PRELOAD=vs.GL_DISPATCH)
        sys.exit(subprocess.run([sys.executable, *sys.argv], env=env).returncode)
    import tempfile

    import pysplishsplash as sph

    steps = args.steps
    sim_time = steps * vs.DT_MAX + 1e-9  # every step of these runs is dt_max (checked below)
    out = []
    with tempfile.TemporaryDirectory(prefix="splish_") as tmp:
        folder = Path(tmp)
        scene = vs.splish_scene(args.size, folder, sim_time, nominal=args.nominal)
        data = json.loads(scene.read_text())
        if args.tol_percent is not None:
            data["Configuration"]["IISPH"]["maxError"] = args.tol_percent
        scene.write_text(json.dumps(data))
        base = vs.start_splish(sph, scene, folder, sim_time)
        sim = sph.Simulation.getCurrent()
        fluid = sim.getFluidModel(0)
        step = sim.getTimeStep()
        n = fluid.numActiveParticles()
        rho0 = fluid.getDensity0()
        clock = [time.process_time()]

        def after_step():
            cpu = time.process_time() - clock[0]  # the step alone, not this probe's reads
            tm = sph.TimeManager.getCurrent()
            r = [fluid.getDensity(i) / rho0 for i in range(n)]
            # getSimulationData() hands back a copy: take it after every step.
            data_iisph = step.getSimulationData()
            p = [data_iisph.getPressure(0, i) for i in range(n)]
            out.append(
                {
                    "step": len(out) + 1,
                    "t": round(tm.getTime(), 6),
                    "dt": tm.getTimeStepSize(),
                    "iterations": step.getValueInt(sph.TimeStepIISPH.SOLVER_ITERATIONS),
                    "cpu_s": round(cpu, 3),
                    "compressed": sum(x > 1 for x in r) / n,
                    "rho_mean": sum(r) / n,
                    "rho_max": max(r),
                    "positive_p": sum(x > 0 for x in p) / n,
                    "p_mean_pa": rho0 * sum(p) / n,  # its pressures are divided by rho0
                }
            )
            print(json.dumps(out[-1]), flush=True)
            clock[0] = time.process_time()

        base.setTimeStepCB(after_step)
        print(
            json.dumps(
                {
                    "fluid": n,
                    "volume0": fluid.getVolume(0),
                    "volume_over_diam3": fluid.getVolume(0) / (2 * vs.R) ** 3,
                    "mass0": fluid.getMass(0),
                    "max_error_percent": step.getValueFloat(sph.TimeStepIISPH.MAX_ERROR),
                }
            ),
            flush=True,
        )
        base.runSimulation()
        b = sim.getBoundaryModel(0)
        vols = [b.getVolume(i) for i in range(b.numberOfParticles())]
        print(
            json.dumps(
                {
                    "boundary": b.numberOfParticles(),
                    "boundary_volume_mean": sum(vols) / len(vols),
                    "z_mean_end": sum(fluid.getPosition(i)[2] for i in range(n)) / n,
                }
            ),
            flush=True,
        )
        base.cleanup()
    return out


def summary(rows: list[dict], label: str, window: tuple[float, float] | None = None) -> None:
    if window:
        rows = [r for r in rows if window[0] < r["t"] <= window[1] + 1e-9]
    if not rows:
        return
    timed = rows if window else (rows[1:] or rows)
    mean = sum(r["iterations"] for r in timed) / len(timed)
    dts = sorted({r["dt"] for r in rows})
    print(
        json.dumps(
            {
                "summary": label,
                "window_s": list(window) if window else None,
                "steps": len(rows),
                "mean_iterations_steps_2_N": round(mean, 3),
                "mean_iterations_all": round(sum(r["iterations"] for r in rows) / len(rows), 3),
                # The error each step stopped at (its own test) and the one its returned
                # pressures leave on capilla's exact system (the same measure for every knob).
                **{
                    f"mean_{k}": sum(r[k] for r in rows) / len(rows)
                    for k in ("error", "final_error", "over_mean", "rho_mean", "rho_max")
                    if k in rows[0]
                },
                **(
                    {
                        "mean_iterations_also_dt": round(
                            sum(r["iterations_also_dt"] for r in rows) / len(rows), 3
                        )
                    }
                    if "iterations_also_dt" in rows[0]
                    else {}
                ),
                "dt_min": dts[0],
                "dt_max": dts[-1],
                "load": [round(x, 2) for x in os.getloadavg()],
            }
        )
    )


# The blocks of bench/vs_splishsplash.py, and a 1.2 m slice of the 152K one in a tank as wide
# (15K particles: the same depth, the same settling, a tenth of the time).
SIZES = {**vs.BLOCKS, "slice": (2.6, 1.2, 5.2)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("engine", choices=["capilla", "splish"])
    ap.add_argument("--size", default="40k", choices=sorted(SIZES))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--src", help="import baker from this folder (read before argparse)")
    ap.add_argument("--mass-scale", type=float, default=1.0)
    ap.add_argument("--wall-scale", type=float, default=1.0)
    ap.add_argument("--pressure-wall-scale", type=float, default=1.0)
    ap.add_argument("--fluid-gap", type=float, default=1.0, help="spacings from the walls")
    ap.add_argument("--warm", type=float, default=0.5)
    ap.add_argument("--omega", type=float, default=0.5)
    ap.add_argument("--tol", type=float, default=vs.MAX_ERROR)
    ap.add_argument("--min-iter", type=int, default=2)
    ap.add_argument("--sph-aii", action="store_true", help="SPlisHSPlasH's boundary a_ii term")
    ap.add_argument("--nominal", action="store_true", help="SPlisHSPlasH: maxError 0.1 %%")
    ap.add_argument("--tol-percent", type=float, default=None, help="SPlisHSPlasH maxError")
    ap.add_argument("--until", type=float, default=0.0, help="run to this time (s), not --steps")
    ap.add_argument("--window", help="A:B, also summarise the steps ending in (A, B] s")
    ap.add_argument("--dt", type=float, default=0.0, help="capilla: a fixed time step (s)")
    ap.add_argument("--also-dt", type=float, default=0.0, help="also solve each state at dt x F")
    ap.add_argument("--precondition", help="sph or walls:F, another diagonal in the update only")
    ap.add_argument("--quiet", action="store_true", help="no line per step")
    args = ap.parse_args()
    rows = capilla(args) if args.engine == "capilla" else splish(args)
    knobs = {k: v for k, v in vars(args).items() if k not in ("engine", "src")}
    summary(rows, f"{args.engine} {json.dumps(knobs)}")
    if args.window:
        a, b = (float(x) for x in args.window.split(":"))
        summary(rows, f"{args.engine} window", (a, b))


if __name__ == "__main__":
    main()
