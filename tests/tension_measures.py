"""Measures of a drop's surface tension, shared by tests/test_surface_tension.py and the bench
(bench/surface_tension_fit.py, bench/laplace_sigma.py): a drop's mechanical pressure from the
virial of the baker's pair forces (Laplace: 2 sigma / R), and the period of its l = 2 shape
oscillation (Rayleigh: omega^2 = 8 sigma / (rho0 R^3)), and its decay (Lamb: 5 nu / R^2;
bench/ringing.py): the viscosity's share on the mode's own flow, and the envelope's fit.

The pair forces are restated in NumPy from passes.py; tests/test_surface_tension.py checks that
they sum to the baker's accelerations, so what these measure is what the baker applies.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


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
        state = FluidState.start(x.astype(float), np.zeros((len(x), 3)), emitters=0)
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
    vij = v[i] - v[j]
    vdotx = (vij * xij).sum(axis=1)
    volume = 2 * m / (rho[i] + rho[j])
    if sim.scene.fluid.viscosity_form == "morris":
        xdotg = (xij * grad).sum(axis=1)
        viscous = (m * 2 * nu * volume * xdotg / (r * r + 0.01 * h * h))[:, None] * vij
    else:
        viscous = (m * 10 * nu * volume * vdotx / (r * r + 0.01 * h * h))[:, None] * grad
    forces = {
        "pressure": -(m * m * (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2))[:, None] * grad,
        "cohesion": -(m * sim.cohesion * k_ij * m * cohesion_c_np(r, h) / r)[:, None] * xij,
        "curvature": -(m * sim.curvature * k_ij)[:, None] * (normals[i] - normals[j]),
        "viscosity": viscous,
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


def mode_flow(x: np.ndarray, strain: float = 1.0) -> np.ndarray:
    """The l = 2 mode's own flow about the centroid, v = strain (2x, -y, -z) (1/s): the gradient of
    the potential strain (x^2 - (y^2 + z^2) / 2), irrotational and divergence-free (Lamb 1932,
    section 355: a drop's l = 2 oscillation is this flow to first order in the amplitude)."""
    return (x - x.mean(axis=0)) * np.array([2.0, -1.0, -1.0]) * strain


def viscous_decay_rate(sim) -> float:
    """The amplitude decay rate (1/s) that the baker's viscosity gives the l = 2 mode on the
    drop's particles as they are: with v = mode_flow, the viscous power P = sum_i v_i . F_i of
    pair_forces' viscosity term over 4 times the kinetic energy (the mode's energy is kinetic at
    its peak and averages half of it over a cycle, the amplitude decaying at half the energy's
    rate). For the continuum this is Lamb's 5 nu / R^2: P = 2 mu integral of e:e = 12 mu s^2 V
    and KE = 0.6 rho s^2 R^2 V for strain s."""
    saved = sim.state.v
    sim.state.v = mode_flow(sim.state.x)
    try:
        i, j, _, forces = pair_forces(sim)
    finally:
        v, sim.state.v = sim.state.v, saved
    n = len(v)
    f = forces["viscosity"]
    total = np.stack([np.bincount(i, c, n) - np.bincount(j, c, n) for c in f.T], 1)
    power = float((v * total).sum())
    return -power / (4 * 0.5 * sim.mass * float((v * v).sum()))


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
