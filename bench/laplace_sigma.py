"""The Laplace check of `fluid.surface_tension.sigma`: does a resting zero-gravity drop whose
coefficients come from sigma (baker/tension.py) hold the pressure jump 2 sigma / R?

A ball of R = 5 mm at R / r = 8-16 (257-2,109 particles) settles for 0.3 s; then, after every
step to 0.4 s, the mechanical pressure of its core (the particles within R / 2 of the centre) is
the trace of the virial stress of every pair force the baker applies (pressure, cohesion,
curvature, viscosity) plus the kinetic part (bench/surface_tension_fit.py's `laplace`, on
tests/tension_measures.py's `mechanical_pressure`), read as 2 sigma_L / R. The IISPH pressure
value p_i is shown beside it: it is the solve's Lagrange multiplier, not the stress its forces
carry on a discrete packing, and adding the cohesion virial to it (as this script did before)
mixes two measures.

Per resolution it also measures
- sigma_R, from the l = 2 oscillation's first half period (surface_tension_fit.rayleigh), and
- the torsional swing: the settled drop (nu lowered to 1e-5) is given the l = 2 torsional
  velocity field v = A (-y z, x z, 0), which neither surface tension (v . n = 0 on the sphere)
  nor pressure (div v = 0) resists. A liquid's torsional momentum sum m z (x v_y - y v_x) decays
  without changing sign; a soft solid's swings back (an unkicked twin's momentum is
  subtracted: the settled drop still creeps). The traces mix several modes, so the table gives
  the deepest swing-back and when it comes, not a period.

    python bench/laplace_sigma.py [--ratios 8,10,12,16] [--sigma 0.072] [--threads 1]
    python bench/laplace_sigma.py --radius 0.0005 --ratios 8,12,16   # fixed r, R = 4-8 mm
    python bench/laplace_sigma.py --ratios 12 --torsion-off cohesion  # where the rigidity is
    python bench/laplace_sigma.py --seeds 8   # the Laplace pressure over 8 starts, 1e-9 apart
    python bench/laplace_sigma.py --spline akinci2013   # Akinci's spline, the 2026-12-15 fit

Cohesion acts on the density spline, as sigma sets it, unless --spline akinci2013.

One thread by default: these drops are small (bench/drop_scale.py says why).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIZE = 0.005
TORSION_SPEED = 0.01  # m/s, the torsional field's largest speed (displacements ~ 0.2 mm)


def torsion(
    settled,
    r: float,
    size: float,
    cohesion: float,
    curvature: float,
    off: str = "",
    spline: str = "density",
) -> dict:
    """The torsional swing of a settled drop over 0.3 s (module doc): the least momentum over
    the kick's, when it comes, and when the momentum first changes sign. The drop still creeps a
    little, so a twin without the kick runs beside it and its momentum is subtracted."""
    from surface_tension_fit import scene_doc
    from tension_measures import make_sim

    doc = scene_doc(r, cohesion, curvature, 1e-5, size, spline)
    kicked, twin = make_sim(doc, settled.state.x), make_sim(doc, settled.state.x)
    x = kicked.state.x - kicked.state.x.mean(axis=0)
    radius = np.linalg.norm(x, axis=1).max()
    v = settled.state.v - settled.state.v.mean(axis=0)
    field = np.stack([-x[:, 1] * x[:, 2], x[:, 0] * x[:, 2], np.zeros(len(x))], axis=1)
    kicked.state.v = v + TORSION_SPEED / radius**2 * field
    twin.state.v = v.copy()
    for s in (kicked, twin):  # --torsion-off: which term the swing comes from
        if off:
            setattr(s, off, 0.0)

    def momentum(s) -> float:
        c, u = s.state.x - s.state.x.mean(axis=0), s.state.v - s.state.v.mean(axis=0)
        return float((c[:, 2] * (c[:, 0] * u[:, 1] - c[:, 1] * u[:, 0])).sum())

    ts, ls = [0.0], [momentum(kicked) - momentum(twin)]
    for frame in range(1, 301):  # 1 ms frames to 0.3 s, both drops sampled at the same times
        for s in (kicked, twin):
            while s.state.t < frame * 0.001 - 1e-12:
                s.step(frame * 0.001)
        ts.append(frame * 0.001)
        ls.append(momentum(kicked) - momentum(twin))
    t, q = np.array(ts), np.array(ls) / ls[0]
    k = int(np.argmin(q))
    crossed = np.nonzero(q < 0)[0]
    return {
        "least": float(q[k]),
        "t_least": float(t[k]),
        "t_zero": float(t[crossed[0]]) if len(crossed) else math.nan,
    }


def ensemble(args, laplace, coefficients, rho0) -> None:
    """--seeds: the Laplace pressure of `args.seeds` starts per resolution (seed 0: the plain
    lattice; the others moved by up to 1e-9 spacings), as a Markdown table."""
    print(f"\nLaplace pressure over starts, sigma = {args.sigma:g} N/m, {args.threads} thread(s)\n")
    print("| R / r | R mm | particles | sigma_L / sigma, each start | mean | sd | cpu s |")
    print("|" + "---|" * 7)
    for ratio in (int(x) for x in args.ratios.split(",")):
        size = ratio * args.radius if args.radius else SIZE
        r = size / ratio
        cohesion, curvature = coefficients(args.sigma, rho0, 4 * r, 4 * r)
        t0 = time.process_time()
        runs = [
            laplace(r, size, cohesion, curvature, 1.0, seed, args.spline)[0]
            for seed in range(args.seeds)
        ]
        ratios = np.array([w["sigma"] / args.sigma for w in runs])
        print(
            f"| {ratio} | {runs[0]['R'] * 1e3:.2f} | {runs[0]['n']} "
            f"| {', '.join(f'{x:.2f}' for x in ratios)} | {ratios.mean():.2f} "
            f"| {ratios.std(ddof=1):.2f} | {time.process_time() - t0:.0f} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ratios", default="8,10,12,16", help="R / r")
    ap.add_argument("--sigma", type=float, default=0.072, help="N/m")
    ap.add_argument(
        "--radius", type=float, help="particle radius m: then R = ratio * radius (fixed r)"
    )
    ap.add_argument(
        "--torsion-off", choices=["cohesion", "curvature"], default="", help="for the torsion"
    )
    ap.add_argument(
        "--seeds",
        type=int,
        default=0,
        help="only the Laplace pressure, of this many starts each moved by up to 1e-9 spacings",
    )
    ap.add_argument(
        "--spline",
        choices=["density", "akinci2013"],
        default="density",
        help="cohesion spline; akinci2013 takes its coefficients from the 2026-12-15 fit",
    )
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    from surface_tension_fit import RHO0, laplace, rayleigh
    from tension_measures import akinci_coefficients

    from baker.tension import coefficients

    if args.spline == "akinci2013":
        coefficients = akinci_coefficients

    if args.seeds:
        ensemble(args, laplace, coefficients, RHO0)
        return
    rows = []
    for ratio in (int(x) for x in args.ratios.split(",")):
        size = ratio * args.radius if args.radius else SIZE
        r = size / ratio
        cohesion, curvature = coefficients(args.sigma, RHO0, 4 * r, 4 * r)
        t0 = time.process_time()
        out, settled = laplace(r, size, cohesion, curvature, 1.0, 0, args.spline)
        ray = rayleigh(r, size, cohesion, curvature, 1.0, args.spline)
        tor = torsion(settled, r, size, cohesion, curvature, args.torsion_off, args.spline)
        out.update(ratio=ratio, cohesion=cohesion, curvature=curvature, sigma_r=ray["sigma"], **tor)
        out["cpu"] = time.process_time() - t0
        print(out, file=sys.stderr, flush=True)
        rows.append(out)
    print(
        "\nresting drop, "
        + (f"r = {args.radius * 1e3:g} mm" if args.radius else f"R = {SIZE * 1e3:g} mm")
        + f", sigma = {args.sigma:g} N/m, {args.threads} thread(s)"
        + (f", torsion without {args.torsion_off}" if args.torsion_off else "")
        + "\n"
    )
    print(
        "| R / r | R mm | particles | cohesion / curvature | IISPH p_i Pa | pressure forces Pa "
        "| cohesion Pa | curvature Pa | p Pa (+- sd) | 2 sigma / R Pa | sigma_L / sigma "
        "| sigma_R / sigma | sigma_L / sigma_R | torsion: first < 0 ms | least L/L0 (ms) "
        "| cpu s |"
    )
    print("|" + "---|" * 16)
    s = args.sigma
    for w in rows:
        print(
            f"| {w['ratio']} | {w['R'] * 1e3:.2f} | {w['n']} "
            f"| {w['cohesion']:.3f} / {w['curvature']:.3f} "
            f"| {w['p_iisph']:.1f} "
            f"| {w['p_pressure']:.1f} | {w['p_cohesion']:.1f} "
            f"| {w['p_curvature']:+.2f} | {w['pressure']:.1f} (+- {w['spread']:.1f}) "
            f"| {2 * s / w['R']:.1f} | {w['sigma'] / s:.2f} | {w['sigma_r'] / s:.2f} "
            f"| {w['sigma'] / w['sigma_r']:.2f} | {w['t_zero'] * 1e3:.0f} "
            f"| {w['least']:+.2f} ({w['t_least'] * 1e3:.0f}) | {w['cpu']:.0f} |"
        )
    print(
        "\nviscosity and kinetic parts below "
        f"{max(abs(w['p_viscosity']) + w['p_kinetic'] for w in rows):.2g} Pa; whole-drop virial "
        f"balance (0 at rest) within {max(w['balance'] for w in rows):.1e} of its pressure part"
    )


if __name__ == "__main__":
    # baker from the repository root; the drop's measures from tests/tension_measures.py.
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    main()
