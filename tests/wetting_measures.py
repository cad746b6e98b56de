"""Sessile drops and what they show: the scene, the settling run and the cap's measures, shared by
tests/test_wetting.py and bench/wetting.py.

A ball of `radius` particle radii r is set one spacing above a box board whose top face is z = 0,
with water's surface tension and a viscosity that damps its l = 2 mode within about a capillary
time sqrt(rho R^3 / sigma); gravity is scaled so that the Bond number rho g R^2 / sigma is `bond`
(below 0.5 the cap stays spherical within a degree). Fluid particle centres sit half a spacing
inside the liquid's surface, and the first layer on the board one spacing above the boundary
particles, so the liquid fills z >= s / 2 (s the spacing) and its surface lies s / 2 beyond the
outer particles' centres: the cap's measures correct for both.
"""

from __future__ import annotations

import math

import numpy as np

SIGMA = 0.072  # N/m, water
RHO0 = 1000.0
R_PARTICLE = 0.000125  # m: a 10 r drop is 2.5 mm across


def sessile_scene(theta: float, radius: float, bond: float = 0.2, **board) -> dict:
    """The scene of a drop of `radius` particle radii on a board of contact angle theta
    (degrees; None leaves it unset); `board` adds keys to the board."""
    r = R_PARTICLE
    s, big_r = 2 * r, radius * r
    gravity = bond * SIGMA / (RHO0 * big_r * big_r)
    capillary_time = math.sqrt(RHO0 * big_r**3 / SIGMA)
    half = 6 * big_r
    wall = {"shape": "box", "name": "board", "min": [-half, -half, -4 * s], "max": [half, half, 0]}
    if theta is not None:
        wall["contact_angle"] = theta
    wall.update(board)
    return {
        "scene": {
            "name": "sessile",
            "fps": 100.0,
            "frames": [1, 2],
            "gravity": [0.0, 0.0, -gravity],
            "domain": {"min": [-half, -half, -8 * s], "max": [half, half, 4 * big_r]},
        },
        "fluid": {
            "particle_radius": r,
            "viscosity": big_r * big_r / (5 * capillary_time),
            "surface_tension": {"sigma": SIGMA},
            "source": [{"shape": "sphere", "center": [0.0, 0.0, big_r + s], "radius": big_r}],
        },
        "boundary": [wall],
    }


def capillary_time(radius: float) -> float:
    big_r = radius * R_PARTICLE
    return math.sqrt(RHO0 * big_r**3 / SIGMA)


