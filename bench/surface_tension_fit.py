"""The model's surface tension in N/m, measured two ways, and the fit of baker/tension.py.

The coefficients have units that fix how sigma scales: cohesion delta (m^4/(kg s^2)) gives an
acceleration delta rho0 (m/s^2) and curvature chi (m/s^2) one of chi mu / h (normals are mu/h at
a surface); a pressure jump over a surface layer of thickness ~h at curvature 1/R is then
rho0 h^2 (.) / R. With the two in baker/tension.py's ratio (delta rho0 = 500 chi mu / h),

    sigma = A rho0 h mu chi

with one dimensionless A. Each case is a zero-gravity drop of radius R = 5 mm (rho0 = 1000) at
one particle size, cohesion on the density spline (kernels.cohesion_density_c), measured twice:

- Laplace: a ball filled on the lattice settles (nu = 5e-5 m^2/s, 0.3 s); then the mechanical
  pressure of the particles within R/2 of the centre (the trace of the virial stress of every
  pair force: tests/tension_measures.py's mechanical_pressure), after every step to 0.4 s,
  averaged, read as 2 sigma / R.
- Rayleigh: a prolate ellipsoid (semi-axes R (1 + e), R / sqrt(1 + e), e = 0.15) filled on the
  lattice oscillates (nu = 1e-5); twice the time from the release to the first minimum of its
  quadrupole moment (tests/tension_measures.py's first_period) is the period, and
  omega^2 = 8 sigma / (rho0 R^3).

A is the value whose largest error over the drops in the ratio at R / r = 10, 12, 16, in the
pressure jump and in the period, is least (fit).
R is the volume-equivalent radius (N m / rho0). CASES lists (R / r, cohesion, curvature) at R =
5 mm; the index after the last is the R = 12 r case at R = 5 cm (same coefficients, times scaled
by sqrt(10)).

    python bench/surface_tension_fit.py [--cases 0,4] [--json runs.jsonl]
    python bench/surface_tension_fit.py --fit runs.jsonl ... [--plot docs/surface_tension_fit.png]

The first form appends one JSON line per case (with the oscillation trace); the second fits and
prints the Markdown table of docs/method.md. bench/laplace_sigma.py compares Akinci's spline.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The drop's measures are tests/tension_measures.py's, which tests/test_surface_tension.py checks
# against the baker's forces; the repository root for baker.
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
from tension_measures import (  # noqa: E402
    advance,
    first_period,
    lattice_ellipsoid,
    make_sim,
    quadrupole,
    resting_core,
    volume_radius,
)

RHO0 = 1000.0
ECC = 0.15


def scene_doc(
    r: float, cohesion: float, curvature: float, nu: float, size: float, spline: str = "density"
) -> dict:
    return {
        "scene": {
            "gravity": [0, 0, 0],
            "fps": 1000.0,
            "domain": {"min": [-4 * size] * 3, "max": [4 * size] * 3},
        },
        "fluid": {
            "particle_radius": r,
            "rest_density": RHO0,
            "viscosity": nu,
            "surface_tension": {"cohesion": cohesion, "curvature": curvature, "spline": spline},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": size}],
        },
        "time_step": {"dt_max": 0.002},
    }


def laplace(
    r: float,
    size: float,
    cohesion: float,
    curvature: float,
    scale: float,
    seed: int = 0,
    spline: str = "density",
):
    """sigma from the resting drop's pressure jump (times and viscosity scaled with the drop):
    settle 0.3, then the core's (within R / 2) mechanical_pressure after every step to 0.4,
    averaged, read as 2 sigma / R. seed > 0 moves every particle of the start by up to 1e-9
    spacings (a round-off-sized change: the settled packing depends on it). Returns the numbers
    and the settled simulation."""
    sim = make_sim(scene_doc(r, cohesion, curvature, 5e-5 * scale**3, size, spline))
    if seed:
        shake = np.random.default_rng(seed).uniform(-1.0, 1.0, sim.state.x.shape)
        sim.state.x = sim.state.x + 1e-9 * 2 * r * shake
    radius = volume_radius(sim)
    samples, steps = resting_core(sim, scale)
    # p_<term>: each term's part of the core pressure (Pa), p_total their sum, p_iisph the
    # IISPH pressure values for comparison; balance: the largest whole-drop virial imbalance.
    out = {f"p_{k}": float(np.mean([w[k] for w in samples])) for k in samples[0]}
    del out["p_balance"]
    total = out["p_total"]
    out.update(
        n=len(sim.state.x),
        R=radius,
        pressure=total,
        spread=float(np.std([w["total"] for w in samples])),
        balance=float(max(abs(w["balance"]) for w in samples)),
        sigma=total * radius / 2,
        steps=steps,
    )
    return out, sim


def rayleigh(
    r: float, size: float, cohesion: float, curvature: float, scale: float, spline: str = "density"
) -> dict:
    """sigma from the first half l = 2 oscillation of a drop released as a prolate ellipsoid
    filled on the lattice (first_period)."""
    doc = scene_doc(r, cohesion, curvature, 1e-5 * scale**3, size, spline)
    sim = make_sim(doc, lattice_ellipsoid(size, 2 * r, ECC))
    radius = volume_radius(sim)
    ts, qs = [0.0], [quadrupole(sim.state.x)]

    def record(s):
        ts.append(s.state.t)
        qs.append(quadrupole(s.state.x))

    steps = advance(sim, 0.17 * scale, record)
    t, q = np.array(ts), np.array(qs)
    period, decay = first_period(t, q)
    omega = 2 * math.pi / period
    return {
        "n": len(sim.state.x),
        "R": radius,
        "period": period,
        "omega": omega,
        "decay": decay,
        "sigma": omega**2 * RHO0 * radius**3 / 8,
        "steps": steps,
        "t": t.tolist(),
        "q": q.tolist(),
    }


# (R / r, cohesion, curvature) at R = 5 mm, on the density spline; coefficients are given for
# R / r = 8 and scaled by (ratio / 8)^2 (sigma ~ h^2 at fixed coefficients), so every drop of one
# pair has about the same sigma. 1 / 2 is baker/tension.py's RATIO (delta rho0 = 500 chi mu / h);
# the others show what the ratio does.
CASES = [
    (10, 1.0, 2.0),
    (12, 1.0, 2.0),
    (16, 1.0, 2.0),
    (10, 0.835, 1.67),  # water's 0.072 N/m at 5 mm by a first estimate of A (6.9; 6.61 fitted)
    (12, 0.835, 1.67),
    (16, 0.835, 1.67),
    (8, 1.0, 2.0),
    (10, 0.5, 2.0),
    (12, 0.5, 2.0),
    (16, 0.5, 2.0),
    (12, 0.25, 2.0),
    (12, 2.0, 2.0),
    (12, 4.0, 4.0),
    (12, 0.5, 1.0),
    (12, 0.5, 4.0),
]
FIT_RATIOS = (10, 12, 16)  # R / r of the drops the fit uses; 8 r is too coarse for either measure


def in_ratio(w: dict) -> bool:
    """The row's coefficients are in tension.RATIO (mu = h: delta rho0 = RATIO chi)."""
    from baker.tension import RATIO

    return math.isclose(w["cohesion"] * RHO0, RATIO * w["curvature"], rel_tol=1e-9)


