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

from tension_measures import lattice_ellipsoid, make_sim, volume_radius  # noqa: E402

WATER = 0.072


def scene(r: float, nu: float, eta: float, dt_max: float, capillary: float) -> dict:
    return {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
        "fluid": {
            "particle_radius": r,
            "viscosity": nu,
            "surface_tension": {"sigma": WATER},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.005}],
        },
        "solver": {"max_density_error": eta},
        "time_step": {"dt_max": dt_max, "capillary": capillary},
    }


def moments(x: np.ndarray) -> np.ndarray:
    """The traceless second moment of the particles about their centroid as its five independent
    components (m^2): xx - yy, xx + yy - 2 zz (over sqrt 3), 2 xy, 2 xz, 2 yz. Their squares sum
    to the l = 2 shape's whole amplitude, whichever way the drop's axis points."""
    c = x - x.mean(axis=0)
    m = c.T @ c / len(c)
    return np.array(
        [
            m[0, 0] - m[1, 1],
            (m[0, 0] + m[1, 1] - 2 * m[2, 2]) / math.sqrt(3),
            2 * m[0, 1],
            2 * m[0, 2],
            2 * m[1, 2],
        ]
    )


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


def fit_decay(t: np.ndarray, q: np.ndarray, omega0: float) -> dict:
    """Least squares of every moment component k to c_k + exp(-t / tau) (a_k cos omega t + b_k
    sin omega t), one decay rate 1 / tau and one omega for all (variable projection: the linear
    coefficients solved for each (rate, omega), those two searched on a grid, then refined).
    Returns the rate (1/s), omega (rad/s) and the rms residual over the initial amplitude."""
    from scipy.optimize import minimize

    def residual(rate_omega):
        rate, omega = rate_omega
        e = np.exp(-rate * t)
        basis = np.stack([np.ones_like(t), e * np.cos(omega * t), e * np.sin(omega * t)], 1)
        coef, *_ = np.linalg.lstsq(basis, q, rcond=None)
        return float(((basis @ coef - q) ** 2).sum()), coef

    rates, omegas = np.linspace(0, 20, 41), np.linspace(0.7, 1.2, 26) * omega0
    grid = [(rate, omega) for rate in rates for omega in omegas]
    start = min(grid, key=lambda p: residual(p)[0])
    best = minimize(lambda p: residual(p)[0], start, method="Nelder-Mead")
    rate, omega = best.x
    sq, coef = residual(best.x)
    amplitude = float(np.sqrt((coef[1:] ** 2).sum()))
    return {
        "rate": float(rate),
        "omega": float(abs(omega)),
        "residual": math.sqrt(sq / q.size) / amplitude,
    }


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
    ap.add_argument("--save", help="write t and the moments to this .npz")
    ap.add_argument("--periods", type=float, default=3.0, help="run length in Rayleigh periods")
    a = ap.parse_args(argv)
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
        f"capillary {a.capillary:g}  release {a.release}  steps {steps}  "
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
