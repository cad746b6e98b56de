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
  pair force, mechanical_pressure), after every step to 0.4 s, averaged, read as 2 sigma / R.
- Rayleigh: a prolate ellipsoid (semi-axes R (1 + e), R / sqrt(1 + e), e = 0.15) filled on the
  lattice oscillates (nu = 1e-5); twice the time from the release to the first minimum of its
  quadrupole moment is the period, and omega^2 = 8 sigma / (rho0 R^3).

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


def lattice_ellipsoid(radius: float, spacing: float, ecc: float) -> np.ndarray:
    """Lattice nodes (spacing) inside the prolate ellipsoid of volume-radius `radius` along x."""
    a, b = radius * (1 + ecc), radius / math.sqrt(1 + ecc)
    n = int(math.ceil(a / spacing)) + 1
    k = np.arange(-n, n + 1) * spacing
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    inside = (g[:, 0] / a) ** 2 + (g[:, 1] ** 2 + g[:, 2] ** 2) / b**2 <= 1.0
    return g[inside]


def make_sim(doc: dict, x: np.ndarray | None = None):
    from baker import scene_io
    from baker.solver import FluidState, Simulation

    scene = scene_io.validate(doc)
    state = None
    if x is not None:
        n = len(x)
        state = FluidState(
            x=x.astype(float),
            v=np.zeros((n, 3)),
            p=np.zeros(n),
            a_p=np.zeros((n, 3)),
            ids=np.arange(n, dtype=np.uint32),
        )
    return Simulation(scene, ROOT, state=state)


def volume_radius(sim) -> float:
    return (3 * len(sim.state.x) * sim.mass / sim.rho0 / (4 * math.pi)) ** (1 / 3)


def quadrupole(x: np.ndarray) -> float:
    c = x - x.mean(axis=0)
    return float((c[:, 0] ** 2).mean() - 0.5 * (c[:, 1] ** 2 + c[:, 2] ** 2).mean())