def fit(rows: list[dict]) -> tuple[float, list[dict]]:
    """sigma / (rho0 h mu chi) (mu = h) over the R = 5 mm rows in tension.RATIO at FIT_RATIOS:
    the value whose largest error over both measures, in the quantities they are read from, is
    least: the pressure jump sigma_L / sigma - 1 and the period sqrt(sigma / sigma_R) - 1.
    Returns it and every row with its fitted sigma."""
    use = [w for w in rows if in_ratio(w) and w["R_over_r"] in FIT_RATIOS and w["size"] == 0.005]
    per = [(RHO0 * w["h"] ** 2 * w["curvature"], w) for w in use]

    def worst(a: float) -> float:
        return max(
            max(
                abs(w["laplace"]["sigma"] / (a * u) - 1),
                abs(math.sqrt(a * u / w["rayleigh"]["sigma"]) - 1),
            )
            for u, w in per
        )

    grid = np.linspace(1.0, 20.0, 19001)
    a = float(grid[np.argmin([worst(g) for g in grid])])
    return a, [{**w, "fitted": a * RHO0 * w["h"] ** 2 * w["curvature"]} for w in rows]


def plot(table: list[dict], a: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110)
    for w in table:
        if not in_ratio(w):
            continue
        x = w["R_over_r"]
        dx = 0.0 if w["size"] == 0.005 else 0.15  # the 5 cm drops beside the 5 mm ones
        for m, color, marker in (("laplace", "tab:blue", "o"), ("rayleigh", "tab:red", "s")):
            y = w[m]["sigma"] / w["fitted"]
            ax.scatter(x + dx, y, color=color, marker=marker, s=30, zorder=3)
    ax.scatter([], [], color="tab:blue", marker="o", label="Laplace: core pressure R / 2")
    ax.scatter([], [], color="tab:red", marker="s", label="Rayleigh: l = 2 period")
    ax.axhspan(0.85, 1.15, color="0.9", zorder=0)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("R / r")
    ax.set_ylabel("measured / fitted sigma")
    ax.set_title(f"sigma = {a:.3g} rho0 h mu chi (delta rho0 = 500 chi mu / h)", fontsize=9)
    ax.legend(fontsize=8)
    for w in table:
        if in_ratio(w) and w["R_over_r"] in FIT_RATIOS and w["size"] == 0.005:
            t, q = np.array(w["trace"]["t"]), np.array(w["trace"]["q"])
            bx.plot(t * 1e3, q / q[0], label=f"R = {w['R_over_r']} r, chi = {w['curvature']:g}")
    bx.set_xlabel("t (ms)")
    bx.set_ylabel("quadrupole moment / initial")
    bx.set_title("l = 2 oscillation of the R = 5 mm drops", fontsize=9)
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", help="indices into CASES, e.g. 0,5 (default: all, and the 5 cm one)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, help="append every case's numbers here (JSON lines)")
    ap.add_argument("--fit", type=Path, nargs="+", help="fit and tabulate these JSON-lines files")
    ap.add_argument("--plot", type=Path, help="with --fit: write the fit plot (PNG) here")
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    if args.fit:
        report(
            [json.loads(line) for f in args.fit for line in f.read_text().splitlines()], args.plot
        )
        return
    picked = [int(i) for i in args.cases.split(",")] if args.cases else range(len(CASES) + 1)
    for k in picked:
        # The last case: the 12 r one 10x larger, same coefficients (accelerations), so the
        # same drop in units of R and sqrt(R / (delta rho0)); times scale by sqrt(10).
        ratio, coh, curv = CASES[k] if k < len(CASES) else CASES[1]
        size, scale = (0.05, math.sqrt(10)) if k == len(CASES) else (0.005, 1.0)
        coh, curv = coh * (ratio / 8) ** 2, curv * (ratio / 8) ** 2
        r = size / ratio
        h = 4 * r
        t0 = time.perf_counter()
        lap = laplace(r, size, coh, curv, scale)[0]
        ray = rayleigh(r, size, coh, curv, scale)
        row = {
            "case": k,
            "R_over_r": ratio,
            "size": size,
            "r": r,
            "h": h,
            "cohesion": coh,
            "curvature": curv,
            "laplace": lap,
            "rayleigh": {k2: v for k2, v in ray.items() if k2 not in ("t", "q")},
            "trace": {"t": ray["t"], "q": ray["q"]},
            "wall": time.perf_counter() - t0,
        }
        brief = {k2: v for k2, v in row.items() if k2 != "trace"}
        print(json.dumps(brief), flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")


def report(rows: list[dict], png: Path | None) -> None:
    """The fit, a Markdown table of every case and (optionally) the plot."""
    latest = {}
    for w in rows:  # a case measured twice: the later run counts
        latest[(w["R_over_r"], w["cohesion"], w["curvature"], w["size"])] = w
    rows = sorted(latest.values(), key=lambda w: (w["size"], w["R_over_r"], w["cohesion"]))
    a, table = fit(rows)
    print(f"sigma / (rho0 h mu chi) = {a:.4g} (fitted on R / r = {FIT_RATIOS}, in RATIO)\n")
    print(
        "| R / r | particles | R m | cohesion | curvature | sigma_L N/m | sigma_R N/m "
        "| sigma_L / sigma_R | period ms | swing ratio | fitted N/m | L / fitted | R / fitted |"
    )
    print("|" + "---|" * 13)
    for w in table:
        lap, ray = w["laplace"], w["rayleigh"]
        print(
            f"| {w['R_over_r']} | {ray['n']} | {w['size']:g} | {w['cohesion']:g} | "
            f"{w['curvature']:g} | {lap['sigma']:.4f} | {ray['sigma']:.4f} | "
            f"{lap['sigma'] / ray['sigma']:.2f} | {ray['period'] * 1e3:.1f} | {ray['decay']:.2f} | "
            + (
                f"{w['fitted']:.4f} | {lap['sigma'] / w['fitted']:.2f} | "
                f"{ray['sigma'] / w['fitted']:.2f} |"
                if in_ratio(w)
                else "- | - | - |"
            )
        )
    if png:
        plot(table, a, png)


if __name__ == "__main__":
    main()
