"""Strong cohesion and the time step: where the force bound alone stops being enough.

A block of fluid in zero gravity (examples/cube_to_sphere, 768 particles, r = 0.05 m) pulls itself
into a ball with cohesion = curvature = c, under the adaptive time step with a generous dt_max (so
that dt_max is not what limits). For each c it runs the force and CFL bounds alone (capillary 0)
and with the capillary bound (time_step.capillary), and a reference with a fixed small
dt = 0.5 / omega_c. Over the second half it compares the kinetic energy and the fastest particle
with the reference's: a run that loses particles or goes NaN has blown up; one whose kinetic energy
stays above 1.5 times the reference's has a drop that never settles (it boils: the force bound
lets dt grow past the stability limit once the drop is calm, the surface oscillations grow, the
accelerations grow, the force bound cuts dt, and so on).

--critical adds, for each c, the largest fixed dt (in units of 1 / omega_c) that stays stable, by
bisection on the number of steps per 0.25 s frame: symplectic Euler's limit is omega dt = 2.

    python bench/cohesion_dt.py [--coefficients 1,2,5,10,20,50,100] [--capillary 0,1]
                                [--time 3] [--dt-max 0.05] [--threads 1] [--critical]
                                [--spline density]

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples/cube_to_sphere/scene.toml"


def cube(c: float, curvature: float, overrides: list[str], spline: str = "akinci2013"):
    """The zero-gravity cube with cohesion c (along `spline`) and the given curvature."""
    from baker import scene_io
    from baker.solver import Simulation

    tension = [
        f"fluid.surface_tension.cohesion={c}",
        f"fluid.surface_tension.curvature={curvature}",
        f'fluid.surface_tension.spline="{spline}"',
    ]
    scene, _ = scene_io.load(SCENE, tension + overrides)
    return Simulation(scene, SCENE.parent)


def run(
    c: float,
    capillary: float,
    sim_time: float,
    dt_max: float,
    fixed_dt: float | None = None,
    fps: float = 24,
    curvature: float | None = None,
    spline: str = "akinci2013",
):
    import numpy as np

    frames = round(sim_time * fps)
    overrides = [
        f"scene.fps={fps}",
        f"scene.frames=[1, {frames + 1}]",
        f"time_step.dt_max={dt_max}",
        f"time_step.capillary={capillary}",
    ]
    if fixed_dt is not None:
        overrides += ['time_step.mode="fixed"', f"time_step.dt={fixed_dt}"]
    sim = cube(c, c if curvature is None else curvature, overrides, spline)
    scene = sim.scene
    n0 = len(sim.state.x)
    steps, late = [], []  # late: (kinetic energy, fastest particle) per frame, second half
    t0 = time.perf_counter()
    for f in range(2, frames + 2):
        target = scene.frame_time(f)
        while sim.state.t < target:
            steps.append(sim.step(target))
        x, v = sim.state.x, sim.state.v
        if len(x) < n0 or not np.isfinite(x).all():
            break
        if sim.state.t > sim_time / 2 + 1e-9:
            speed2 = (v**2).sum(axis=1)
            late.append((0.5 * sim.mass * speed2.sum(), math.sqrt(speed2.max())))
    wall = time.perf_counter() - t0
    x = sim.state.x
    ok = len(x) == n0 and bool(np.isfinite(x).all()) and len(late) > 0
    limits = {"cfl": 0, "force": 0, "capillary": 0, "dt_max": 0}
    for s in steps:
        bounds = {"cfl": s.cfl_bound, "force": s.force_bound, "capillary": s.capillary_bound}
        bounds["dt_max"] = dt_max
        limits[min(bounds, key=bounds.get)] += 1
    dts = np.array([s.dt for s in steps])
    c0 = x - x.mean(axis=0)
    ev = np.linalg.eigvalsh(c0.T @ c0 / max(len(x), 1)) if len(x) > 3 else np.ones(3)
    return {
        "c": c,
        "capillary": capillary,
        "fixed": fixed_dt is not None,
        "omega_c": sim.omega_capillary,
        "ok": ok,
        "n": len(x),
        "steps": len(steps),
        "dt_mean": float(dts.mean()),
        "dt_max_taken": float(dts.max()),
        "limits": limits,
        "iterations": float(np.mean([s.iterations for s in steps])),
        "ke": float(np.mean([k for k, _ in late])) if ok else math.inf,
        "speed": max(s for _, s in late) if ok else math.inf,
        "axis_ratio": float(np.sqrt(max(ev.min(), 0) / ev.max())),
        "spread": float(np.linalg.norm(c0, axis=1).max()) if len(x) else math.inf,
        "wall": wall,
    }


def critical(
    c: float, curvature: float, sim_time: float, spline: str = "akinci2013"
) -> tuple[float, float]:
    """(stable, unstable) omega_c dt of a fixed dt: bisection on the steps per 0.25 s frame, a
    run being unstable when it loses particles or its late kinetic energy is 3x the reference's."""
    frame = 0.25
    omega = cube(c, curvature, [], spline).omega_capillary

    def energy(steps: int) -> float:
        return run(c, 0.0, sim_time, 1.0, frame / steps, 1 / frame, curvature, spline)["ke"]

    ref = energy(math.ceil(2 * frame * omega))
    stable, unstable = math.ceil(frame * omega), max(1, int(frame * omega / 5))
    while stable - unstable > 1:
        mid = (stable + unstable) // 2
        if energy(mid) > 3 * ref:
            unstable = mid
        else:
            stable = mid
    return frame / stable * omega, frame / unstable * omega


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--coefficients", default="1,2,5,10,20,50,100")
    ap.add_argument("--capillary", default="0,1", help="capillary factors; 0: force + CFL only")
    ap.add_argument("--time", type=float, default=3.0, help="simulated seconds")
    ap.add_argument("--dt-max", type=float, default=0.05)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--critical", action="store_true", help="also bisect the fixed-dt limit")
    ap.add_argument("--spline", choices=["akinci2013", "density"], default="akinci2013")
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    coefficients = [float(c) for c in args.coefficients.split(",")]
    factors = [float(c) for c in args.capillary.split(",")]
    rows = []
    for c in coefficients:
        omega = cube(c, c, [], args.spline).omega_capillary
        ref = run(c, 0.0, args.time, args.dt_max, fixed_dt=0.5 / omega, spline=args.spline)
        print(f"c={c:g} reference dt={ref['dt_mean'] * 1e3:.3f} ms: {ref}", file=sys.stderr)
        for cap in factors:
            r = run(c, cap, args.time, args.dt_max, spline=args.spline)
            r["ke_ratio"] = r["ke"] / ref["ke"]
            r["speed_ratio"] = r["speed"] / ref["speed"]
            r["settles"] = r["ok"] and r["ke_ratio"] <= 1.5
            print(r, file=sys.stderr, flush=True)
            rows.append(r)
    print(
        f"\ncube_to_sphere (768 particles, r = 0.05 m), cohesion = curvature = c "
        f"({args.spline} spline), "
        f"{args.time:g} s simulated, dt_max {args.dt_max:g} s, {args.threads} thread(s); "
        "KE and max speed over the second half, KE against a fixed dt = 0.5 / omega_c\n"
    )
    print(
        "| c | omega_c 1/s | bounds | blow-up | drop settles | mean dt ms | largest omega_c dt "
        "| steps "
        "| limited by cfl/force/capillary/dt_max | mean iterations | max speed m/s "
        "| KE / reference | axis ratio | wall s |"
    )
    print("|" + "---|" * 14)
    for r in rows:
        mode = "force + CFL" if r["capillary"] == 0 else f"+ capillary {r['capillary']:g}"
        lim = "/".join(str(r["limits"][k]) for k in ("cfl", "force", "capillary", "dt_max"))
        print(
            f"| {r['c']:g} | {r['omega_c']:.0f} | {mode} | {'no' if r['ok'] else 'yes'} "
            f"| {'yes' if r['settles'] else 'no'} "
            f"| {r['dt_mean'] * 1e3:.2f} | {r['dt_max_taken'] * r['omega_c']:.2f} | {r['steps']} "
            f"| {lim} | {r['iterations']:.1f} | {r['speed']:.2f} | {r['ke_ratio']:.2f} "
            f"| {r['axis_ratio']:.3f} | {r['wall']:.1f} |"
        )

    if args.critical:
        print("\n| cohesion | curvature | fixed dt stable at omega_c dt | unstable at |")
        print("|---|---|---|---|")
        for c in coefficients:
            for ratio in (0.0, 1.0, 2.0):
                lo, hi = critical(c, ratio * c, args.time, args.spline)
                print(f"| {c:g} | {ratio * c:g} | {lo:.2f} | {hi:.2f} |", flush=True)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