def one_sidedness(x: np.ndarray, h: float) -> np.ndarray:
    """|mean of the unit vectors to each particle's neighbours within h|: near 0 inside the
    liquid, about 0.5 on its surface, whatever the packing's density."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[j] - x[i]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    n = len(x)
    total = np.zeros((n, 3))
    for c in range(3):
        total[:, c] = np.bincount(i, u[:, c], n) - np.bincount(j, u[:, c], n)
    count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    return np.linalg.norm(total, axis=1) / np.maximum(count, 1)


def cap(x: np.ndarray, spacing: float, h: float) -> dict:
    """The drop's spherical cap over the liquid's floor (half a spacing below the first layer's
    centres): its angle (degrees), base radius and centre height over the floor (m).

    A cap more than 4 spacings tall is the least-squares sphere through its outer particles
    (one-sidedness above 0.25) above the first two layers, grown by s / 2 to the surface and cut
    by the floor: the first layers follow the wall, not the cap. A lower one has too few of
    those, and is the cap of the drop's height H (its top particle + s / 2) and volume V
    (N s^3): V = pi H (3 a^2 + H^2) / 6, theta = 2 atan(H / a)."""
    first = x[:, 2] < x[:, 2].min() + 0.5 * spacing
    floor = float(np.median(x[first, 2])) - 0.5 * spacing
    height = float(x[:, 2].max()) + 0.5 * spacing - floor
    if height <= 4 * spacing:
        volume = len(x) * spacing**3
        base = math.sqrt(max((6 * volume / (math.pi * height) - height * height) / 3, 0.0))
        angle = math.degrees(2 * math.atan2(height, base))
        return {"angle": angle, "base": base, "height": height, "floor": floor}
    outer = (one_sidedness(x, h) > 0.25) & (x[:, 2] > floor + 2.5 * spacing)
    p = x[outer]
    # |p - c|^2 = R^2  <=>  2 p . c + (R^2 - |c|^2) = |p|^2: linear in (c, R^2 - |c|^2).
    a = np.c_[2 * p, np.ones(len(p))]
    sol, *_ = np.linalg.lstsq(a, (p * p).sum(1), rcond=None)
    centre = sol[:3]
    radius = math.sqrt(sol[3] + centre @ centre) + 0.5 * spacing
    above = centre[2] - floor
    cos_theta = max(-1.0, min(1.0, -above / radius))
    base = math.sqrt(max(radius * radius - above * above, 0.0))
    angle = math.degrees(math.acos(cos_theta))
    return {"angle": angle, "base": base, "height": height, "floor": floor}


def cap_base_radius(volume: float, theta: float) -> float:
    """The base radius of a spherical cap of `volume` and contact angle theta (degrees):
    V = pi R^3 (2 - 3 cos theta + cos^3 theta) / 3, a = R sin theta."""
    c = math.cos(math.radians(theta))
    big_r = (3 * volume / (math.pi * (2 - 3 * c + c**3))) ** (1 / 3)
    return big_r * math.sin(math.radians(theta))


def settle_measuring(sim, radius: float, units: int) -> tuple[list[float], list[float]]:
    """Settle a drop of `radius` particle radii for `units` capillary times, measuring its cap
    after each: (angles in degrees, base radii in m)."""
    tc = capillary_time(radius)
    angles, bases = [], []
    for _ in range(units):
        settle(sim, tc)
        c = cap(sim.state.x, sim.scene.spacing, sim.h)
        angles.append(c["angle"])
        bases.append(c["base"])
    return angles, bases


def settle(sim, seconds: float) -> None:
    t_end = sim.state.t + seconds
    while sim.state.t < t_end * (1 - 1e-12):
        sim.step(t_end)


def tilt(sim, degrees: float) -> None:
    """Tilt the board by turning gravity: the same magnitude, sin(alpha) of it along +x."""
    g = float(np.linalg.norm(sim.gravity))
    a = math.radians(degrees)
    sim.gravity = np.array([g * math.sin(a), 0.0, -g * math.cos(a)])


def furmidge_angle(sim, base: float, theta: float, hysteresis: float) -> float:
    """Degrees: the tilt alpha_c at which m g sin(alpha_c) = w sigma (cos theta_R - cos theta_A),
    w = 2 a the drop's width (Furmidge 1962), for the drop in `sim` of base radius a."""
    half = math.radians(0.5 * hysteresis)
    t = math.radians(theta)
    hold = 2 * base * SIGMA * (math.cos(t - half) - math.cos(t + half))
    weight = len(sim.state.x) * sim.mass * float(np.linalg.norm(sim.gravity))
    return math.degrees(math.asin(min(1.0, hold / weight)))


TILT_HYSTERESIS = 20.0  # degrees: the hysteresis whose Furmidge angle the tilted drop is set to


def tilted_drift(fraction: float, hysteresis: float, settle_units=6, run_units=6) -> list[float]:
    """Spacings the centre of a tilted drop has moved down the slope after each capillary time:
    a 10 r drop at 90 degrees on a no-slip board (friction = the viscosity) of that hysteresis
    at Bond number 1 settles for `settle_units` capillary times, is tilted to `fraction` of
    Furmidge's angle for TILT_HYSTERESIS (its own mass and base width) and runs `run_units`."""
    from pathlib import Path

    from baker import scene_io
    from baker.solver import Simulation

    keys = {"contact_angle_hysteresis": hysteresis} if hysteresis else {}
    doc = sessile_scene(90, 10, bond=1.0, **keys)
    doc["boundary"][0]["friction"] = doc["fluid"]["viscosity"]
    sim = Simulation(scene_io.validate(doc), Path(__file__).resolve().parents[1])
    tc, s = capillary_time(10), sim.scene.spacing
    settle(sim, settle_units * tc)
    base = cap(sim.state.x, s, sim.h)["base"]
    tilt(sim, fraction * furmidge_angle(sim, base, 90, TILT_HYSTERESIS))
    start = sim.state.x[:, 0].mean()
    drift = []
    for _ in range(run_units):
        settle(sim, tc)
        drift.append(float(sim.state.x[:, 0].mean() - start) / s)
    return drift
