"""Explicit against implicit surface tension (fluid.surface_tension.solver), in one run: steps and
CPU time per simulated second of the same scene stepped both ways, one after the other, for

- a 1.5 mm sessile water drop (12 r, r = 0.125 mm, 925 particles, Bond number 0.2, contact angle
  90) settled, then four capillary times with water's viscosity (1e-6 m^2/s; at
  tests/wetting_measures.py's viscosity the viscous bound, 67 us, would set dt either way);
- the 5 mm ringing water drop of tests/test_implicit_tension.py (16 r, zero gravity, released as a
  prolate ellipsoid), 0.17 s, and its first l = 2 period against Rayleigh's;
- examples/tap_drip as it is (r = 2.5 mm), its first 6 frames: the board's friction (0.01 m^2/s)
  sets dt through the viscous bound either way; and the same with the board's friction at the
  fluid's viscosity, where the capillary bound sets the explicit dt.

The cases run in the order given, each explicit then implicit, in this process (its CPU time,
time.process_time, so that other processes' load counts only through the caches and the steal);
the load average and the steal (/proc/stat) over each pair are printed beside it.

    NUMBA_NUM_THREADS=1 python bench/implicit_tension.py [--cases sessile,ringing,tap]

Results: bench/RESULTS.md ("Implicit surface tension").
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from common import cpu_model, cpu_times, steal_share, use_threads

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


_SETTLED: dict = {}


def _sessile(solver: str):
    """The 1.5 mm drop settled first (12 capillary times, explicit, at tests/wetting_measures.py's
    viscosity, once a run), then stepped with water's viscosity from that state."""
    import wetting_measures as wm
    from tension_measures import make_sim

    from baker.solver import FluidState, Simulation

    doc = wm.sessile_scene(90.0, 12)
    if not _SETTLED:
        sim = make_sim(doc)
        wm.settle(sim, 12 * wm.capillary_time(12))
        _SETTLED.update(sim.state.arrays(), t=sim.state.t, steps=sim.state.steps)
    doc["fluid"]["viscosity"] = 1e-6
    doc["fluid"]["surface_tension"]["solver"] = solver
    state = FluidState(**{k: v.copy() if hasattr(v, "copy") else v for k, v in _SETTLED.items()})
    from baker import scene_io

    sim = Simulation(scene_io.validate(doc), ROOT, state=state)
    tc = wm.capillary_time(12)
    times = [state.t + tc * (k + 1) for k in range(4)]
    return sim, times, lambda s: f"angle {wm.cap(s.state.x, s.scene.spacing, s.h)['angle']:.1f}"


def _ringing(solver: str):
    from tension_measures import lattice_ellipsoid, make_sim, quadrupole, volume_radius

    r = 0.005 / 16
    doc = {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
        "fluid": {
            "particle_radius": r,
            "viscosity": 1e-5,
            "surface_tension": {"sigma": 0.072, "solver": solver},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.005}],
        },
    }
    sim = make_sim(doc, lattice_ellipsoid(0.005, 2 * r, 0.15))
    sim.ring = ([0.0], [quadrupole(sim.state.x)])

    def period(s) -> str:
        from tension_measures import first_period

        rayleigh = 2 * math.pi / math.sqrt(8 * 0.072 / (1000.0 * volume_radius(s) ** 3))
        p, decay = first_period(np.array(s.ring[0]), np.array(s.ring[1]))
        return f"period / Rayleigh's {p / rayleigh:.3f}, swing ratio {decay:.2f}"

    return sim, [0.01 * (k + 1) for k in range(17)], period


def _tap(solver: str, friction: str = ""):
    from baker import scene_io
    from baker.solver import Simulation

    path = ROOT / "examples/tap_drip/scene.toml"
    overrides = [f"fluid.surface_tension.solver={solver}"] + ([friction] if friction else [])
    scene, _ = scene_io.load(path, overrides)
    sim = Simulation(scene, path.parent)
    return sim, [scene.frame_time(f) for f in range(2, 8)], lambda s: f"{len(s.state.x)} particles"


def _tap_slippery(solver: str):
    """The tap with the board's friction at the fluid's viscosity (1e-4 m^2/s, not 0.01), whose
    viscous bound then no longer sets dt."""
    return _tap(solver, "boundary[1].friction=0.0001")


CASES = {"sessile": _sessile, "ringing": _ringing, "tap": _tap, "tap-slippery": _tap_slippery}


def run(case: str, solver: str) -> dict:
    """Step the case to its times; steps, CPU and wall time, the stats' dt limits."""
    sim, times, measure = CASES[case](solver)
    from tension_measures import quadrupole

    limits: dict[str, int] = {}
    iterations, t0 = 0, sim.state.t
    cpu, wall = time.process_time(), time.perf_counter()
    for target in times:
        while sim.state.t < target * (1 - 1e-12):
            s = sim.step(target)
            limits[s.dt_limit] = limits.get(s.dt_limit, 0) + 1
            iterations += sim.tension_iterations
            if hasattr(sim, "ring"):
                sim.ring[0].append(sim.state.t)
                sim.ring[1].append(quadrupole(sim.state.x))
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    steps = sum(limits.values())
    return {
        "steps": steps,
        "t": sim.state.t - t0,
        "cpu": cpu,
        "wall": wall,
        "limits": limits,
        "cg": iterations / steps,
        "measure": measure(sim),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", default="sessile,ringing,tap,tap-slippery")
    args = parser.parse_args()
    use_threads(int(os.environ.get("NUMBA_NUM_THREADS", "1")))
    import numba

    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, ", end="")
    print(f"{numba.get_num_threads()} thread(s)")
    for case in args.cases.split(","):
        run(case, "implicit")  # compile (and warm) both paths before timing either
        run(case, "explicit")
        ticks0, load0 = cpu_times(), os.getloadavg()[0]
        out = {solver: run(case, solver) for solver in ("explicit", "implicit")}
        ticks1, load1 = cpu_times(), os.getloadavg()[0]
        steal = 100.0 * steal_share(ticks0, ticks1)
        e, i = out["explicit"], out["implicit"]
        print(f"\n{case}: load {load0:.1f}-{load1:.1f}, steal {steal:.1f} %")
        for solver, r in out.items():
            print(
                f"  {solver:8s} {r['steps']:5d} steps over {r['t']:.3f} s, "
                f"CPU {r['cpu']:.2f} s ({r['cpu'] / r['t']:.1f} s per simulated s), wall "
                f"{r['wall']:.2f} s, CG {r['cg']:.1f} / step, dt set by {r['limits']}; "
                f"{r['measure']}"
            )
        print(
            f"  steps explicit / implicit {e['steps'] / i['steps']:.2f}, CPU per simulated "
            f"second {e['cpu'] / e['t'] / (i['cpu'] / i['t']):.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
