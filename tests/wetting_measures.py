"""Sessile drops and what they show: the scene, the settling run and the cap's measures, shared by
tests/test_wetting.py and bench/wetting.py.

A ball of `radius` particle radii r is set one spacing above a box board whose top face is z = 0,
with water's surface tension and a viscosity that damps its l = 2 mode within about a capillary
time sqrt(rho R^3 / sigma); gravity is scaled so that the Bond number rho g R^2 / sigma is `bond`
(at 0.2 the cap's sphere fit reads an exact 60-degree drop as 56.3 degrees: cap_reading). Fluid
particle centres sit half a spacing inside the liquid's surface, and the first layer on the board
one spacing above the boundary particles, so the liquid fills z >= s / 2 (s the spacing) and its
surface lies s / 2 beyond the outer particles' centres: the cap's measures correct for both.
"""

from __future__ import annotations

import functools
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


def young_laplace_drop(theta: float, bond: float, hanging: bool = False) -> tuple:
    """The exact axisymmetric drop of contact angle theta (degrees) and Bond number rho g R^2 /
    sigma (R its volume-equivalent radius) on a floor, or under a ceiling (`hanging`), in
    capillary lengths: (x, height over the wall) along its profile from the apex to the wall.
    x' = cos phi, z' = sin phi, phi' = 2 / b +- z - sin(phi) / x from the apex (z towards the
    wall, the pressure growing that way on a floor and falling under a ceiling), cut where phi
    reaches theta; the apex's radius b is found for the volume."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    t, sign = math.radians(theta), -1.0 if hanging else 1.0
    rv = math.sqrt(bond)

    def profile(b: float):
        def rhs(_s, y):
            turn = math.sin(y[2]) / y[0] if y[0] > 1e-9 else 1.0 / b
            bend = 2.0 / b + sign * y[1] - turn
            return [math.cos(y[2]), math.sin(y[2]), bend, math.pi * y[0] ** 2 * math.sin(y[2])]

        def wall(_s, y):
            return y[2] - t

        wall.terminal, wall.direction = True, 1
        x0 = 1e-6 * b
        start = [x0, 0.5 * x0 * x0 / b, x0 / b, 0.0]
        return solve_ivp(
            rhs, [0, 40], start, events=wall, rtol=1e-10, atol=1e-12, dense_output=True
        )

    def excess(b: float) -> float:  # volume short of the drop's; a profile never cut reads large
        hit = profile(b).y_events[0]
        return (hit[0][3] if len(hit) else 1e3) - 4.0 / 3.0 * math.pi * rv**3

    sol = profile(brentq(excess, 0.5 * rv, 8.0 * rv, xtol=1e-12 * rv))
    x, z = sol.sol(np.linspace(0.0, sol.t_events[0][0], 400))[:2]  # evenly along the profile
    return x, z[-1] - z


def cap_reading(theta: float, bond: float, radius: float, hanging: bool = False) -> float:
    """Degrees: what `cap`'s sphere fit reads on the exact drop of contact angle theta (young_
    laplace_drop) of `radius` particle radii at that Bond number: the sphere through its surface
    more than 3 spacings over the wall (the outer particles' centres above the first two layers
    and a half spacing, as `cap`), cut by the wall. Gravity's flattening of a sessile drop makes
    the fit read low, a hanging drop's stretch high: what a measured angle carries besides the
    model's own."""
    x, height = young_laplace_drop(theta, bond, hanging)
    spacing = math.sqrt(bond) / (0.5 * radius)  # in capillary lengths: R = radius / 2 spacings
    keep = height > 3.0 * spacing
    turn = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    p = np.stack(
        [np.outer(x[keep], np.cos(turn)), np.outer(x[keep], np.sin(turn))]
        + [np.repeat(height[keep][:, None], len(turn), 1)],
        -1,
    ).reshape(-1, 3)
    a = np.c_[2 * p, np.ones(len(p))]
    sol, *_ = np.linalg.lstsq(a, (p * p).sum(1), rcond=None)
    centre = sol[:3]
    big = math.sqrt(sol[3] + centre @ centre)
    return math.degrees(math.acos(max(-1.0, min(1.0, -centre[2] / big))))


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


# -- Hanging drops (tests/test_hanging_drop.py, bench/hanging_drop.py) -------------------------
# A drop under a board: how large it may grow before no static shape holds it, and whether the
# model's drop of a given size stays.

HANG_SETTLE, HANG_RAMP, HANG_HOLD = 8, 6, 6  # capillary times: without gravity, ramp, held


