"""A drop on a board at every particle size, with the defaults: is it calm?

A ball of radius 10 r (about 520 particles) falls from 0.5 of its radius onto a box board; the
scene sets only the particle radius, the fluid (ball, and optionally the surface tension) and the
board (optionally its adhesion and friction); everything else is the scene model's default, the
viscosity included (0.01 (r / 0.05 m)^1.5). Each size runs for the same number of time units
sqrt(h / g) (1 s at r = 1 mm, 50 units), or the same number of seconds (--seconds); the table
gives the particles left on the board, the mean and largest speed at the end, also in units of
sqrt(g h), the steps, and which bound limited them.

    python bench/drop_scale.py [--radii 0.0005,0.001,0.005,0.05] [--units 50 | --seconds 1]
                               [--cohesion 1 --curvature 1 | --sigma 0.072]
                               [--adhesion 0 --friction 0 | --friction nu]
                               [--viscosity V]   # a fixed viscosity at every size (the old 0.01)
                               [--threads 1]

One thread by default: a 515-particle step is a few milliseconds of work split over ~20
parallel regions, and on a loaded machine each region waits for both threads to be scheduled
(2.5 ms a step on one thread against 46 ms on two at load 8.5, bench/RESULTS.md).

Prints one line per size and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
G = 9.81


def limiter(st, dt_max: float) -> str:
    bounds = {
        "cfl": st.cfl_bound,
        "force": st.force_bound,
        "capillary": st.capillary_bound,
        "viscous": st.viscous_bound,
        "dt_max": dt_max,
    }
    return min(bounds, key=bounds.get)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--radii", default="0.0005,0.001,0.005,0.05")
    ap.add_argument("--units", type=float, default=50.0, help="time in units of sqrt(h / g)")
    ap.add_argument("--seconds", type=float, help="the same time in seconds at every size instead")
    ap.add_argument("--cohesion", type=float)
    ap.add_argument("--curvature", type=float)
    ap.add_argument("--sigma", type=float, help="fluid.surface_tension.sigma in N/m")
    ap.add_argument("--adhesion", type=float, default=0.0)
    ap.add_argument(
        "--friction", default="0", help="m^2/s, or 'nu': the fluid's viscosity at each size"
    )
    ap.add_argument("--viscosity", type=float)
    ap.add_argument("--height", type=float, default=0.55, help="fall height in drop radii")
    ap.add_argument("--capillary", type=float, help="time_step.capillary")
    ap.add_argument("--relax", type=float, default=0.0, help="zero-gravity units sqrt(h/g) first")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    import numpy as np
    from physics_util import drop_scene, settle

    from baker.scene import default_viscosity

    rows = []
    for r in (float(x) for x in args.radii.split(",")):
        h = 4 * r
        unit = math.sqrt(h / G)
        doc = drop_scene(
            r,
            args.cohesion,
            args.curvature,
            args.adhesion,
            (args.viscosity or default_viscosity(r))
            if args.friction == "nu"
            else float(args.friction),
            args.viscosity,
            args.sigma,
            args.height,
            args.capillary,
        )
        t0 = time.perf_counter()
        sim, steps = settle(doc, args.seconds or args.units * unit, args.relax * unit)
        # Every particle may have left the domain: report zero speeds then.
        speed = np.sqrt((sim.state.v**2).sum(axis=1)) if len(sim.state.v) else np.zeros(1)
        z = sim.state.x[:, 2]
        counts: dict[str, int] = {}
        for st in steps:
            k = limiter(st, sim.scene.time_step.dt_max)
            counts[k] = counts.get(k, 0) + 1
        cohesion, curvature = sim.scene.fluid.surface_tension.coefficients(
            sim.scene.fluid.rest_density, h
        )
        row = {
            "r": r,
            "cohesion": cohesion,
            "curvature": curvature,
            "n0": steps[0].n + steps[0].removed if steps else len(sim.state.x),
            "n": len(sim.state.x),
            "viscosity": sim.scene.fluid.viscosity,
            "t": sim.state.t - args.relax * unit,
            "mean_speed": float(speed.mean()),
            "max_speed": float(speed.max()),
            "mean_speed_units": float(speed.mean() / math.sqrt(G * h)),
            "on_board": int(((z > 0) & (z < 3 * 10 * r)).sum()),
            "kept_out": sum(st.kept_out for st in steps),
            "steps": len(steps),
            "limits": counts,
            "wall": time.perf_counter() - t0,
        }
        print(row, file=sys.stderr, flush=True)
        rows.append(row)
    span = f"{args.seconds:g} s" if args.seconds else f"{args.units:g} sqrt(h/g)"
    print(
        f"\ndrop of radius 10 r on a board, {span}, cohesion {args.cohesion}, curvature "
        f"{args.curvature}, sigma {args.sigma}, adhesion {args.adhesion:g}, friction "
        f"{args.friction}, viscosity {args.viscosity or 'default'}, fall {args.height:g} R, "
        f"capillary {args.capillary or 'default'}, relaxed {args.relax:g} units first, "
        f"{args.threads} thread(s)\n"
    )
    print(
        "| r mm | cohesion / curvature | on the board | nu m^2/s | t s | mean speed m/s | max m/s "
        "| mean / sqrt(g h) | steps | limited by | safety-net moves | wall s |"
    )
    print("|" + "---|" * 12)
    for w in rows:
        lim = ", ".join(f"{k} {v}" for k, v in sorted(w["limits"].items(), key=lambda kv: -kv[1]))
        print(
            f"| {w['r'] * 1e3:g} | {w['cohesion']:.3g} / {w['curvature']:.3g} "
            f"| {w['on_board']} of {w['n0']} | {w['viscosity']:.3g} | {w['t']:.3g} "
            f"| {w['mean_speed']:.4f} | {w['max_speed']:.4f} | {w['mean_speed_units']:.3f} "
            f"| {w['steps']} | {lim} | {w['kept_out']} | {w['wall']:.0f} |"
        )


if __name__ == "__main__":
    # baker from the repository root; the drop and its run from tests/physics_util.py, which
    # tests/test_drop_scale.py asserts on.
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    main()