def pair_forces(sim) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Every fluid pair within h once (i < j): (i, j, x_ij = x_i - x_j, {term: force on i from j}),
    the force on j being minus it. The terms are those of passes.py, in NumPy, from the state as
    it is (its positions, velocities and last pressures): the IISPH pressure force
    -m^2 (p_i / rho_i^2 + p_j / rho_j^2) grad W_ij, cohesion -m delta K_ij m C(r) x_ij / r
    (C the scene's cohesion spline), curvature -m chi K_ij (n_i - n_j) and viscosity;
    tests/test_surface_tension.py checks that their sums are the baker's accelerations. Fluid
    alone: no boundary in the scene."""
    from scipy.spatial import cKDTree

    from baker.reference import COHESION_SPLINES, cubic_grad_np, cubic_w_np

    if sim.boundary.count:
        raise ValueError("pair_forces: fluid pairs only, the scene has a boundary")
    x, v, p, h, m = sim.state.x, sim.state.v, sim.state.p, sim.h, sim.mass
    n = len(x)
    pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    xij = x[i] - x[j]
    r = np.linalg.norm(xij, axis=1)
    w = m * cubic_w_np(r, h)
    rho = m * cubic_w_np(0.0, h) + np.bincount(i, w, n) + np.bincount(j, w, n)
    grad = cubic_grad_np(xij, h)  # grad_i W(x_ij); grad_j W(x_ji) is minus it
    normals = np.stack(
        [
            sim.mu * (np.bincount(i, m / rho[j] * g, n) - np.bincount(j, m / rho[i] * g, n))
            for g in grad.T
        ],
        axis=1,
    )
    k_ij = 2 * sim.rho0 / (rho[i] + rho[j])
    nu = sim.scene.fluid.viscosity
    cohesion_c_np = COHESION_SPLINES[sim.cohesion_spline][0]
    vdotx = ((v[i] - v[j]) * xij).sum(axis=1)
    volume = 2 * m / (rho[i] + rho[j])
    forces = {
        "pressure": -(m * m * (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2))[:, None] * grad,
        "cohesion": -(m * sim.cohesion * k_ij * m * cohesion_c_np(r, h) / r)[:, None] * xij,
        "curvature": -(m * sim.curvature * k_ij)[:, None] * (normals[i] - normals[j]),
        "viscosity": (m * 10 * nu * volume * vdotx / (r * r + 0.01 * h * h))[:, None] * grad,
    }
    return i, j, xij, forces


def mechanical_pressure(sim, within: float) -> dict[str, float]:
    """The pressure (Pa) of the particles within `within` of the centroid, as the trace of the
    Irving-Kirkwood (virial) stress: (1 / 3 V) (sum_i m |v_i - v_mean|^2 + sum over the pairs
    with i or j in the core, half each, of x_ij . F_ij), V the core's volume sum_i m / rho_i.
    One entry per force term of pair_forces, "kinetic", their sum "total", "iisph" (the mean
    IISPH pressure value p_i of the core, for comparison: a Lagrange multiplier, not a stress)
    and "balance": the whole drop's virial over its pressure-force part, zero at rest (the
    virial theorem without external forces)."""
    from baker.reference import cubic_w_np

    x, v, m, h = sim.state.x, sim.state.v, sim.mass, sim.h
    n = len(x)
    i, j, xij, forces = pair_forces(sim)
    core = np.linalg.norm(x - x.mean(axis=0), axis=1) < within
    r = np.linalg.norm(xij, axis=1)
    rho = m * cubic_w_np(0.0, h) + np.bincount(i, m * cubic_w_np(r, h), n)
    rho += np.bincount(j, m * cubic_w_np(r, h), n)
    three_v = 3 * (m / rho[core]).sum()
    out = {}
    whole = 0.0
    for name, f in forces.items():
        w = (xij * f).sum(axis=1)
        per = 0.5 * (np.bincount(i, w, n) + np.bincount(j, w, n))
        out[name] = float(per[core].sum() / three_v)
        whole += w.sum()
        if name == "pressure":
            scale = abs(w.sum())
    u = v - v.mean(axis=0)
    out["kinetic"] = float(m * (u[core] ** 2).sum() / three_v)
    whole += m * (u**2).sum()
    out["total"] = sum(out.values())
    out["iisph"] = float(sim.state.p[core].mean())
    out["balance"] = float(whole / scale) if scale > 0 else 0.0
    return out


def advance(sim, t_end: float, on_step=None) -> int:
    steps = 0
    while sim.state.t < t_end - 1e-12:
        sim.step(min(t_end, sim.state.t + 0.001))
        steps += 1
        if on_step:
            on_step(sim)
    return steps


def resting_core(sim, scale: float = 1.0) -> tuple[list[dict], int]:
    """A drop released at rest settles 0.3 scale (s); then its core's (within R / 2)
    mechanical_pressure after every step to 0.4 scale. Returns the samples and the steps."""
    radius = volume_radius(sim)
    steps = advance(sim, 0.3 * scale)
    samples: list[dict] = []
    steps += advance(
        sim, 0.4 * scale, lambda s: samples.append(mechanical_pressure(s, 0.5 * radius))
    )
    return samples, steps


def akinci_coefficients(sigma: float, rho0: float, h: float, mu: float) -> tuple[float, float]:
    """Equal cohesion and curvature on Akinci's spline (delta rho0 = 1000 chi mu / h) of
    oscillation sigma by the 2026-12-15 fit, sigma = rho0 h^2 (0.00487 delta rho0 + 7.08 chi mu
    / h), fitted on R = 8 r drops (docs/method.md): the comparison with the density spline."""
    chi = sigma / (rho0 * h * h * (1000.0 * 0.00487 + 7.08))
    return 1000.0 * chi * mu / (h * rho0), chi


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


def first_period(t: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(period, amplitude ratio) of an oscillation released at its maximum q[0]: twice the time
    to the first local minimum of q (the vertex of a parabola through the three samples around
    it), and the ratio of the rise from that minimum to the next maximum over the fall from q[0]
    to it (< 1: the oscillation decays). Half a cycle from the release is the cleanest feature of
    these drops; later cycles mix in the slow creep of the packing. NaN if there is no cycle."""

    def first_turn(start: int, sign: float) -> int | None:
        """The first sample from `start` on where q turns (a minimum: sign 1, maximum: -1)."""
        d = sign * np.diff(q[start:])
        rising = np.nonzero(d > 0)[0]
        return None if len(rising) == 0 else start + int(rising[0])

    def vertex(k: int) -> tuple[float, float]:
        a, b, c = np.polyfit(t[k - 1 : k + 2], q[k - 1 : k + 2], 2)
        tv = -b / (2 * a)
        return float(tv), float(np.polyval((a, b, c), tv))

    k_min = first_turn(0, 1.0)
    if k_min is None or k_min < 1 or k_min >= len(q) - 1:
        return math.nan, math.nan
    t_min, q_min = vertex(k_min)
    k_max = first_turn(k_min, -1.0)
    if k_max is None or k_max >= len(q) - 1:
        return 2 * t_min, math.nan
    _, q_max = vertex(k_max)
    return 2 * t_min, (q_max - q_min) / (q[0] - q_min)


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
    sys.path.insert(0, str(ROOT))
    main()
