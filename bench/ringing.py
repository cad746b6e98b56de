"""The damping of a ringing drop: the l = 2 oscillation's decay rate against Lamb's.

A zero-gravity water drop (sigma 0.072 N/m, nu from --nu) released as a prolate ellipsoid rings
at Rayleigh's l = 2 frequency, omega^2 = 8 sigma / (rho0 R^3), and its amplitude decays as
exp(-t / tau) with Lamb's 1 / tau = (l - 1)(2 l + 1) nu / R^2 = 5 nu / R^2 (Lamb 1932, Hydrodynamics
section 355). This runs the drop for a few periods and fits its quadrupole moment q(t) (tests/
tension_measures.py) to c + A exp(-t / tau) cos(omega t + phi), then prints 1 / tau next to
Lamb's. Each switch tests one candidate source of extra damping (docs/method.md, "Damping of a
ringing drop"): --nu 0, a tighter --eta (solver.max_density_error), a shorter --dt-max, a
smaller --capillary safety factor.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 python bench/ringing.py --spacing-per-radius 16 --nu 1e-6
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from tension_measures import (  # noqa: E402
    fit_decay,
    lattice_ellipsoid,
    make_sim,
    moments,
    volume_radius,
)

WATER = 0.072


FORM = {"form": "monaghan"}  # fluid.viscosity_form, set by --form


def scene(r: float, nu: float, eta: float, dt_max: float, capillary: float) -> dict:
    return {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "viscosity_form": FORM["form"],
            "surface_tension": {"sigma": WATER},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.005}],
        },
        "solver": {"max_density_error": eta},
        "time_step": {"dt_max": dt_max, "capillary": capillary},
    }


def run(sim, t_end: float):
    """(t, moments, steps) of sim stepped (at most 1 ms a call) to t_end."""
    ts, qs = [0.0], [moments(sim.state.x)]
    steps = 0
    while sim.state.t < t_end - 1e-12:
        sim.step(min(t_end, sim.state.t + 0.001))
        steps += 1
        ts.append(sim.state.t)
        qs.append(moments(sim.state.x))
    return np.array(ts), np.array(qs), steps


def ring(r: float, nu: float, eta: float, dt_max: float, capillary: float, t_end: float):
    """(t, q, R, steps) of the drop of radius 5 mm at particle radius r, rung from e = 0.15."""
    sim = make_sim(scene(r, nu, eta, dt_max, capillary), lattice_ellipsoid(0.005, 2 * r, 0.15))
    t, q, steps = run(sim, t_end)
    return t, q, volume_radius(sim), steps


def ring_relaxed(r, nu, eta, dt_max, capillary, t_end, settle=0.3, nu_settle=5e-5, strain=3.0):
    """(t, q, R, steps) of the 5 mm drop settled from the lattice sphere for `settle` s at
    nu_settle (the lattice's rearrangement damped out), then set moving in the l = 2 mode's own
    flow v = strain (2x, -y, -z) (1/s) at viscosity nu: the ringing without the release's noise."""
    rest = make_sim(scene(r, nu_settle, eta, dt_max, capillary))
    while rest.state.t < settle - 1e-12:
        rest.step(min(settle, rest.state.t + 0.001))
    x = rest.state.x - rest.state.x.mean(axis=0)
    sim = make_sim(scene(r, nu, eta, dt_max, capillary), x)
    sim.state.v = x * np.array([2.0, -1.0, -1.0]) * strain
    t, q, steps = run(sim, t_end)
    return t, q, volume_radius(sim), steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spacing-per-radius", type=float, default=16.0, help="R / r")
    ap.add_argument("--nu", type=float, default=1e-6, help="fluid.viscosity (m^2/s)")
    ap.add_argument("--eta", type=float, default=0.001, help="solver.max_density_error")
    ap.add_argument("--dt-max", type=float, default=0.002, help="time_step.dt_max (s)")
    ap.add_argument("--capillary", type=float, default=1.0, help="time_step.capillary")
    ap.add_argument(
        "--release",
        choices=["ellipsoid", "relaxed"],
        default="ellipsoid",
        help="ellipsoid: the lattice ellipsoid e = 0.15 at rest; relaxed: a settled sphere set "
        "moving in the mode's flow",
    )
    ap.add_argument(
        "--strain", type=float, default=3.0, help="relaxed: the mode flow's strain rate (1/s)"
    )
    ap.add_argument("--form", choices=["monaghan", "morris"], default="monaghan")
    ap.add_argument("--save", help="write t and the moments to this .npz")
    ap.add_argument("--periods", type=float, default=3.0, help="run length in Rayleigh periods")
    a = ap.parse_args(argv)
    FORM["form"] = a.form
    r = 0.005 / a.spacing_per_radius
    R0 = 0.005
    omega_r = math.sqrt(8 * WATER / (1000.0 * R0**3))
    start = time.perf_counter()
    t, q, R, steps = (ring if a.release == "ellipsoid" else ring_relaxed)(
        r,
        a.nu,
        a.eta,
        a.dt_max,
        a.capillary,
        a.periods * 2 * math.pi / omega_r,
        **({"strain": a.strain} if a.release == "relaxed" else {}),
    )
    wall = time.perf_counter() - start
    if a.save:
        np.savez(a.save, t=t, moments=q, radius=R)
    omega_r = math.sqrt(8 * WATER / (1000.0 * R**3))
    f = fit_decay(t, q, omega_r)
    lamb = 5 * a.nu / R**2
    print(
        f"R/r {a.spacing_per_radius:g}  nu {a.nu:g}  eta {a.eta:g}  dt_max {a.dt_max:g}  "
        f"capillary {a.capillary:g}  release {a.release}  form {a.form}  steps {steps}  "
        f"mean dt {t[-1] / steps * 1e3:.3f} ms  "
        f"wall {wall:.0f} s"
    )
    print(
        f"decay {f['rate']:.3f} 1/s  Lamb {lamb:.3f} 1/s  ratio "
        f"{f['rate'] / lamb if lamb else math.inf:.2f}  period "
        f"{2 * math.pi / f['omega'] * 1e3:.1f} ms (Rayleigh {2 * math.pi / omega_r * 1e3:.1f})  "
        f"fit residual {f['residual']:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