@functools.lru_cache(maxsize=8)
def _pendant_limit(theta: float) -> tuple[tuple[str, float], ...]:
    return tuple(_pendant_limit_of(theta).items())


def pendant_limit(theta: float) -> dict:
    """_pendant_limit_of(theta), computed once a process."""
    return dict(_pendant_limit(float(theta)))


def _pendant_limit_of(theta: float) -> dict:
    """The largest drop that hangs under a flat ceiling of contact angle theta (degrees), in
    capillary lengths l_c = sqrt(sigma / (rho g)). The axisymmetric Young-Laplace profiles from
    the apex up, x' = cos phi, z' = sin phi, phi' = 2 / b - z - sin(phi) / x (arc length s, b the
    apex's radius of curvature), each cut by the ceiling where phi first reaches theta. Their
    volume grows with b up to b*, where the profile's steepest angle (its first maximum of phi)
    is theta itself, so that it meets the ceiling at an inflection; past b* no profile meets the
    ceiling at theta, and no static drop of more volume hangs. b* is the root of that steepest
    angle less theta (smooth in b, where the volume has a square-root cusp at b*). Returns its
    volume, base radius a, height, volume-equivalent radius, and the Tate-style hold
    2 pi a sin(theta) in the same units (the weight the line's vertical pull alone would carry:
    more, since the base's Laplace pressure pushes the ceiling; weight = hold - pi a^2
    (2 / b* - height))."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    t = math.radians(theta)

    def steepest(b: float):
        def rhs(_s, y):
            x, _z, phi, _v = y
            turn = math.sin(phi) / x if x > 1e-9 else 1.0 / b
            bend = 2.0 / b - y[1] - turn
            return [math.cos(phi), math.sin(phi), bend, math.pi * x * x * math.sin(phi)]

        def turning(s, y):  # phi' = 0 from above: phi's first maximum
            return rhs(s, y)[2]

        turning.terminal, turning.direction = True, -1
        x0 = 1e-6 * b  # a small cap at the apex: the axis is singular
        start = [x0, 0.5 * x0 * x0 / b, x0 / b, 0.0]
        sol = solve_ivp(rhs, [0, 40], start, events=turning, rtol=1e-11, atol=1e-13)
        return sol.y_events[0][0]  # x, z, phi, volume there

    apex = brentq(lambda b: steepest(b)[2] - t, 0.1, 10.0, xtol=1e-12)
    base, height, _phi, volume = steepest(apex)
    return {
        "volume": volume,
        "base": base,
        "height": height,
        "radius": (3 * volume / (4 * math.pi)) ** (1 / 3),
        "tate": 2 * math.pi * base * math.sin(t),
        "apex": apex,
    }


def hanging_scene(theta: float, radius: float, bond: float) -> dict:
    """A ball of `radius` particle radii half a spacing under a board whose bottom face is z = 0
    and of contact angle theta, gravity -z for Bond number rho g R^2 / sigma = bond (R / l_c =
    sqrt(bond)): sessile_scene turned upside down, with room below for a fallen drop."""
    doc = sessile_scene(theta, radius, bond)
    s, big_r = 2 * R_PARTICLE, radius * R_PARTICLE
    half = 6 * big_r
    doc["boundary"][0].update(min=[-half, -half, 0.0], max=[half, half, 4 * s])
    doc["scene"]["domain"] = {"min": [-half, -half, -10 * big_r], "max": [half, half, 8 * s]}
    doc["fluid"]["source"][0]["center"] = [0.0, 0.0, -(big_r + 0.5 * s)]
    return doc


def hanging_drop(theta: float, radius: float, bond: float) -> dict:
    """A drop of `radius` particle radii under a board of contact angle theta: it wets the board
    without gravity for HANG_SETTLE capillary times, gravity then grows to `bond` over HANG_RAMP
    (so that the drop is loaded slowly, as a growing drop is, not given a step's overshoot) and
    holds HANG_HOLD more. After each capillary time of the hold: how many particles wet the
    board (within 1.5 spacings of it) and how many fell (over 3 R below it, or out of the domain,
    which ends 10 R below)."""
    from tension_measures import make_sim

    sim = make_sim(hanging_scene(theta, radius, bond))
    n, s, big_r = len(sim.state.x), sim.scene.spacing, radius * R_PARTICLE
    tc, gravity = capillary_time(radius), sim.gravity.copy()
    sim.gravity = 0.0 * gravity
    settle(sim, HANG_SETTLE * tc)
    quarters = 4 * HANG_RAMP
    for k in range(quarters):
        sim.gravity = gravity * (k + 1) / quarters
        settle(sim, tc / 4)
    wet, fallen = [], []
    for _ in range(HANG_HOLD):
        settle(sim, tc)
        z = sim.state.x[:, 2]
        wet.append(int((z > -1.5 * s).sum()))
        fallen.append(n - int((z > -3 * big_r).sum()))
    return {"n": n, "wet": wet, "fallen": fallen, "steps": sim.state.steps}


def true_angle(read: float, bond: float, radius: float, hanging: bool = False) -> float:
    """Degrees: the contact angle of the exact drop on which `cap` reads `read` (cap_reading
    inverted): a measured angle with gravity's flattening or stretch taken out. Searched within
    25 degrees of the reading (gravity moves it less at Bond numbers up to 0.5 below 120
    degrees) and 20-150 degrees, where exact drops of every Bond number up to 0.5 exist."""
    from scipy.optimize import brentq

    lo, hi = max(20.0, read - 25.0), min(150.0, read + 25.0)
    return brentq(lambda t: cap_reading(t, bond, radius, hanging) - read, lo, hi)


LOAD_UNITS = 3  # capillary times the loaded and unloaded angles are averaged over


def loaded_drop(theta: float, radius: float, bond: float, hanging: bool) -> dict:
    """The angle a drop on a board of contact angle theta reads under the load of Bond number
    `bond`, and after the load is taken off again: a sessile drop settles for 12 capillary
    times at that Bond number; a hanging one (hanging_drop's protocol) wets without gravity for
    HANG_SETTLE, is loaded over HANG_RAMP and held LOAD_UNITS more. Then gravity is switched off
    for 2 LOAD_UNITS. Returns the angles read (the drop turned over when hanging) after each
    capillary time, the means of the last LOAD_UNITS loaded and unloaded, and the particles
    within 1.75 spacings of the board (the first layer) at both ends."""
    from tension_measures import make_sim

    doc = hanging_scene(theta, radius, bond) if hanging else sessile_scene(theta, radius, bond)
    sim = make_sim(doc)
    tc, gravity, s = capillary_time(radius), sim.gravity.copy(), sim.scene.spacing
    sign = -1.0 if hanging else 1.0

    def read() -> float:
        x = sim.state.x * np.array([1.0, 1.0, sign])
        return cap(x, s, sim.h)["angle"]

    def first() -> int:
        return int((sign * sim.state.x[:, 2] < 1.75 * s).sum())

    angles = []
    if hanging:
        sim.gravity = 0.0 * gravity
        settle(sim, HANG_SETTLE * tc)
        for k in range(4 * HANG_RAMP):
            sim.gravity = gravity * (k + 1) / (4 * HANG_RAMP)
            settle(sim, tc / 4)
    for _ in range(LOAD_UNITS if hanging else 12):
        settle(sim, tc)
        angles.append(read())
    out = {"loaded": float(np.mean(angles[-LOAD_UNITS:])), "first_loaded": first()}
    sim.gravity = 0.0 * gravity
    for _ in range(2 * LOAD_UNITS):
        settle(sim, tc)
        angles.append(read())
    out.update(unloaded=float(np.mean(angles[-LOAD_UNITS:])), first_unloaded=first())
    return {**out, "angles": angles, "n": len(sim.state.x)}


def install_load_feedback(gain: float, up: float) -> None:
    """An experiment, not the model (docs/method.md, "Hanging drops"): from here on every
    Simulation built by tension_measures.make_sim pulls each particle of its first layer on the
    flat board z = 0 (within 1.75 spacings; `up` = +1 for a board below the liquid, -1 above it)
    towards the board by `gain` times its pressure deficit against the layer above (1.75-2.75
    spacings, its neighbours there within 2 spacings), over a particle's face s^2, the pressure
    the last step's: the wall takes the first layer's normal load instead of the layer's own
    pressure. It wraps passes.nonpressure_acceleration (NumPy, serial: for bench runs only)."""
    import tension_measures
    from scipy.spatial import cKDTree

    from baker import passes

    plain, make, latest = passes.nonpressure_acceleration, tension_measures.make_sim, {}

    def pulled(x, v, rho, normals, bnd, const, nb):
        a = plain(x, v, rho, normals, bnd, const, nb)
        sim = latest.get("sim")
        if sim is None or len(sim.state.p) != len(x):
            return a
        s, p, height = sim.scene.spacing, sim.state.p, up * x[:, 2]
        first = np.flatnonzero(height < 1.75 * s)
        above = np.flatnonzero((height >= 1.75 * s) & (height < 2.75 * s))
        if len(first) and len(above):
            near = cKDTree(x[above]).query_ball_point(x[first], 2 * s)
            for i, js in zip(first, near, strict=True):
                if js:
                    deficit = p[above[js]].mean() - p[i]
                    a[i, 2] -= up * gain * deficit * s * s / const.m
        return a

    def made(doc, x=None):
        latest["sim"] = make(doc, x)
        return latest["sim"]

    passes.nonpressure_acceleration = pulled
    tension_measures.make_sim = made


# -- A spoon lifted out of a pool (tests/test_spoon_wetting.py) ---------------------------------
# A bar of SPOON_WIDTH x SPOON_THICK x SPOON_TALL spacings stands in a pool of water at
# r = 0.25 mm (l_c = 2.7 mm = 5.4 spacings), keyframed (docs/moving.md) to rise SPOON_RISE
# spacings at SPOON_SPEED from SPOON_START on: its foot leaves the pool (whose top layer is 5
# spacings up) 7 spacings behind. The pool's walls are at 90 degrees, so that they draw no
# meniscus of their own.

SPOON_R = 0.00025  # m
SPOON_WIDTH, SPOON_THICK, SPOON_TALL, SPOON_RISE = 4, 2, 10, 12  # spacings
SPOON_START, SPOON_SPEED, SPOON_DRAIN = 0.04, 0.05, 0.05  # s, m/s, s after the lift
POOL = (7, 4, 6)  # half length, half width, depth (spacings)


def spoon_scene(theta: float, hysteresis: float = 0.0) -> dict:
    """The pool and the bar of contact angle theta (degrees) and hysteresis."""
    s = 2 * SPOON_R
    hx, hy, depth = POOL
    half = (0.5 * SPOON_WIDTH * s, 0.5 * SPOON_THICK * s)
    rise = SPOON_RISE * s
    bar = {
        "shape": "box",
        "name": "spoon",
        "min": [-half[0], -half[1], 0.0],
        "max": [half[0], half[1], SPOON_TALL * s],
        "contact_angle": theta,
        "keyframe": [
            {"time": SPOON_START, "translation": [0.0, 0.0, s]},
            {"time": SPOON_START + rise / SPOON_SPEED, "translation": [0.0, 0.0, s + rise]},
        ],
    }
    if hysteresis:
        bar["contact_angle_hysteresis"] = hysteresis
    top = 2 * (SPOON_TALL + SPOON_RISE) * s
    pool = {"shape": "box", "name": "pool", "inside": True, "contact_angle": 90.0}
    pool.update(min=[-hx * s, -hy * s, 0.0], max=[hx * s, hy * s, top])
    return {
        "scene": {
            "name": "spoon",
            "domain": {
                "min": [-(hx + 1) * s, -(hy + 1) * s, -s],
                "max": [(hx + 1) * s, (hy + 1) * s, top + s],
            },
        },
        "fluid": {
            "particle_radius": SPOON_R,
            "surface_tension": {"sigma": SIGMA},
            "source": [
                {"shape": "box", "min": [-hx * s, -hy * s, 0.0], "max": [hx * s, hy * s, depth * s]}
            ],
        },
        "boundary": [pool, bar],
    }


def lifted_spoon(theta: float, hysteresis: float = 0.0) -> dict:
    """The bar lifted out: the particles within 1.6 spacings of it just before the lift (its
    meniscus), and those over 3 spacings above the pool's first top layer SPOON_DRAIN after the
    lift (what it carried out), with the pool's particle count."""
    from tension_measures import make_sim

    sim = make_sim(spoon_scene(theta, hysteresis))
    s = sim.scene.spacing
    top = float(sim.state.x[:, 2].max())
    settle(sim, SPOON_START)
    x = sim.state.x
    gap = np.maximum(
        np.abs(x[:, 0]) - 0.5 * SPOON_WIDTH * s, np.abs(x[:, 1]) - 0.5 * SPOON_THICK * s
    )
    near = int((gap < 1.6 * s).sum())
    settle(sim, SPOON_RISE * s / SPOON_SPEED + SPOON_DRAIN)
    carried = int((sim.state.x[:, 2] > top + 3 * s).sum())
    return {"n": len(x), "near": near, "carried": carried, "steps": sim.state.steps}
