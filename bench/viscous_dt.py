"""The explicit viscosity and the time step: where a fixed dt goes unstable, in units of 1/omega_v.

omega_v = timestep.viscous_rate * nu (57.0 nu / h^2) is the fastest decay rate of the viscosity
operator on the rest lattice; forward Euler on that mode is stable while omega_v dt < 2. Each case
below is a resting drop or block with small random velocities (1 mm/s) added at t = 0; a fixed dt
is stepped `--steps` times, and a run counts as unstable when its fastest particle ends up more
than 3 times faster than in a reference run at dt = 0.5 / omega_v (or it loses particles or goes
NaN). Bisection on omega_v dt between 0.5 and 6 gives the largest stable value for each case:

- ball_r50mm / ball_r1mm: a zero-gravity ball of radius 8 particle radii, no surface tension, at
  r = 5 cm (nu = 0.5) and r = 1 mm (nu = 0.01, the old fixed default, with which a 1 cm drop
  boiled: limit 56 us).
- block_friction_eq: a block resting in a tank under gravity, r = 2.5 cm, nu = friction = 0.2.
- block_friction_10x: the same with nu = 0.02 and friction 0.2 (the bound uses the friction).
- drop_on_board_r1mm: the 1 cm drop of tests/test_drop_scale.py at r = 1 mm resting on a box
  board, nu = friction = 0.01, cohesion = curvature = 4, adhesion 50, no gravity change (placed
  on the board).

    python bench/viscous_dt.py [--cases a,b] [--steps 200] [--threads 2]

Prints one line per bisection step and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def ball(r: float, nu: float) -> dict:
    rad = 8 * r
    return {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-1, -1, -1], "max": [1, 1, 1]}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": rad}],
        },
    }


def block(nu: float, friction: float, r: float = 0.025) -> dict:
    return {
        "scene": {"domain": {"min": [-0.1, -0.1, -0.1], "max": [0.4, 0.4, 0.4]}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": [{"shape": "box", "min": [0, 0, 0], "max": [0.3, 0.3, 0.15]}],
        },
        "boundary": [
            {
                "shape": "box",
                "min": [0, 0, 0],
                "max": [0.3, 0.3, 0.3],
                "inside": True,
                "friction": friction,
            }
        ],
    }


def drop_on_board(nu: float = 0.01, r: float = 0.001) -> dict:
    """The drop of tests/test_drop_scale.py: a 1 cm ball at r = 1 mm sitting on a box board."""
    return {
        "scene": {"domain": {"min": [-0.05, -0.05, -0.01], "max": [0.05, 0.05, 0.05]}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": {"cohesion": 4.0, "curvature": 4.0},
            "source": [{"shape": "sphere", "center": [0, 0, 0.0105], "radius": 0.01}],
        },
        "boundary": [
            {
                "shape": "box",
                "min": [-0.03, -0.03, -0.006],
                "max": [0.03, 0.03, 0.0],
                "adhesion": 50.0,
                "friction": nu,
            }
        ],
    }


CASES = {
    "ball_r50mm": lambda: ball(0.05, 0.5),
    "ball_r1mm": lambda: ball(0.001, 0.01),
    "block_friction_eq": lambda: block(0.2, 0.2),
    "block_friction_10x": lambda: block(0.02, 0.2),
    "drop_on_board_r1mm": drop_on_board,
}


def simulation(doc: dict, dt: float):
    import numpy as np

    from baker import scene_io
    from baker.solver import Simulation

    doc = {**doc, "time_step": {"mode": "fixed", "dt": dt}}
    sim = Simulation(scene_io.validate(doc), ROOT)
    rng = np.random.default_rng(1)
    sim.state.v = sim.state.v + rng.normal(0.0, 1e-3, sim.state.v.shape)
    return sim


def omega_v(doc: dict) -> float:
    from baker import timestep

    sim = simulation(doc, 1e-4)
    nu = max([sim.scene.fluid.viscosity] + [b.friction for b in sim.scene.boundary])
    return nu * timestep.viscous_rate(sim.mass, sim.rho0, sim.h, sim.scene.spacing)


def final_speed(doc: dict, dt: float, steps: int) -> float:
    import numpy as np

    sim = simulation(doc, dt)
    n0 = len(sim.state.x)
    for _ in range(steps):
        sim.step(sim.state.t + dt)
        v = sim.state.v
        if len(v) < n0 or not np.isfinite(v).all():
            return math.inf
    return float(np.sqrt((sim.state.v**2).sum(axis=1).max()))


def critical(name: str, steps: int) -> dict:
    doc = CASES[name]()
    omega = omega_v(doc)
    t0 = time.perf_counter()
    ref = final_speed(doc, 0.5 / omega, steps)
    lo, hi = 0.5, 6.0  # omega_v dt: stable, unstable
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        speed = final_speed(doc, mid / omega, steps)
        unstable = not speed < 3 * ref
        print(
            f"{name}: omega_v dt {mid:.3f}: speed {speed:.3g} m/s (ref {ref:.3g})",
            file=sys.stderr,
            flush=True,
        )
        if unstable:
            hi = mid
        else:
            lo = mid
    sim = simulation(doc, 1e-4)
    nu_max = max([sim.scene.fluid.viscosity] + [b.friction for b in sim.scene.boundary])
    return {
        "case": name,
        "n": len(sim.state.x),
        "h": sim.h,
        "omega_v": omega,
        "stable": lo,
        "unstable": hi,
        "dt_limit": lo / omega,
        "c": lo / omega * nu_max / sim.h**2,
        "wall": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    rows = [critical(name, args.steps) for name in args.cases.split(",")]
    print(f"\nfixed dt, {args.steps} steps from rest plus 1 mm/s noise, {args.threads} thread(s)\n")
    print(
        "| case | particles | h m | omega_v 1/s | stable at omega_v dt | unstable at "
        "| limit c = dt nu / h^2 | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['n']} | {r['h']:g} | {r['omega_v']:.4g} | {r['stable']:.2f} "
            f"| {r['unstable']:.2f} | {r['c']:.4f} | {r['wall']:.0f} |"
        )


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
