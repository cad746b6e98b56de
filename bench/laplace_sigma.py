"""The Laplace check of `fluid.surface_tension.sigma`: does a resting zero-gravity drop whose
coefficients come from sigma (baker/tension.py) hold the pressure jump 2 sigma / R?

A ball of R = 5 mm at R / r = 8-16 (257-2,109 particles) settles for 0.3 s and the mechanical
pressure of its core (IISPH pressure plus the cohesion pairs' virial, averaged over 0.3-0.4 s;
bench/surface_tension_fit.py's `laplace`, whose doc says how) is read as 2 sigma_L / R. The
table compares sigma_L with the sigma that set the coefficients.

    python bench/laplace_sigma.py [--ratios 8,10,12,16] [--sigma 0.072] [--threads 1]

One thread by default: these drops are small (bench/drop_scale.py says why).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZE = 0.005


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ratios", default="8,10,12,16", help="R / r")
    ap.add_argument("--sigma", type=float, default=0.072, help="N/m")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    from surface_tension_fit import RHO0, laplace

    from baker.tension import coefficients

    rows = []
    for ratio in (int(x) for x in args.ratios.split(",")):
        r = SIZE / ratio
        cohesion, curvature = coefficients(args.sigma, RHO0, 4 * r, 4 * r)
        t0 = time.perf_counter()
        out, _ = laplace(r, SIZE, cohesion, curvature, 1.0)
        out.update(ratio=ratio, cohesion=cohesion, wall=time.perf_counter() - t0)
        print(out, file=sys.stderr, flush=True)
        rows.append(out)
    print(
        f"\nresting drop, R = {SIZE * 1e3:g} mm, sigma = {args.sigma:g} N/m, "
        f"{args.threads} thread(s)\n"
    )
    print(
        "| R / r | particles | cohesion = curvature | IISPH p Pa | virial Pa | p Pa "
        "| 2 sigma / R Pa | sigma_L N/m | sigma_L / sigma | steps | wall s |"
    )
    print("|" + "---|" * 11)
    for w in rows:
        print(
            f"| {w['ratio']} | {w['n']} | {w['cohesion']:.3f} | {w['p_solver']:.1f} "
            f"| {w['p_virial']:.1f} | {w['pressure']:.1f} | {2 * args.sigma / w['R']:.1f} "
            f"| {w['sigma']:.4f} | {w['sigma'] / args.sigma:.2f} | {w['steps']} | {w['wall']:.0f} |"
        )


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    main()
