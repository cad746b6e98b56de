"""Implicit surface tension (fluid.surface_tension.solver = "implicit", baker/implicit_tension.py):
its passes against plain NumPy (the linearised system as a dense matrix), the scene key, the time
step without the capillary bound, and the physics the explicit tension is held to with the same
calibration of sigma: a resting drop's Laplace pressure, the l = 2 period of a ringing drop, a
sessile drop's contact angle, and a bake killed and resumed to the same bits."""

from __future__ import annotations

import math

import numpy as np
import pytest
import wetting_measures as wm
from tension_measures import (
    first_period,
    lattice_ellipsoid,
    make_sim,
    quadrupole,
    resting_core,
    volume_radius,
)

from baker import implicit_tension, passes, scene_io
from baker.errors import SceneError
from baker.reference import COHESION_SPLINES, adhesion_g_np

WATER = 0.072


def _cubic_d2w(r: np.ndarray, h: float) -> np.ndarray:
    """W''(r) of the cubic spline, restated from its piecewise form."""
    q = r / h
    sigma = 8.0 / (math.pi * h**3)
    return np.where(q <= 0.5, sigma * (36 * q - 12) / h**2, sigma * 12 * (1 - q) / h**2)


def _blocks(radial, tangential, u):
    """(P,3,3): radial u u^T + tangential (I - u u^T) for each pair."""
    uu = u[:, :, None] * u[:, None, :]
    return radial[:, None, None] * uu + tangential[:, None, None] * (np.eye(3) - uu)


def _laplacian(n, i, j, blocks):
    """Dense 3N x 3N sum over ordered pairs (i, j) of blocks at (i, i) and minus them at (i, j)."""
    out = np.zeros((n, 3, n, 3))
    for a, b, blk in zip(i, j, blocks, strict=True):
        out[a, :, a, :] += blk
        out[a, :, b, :] -= blk
    return out.reshape(3 * n, 3 * n)


def dense_system(sim, rho, normals, dt):  # long: the whole linearised system restated in NumPy
    """I + dt^2 K of baker/implicit_tension.py as a dense matrix, from the definitions in its
    module doc (ordered pairs within h, the wetting solids' share of the normals, adhesion), and
    the tension's explicit acceleration (cohesion, curvature, adhesion) from passes.py's terms,
    the state in the neighbour lists' order and `normals` its surface normals."""
    from scipy.spatial import cKDTree

    st, h, m, rho0 = sim.state, sim.h, sim.mass, sim.rho0
    const, walls = sim.constants, sim.walls.particles
    x, n = st.x, len(st.x)
    pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
    i = np.r_[pairs[:, 0], pairs[:, 1]]
    j = np.r_[pairs[:, 1], pairs[:, 0]]
    xij = x[i] - x[j]
    r = np.linalg.norm(xij, axis=1)
    u = xij / r[:, None]
    k_ij = 2 * rho0 / (rho[i] + rho[j])
    c_np, slope_np = COHESION_SPLINES[sim.cohesion_spline]
    s = const.cohesion * k_ij * m
    cohesion = _blocks(s * np.maximum(slope_np(r, h), 0), s * np.abs(c_np(r, h)) / r, u)
    s = const.mu * 2 * m / (rho[i] + rho[j])
    hess = _blocks(s * np.maximum(_cubic_d2w(r, h), 0), 0 * r, u)
    weight = const.curvature * k_ij
    lap = np.zeros((n, n))
    np.add.at(lap, (i, i), weight)
    np.add.at(lap, (i, j), -weight)
    lap3 = np.kron(lap, np.eye(3))
    c_mat = _laplacian(n, i, j, cohesion)
    d_mat = _laplacian(n, i, j, hess)
    xb = walls.x
    tree = cKDTree(xb)
    solid = np.zeros((n, 3, 3))
    wall = np.zeros((n, 3, 3))
    adhesion = np.zeros((n, 3))
    for a, near in enumerate(tree.query_ball_point(x, h)):
        for b in near:
            d = x[a] - xb[b]
            rb = np.linalg.norm(d)
            ub = (d / rb)[None]
            rb1 = np.array([rb])
            if walls.angle[b] >= 0 and walls.colour[b] > 0:
                s = const.mu * walls.colour[b] * walls.psi[b] / rho0
                wall[a] += _blocks(s * np.maximum(_cubic_d2w(rb1, h), 0), 0 * rb1, ub)[0]
            if walls.adhesion[b] > 0:
                s = walls.adhesion[b] * walls.psi[b]
                g = adhesion_g_np(rb1, h)[0]
                slope = -0.02 / h**5 * (rb - 0.75 * h) if 0.5 * h < rb <= h else 0.0
                solid[a] += _blocks(np.array([s * abs(slope)]), np.array([s * g / rb]), ub)[0]
                adhesion[a] -= s * g / rb * d
    for a in range(n):
        d_mat[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] += wall[a]
    k_mat = c_mat + 0.5 * (lap3 @ d_mat + d_mat @ lap3)
    for a in range(n):
        k_mat[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] += solid[a]
    # The tension's explicit acceleration: cohesion and curvature over fluid pairs, adhesion.
    f = -(const.cohesion * k_ij * m * c_np(r, h) / r)[:, None] * xij
    f -= (const.curvature * k_ij)[:, None] * (normals[i] - normals[j])
    tension = np.stack([np.bincount(i, f[:, q], n) for q in range(3)], 1) + adhesion
    return np.eye(3 * n) + dt * dt * k_mat, tension


@pytest.fixture(scope="module")
def wetted_drop():
    """A 6 r water drop jittered off the lattice on a board of contact angle 60 (its solid
    share in the normals and its adhesion both on): the state the passes are checked on, in the
    step's cell order."""
    sim = make_sim(wm.sessile_scene(60.0, 6))
    rng = np.random.default_rng(7)
    sim.state.x += rng.normal(scale=0.1 * sim.scene.spacing, size=sim.state.x.shape)
    sim.state.v = rng.normal(scale=0.01, size=sim.state.x.shape)
    order, sim.nb = sim._neighbours(sim.state.x)
    sim.state.permute(order)  # the lists' order, as in a step
    return sim


def test_the_linearised_system_is_the_numpy_matrix(wetted_drop, one_thread):
    """linearise + at_step + apply against the dense matrix of the module doc's definitions, on a
    drop off the lattice on a wetting board: (I + dt^2 K) v, its diagonal blocks' inverses and
    the tension's acceleration. The float32 pair blocks keep 7 digits (float32's 2^-24 relative,
    summed over ~30 pairs), so the products agree to 1e-5 of their size."""
    sim = wetted_drop
    st, const, walls, nb = sim.state, sim.constants, sim.walls.particles, sim.nb
    rho = passes.density(st.x, walls, const, nb)
    normals = passes.surface_normals(rho, const, nb)
    normals += passes.wall_normal_share(rho, walls, const, nb)
    dt = 1e-3  # 10 times the capillary bound of this drop: dt^2 K is far from the identity
    lin, tension = implicit_tension.linearise(st.x, rho, normals, walls, const, nb)
    system = implicit_tension.at_step(lin, dt)
    a_mat, ref_tension = dense_system(sim, rho, normals, dt)
    n = len(st.x)
    v = st.v
    got = implicit_tension.apply(v, system, dt, nb).ravel()
    want = a_mat @ v.ravel()
    assert np.abs(got - want).max() <= 1e-5 * np.abs(want - v.ravel()).max()
    blocks = np.stack([a_mat[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] for a in range(n)])
    assert np.allclose(system.inverse, np.linalg.inv(blocks), rtol=1e-5, atol=0)
    assert np.allclose(tension, ref_tension, rtol=0, atol=1e-9 * np.abs(ref_tension).max())
    # The system is symmetric, and positive definite here: conjugate gradients apply.
    assert np.abs(a_mat - a_mat.T).max() <= 1e-12 * np.abs(a_mat).max()
    assert np.linalg.eigvalsh(a_mat).min() > 0


def test_the_solve_meets_its_tolerance_and_the_step_applies_it(wetted_drop, one_thread):
    """solve stops where its residual's preconditioned norm is TOLERANCE of the right-hand
    side's (the step's velocity change, b), and acceleration hands on (v' - v) / dt; the
    tension's share of it without any other force is the explicit tension filtered by
    (I + dt^2 K)^-1, the dense solve's to what that tolerance allows."""
    from scipy.linalg import block_diag, eigh

    sim = wetted_drop
    st, const, walls, nb = sim.state, sim.constants, sim.walls.particles, sim.nb
    rho = passes.density(st.x, walls, const, nb)
    normals = passes.surface_normals(rho, const, nb)
    normals += passes.wall_normal_share(rho, walls, const, nb)
    dt = 1e-3
    a_mat, tension = dense_system(sim, rho, normals, dt)
    free = np.zeros_like(st.v)
    lin, explicit = implicit_tension.linearise(st.x, rho, normals, walls, const, nb)
    a, iterations = implicit_tension.acceleration(st.v, free, lin, explicit, dt, nb)
    assert 0 < iterations < implicit_tension.MAX_ITERATIONS
    system = implicit_tension.at_step(lin, dt)
    b = dt * explicit - (implicit_tension.apply(st.v, system, dt, nb) - st.v)
    r = b - implicit_tension.apply(dt * a, system, dt, nb)

    def m_norm(y):  # the preconditioned norm, sqrt(y . M^-1 y), M the 3x3 diagonal blocks
        return math.sqrt(float(np.sum(y * implicit_tension.precondition(y, system.inverse))))

    assert m_norm(r) <= implicit_tension.TOLERANCE * m_norm(b)
    # Against the dense solve: |e|_A = |r|_(A^-1) <= |r|_(M^-1) / sqrt(lambda_min(M^-1 A)), so
    # the error's A-norm is within TOLERANCE |b|_(M^-1) / sqrt(lambda_min); 1 % more for the
    # float32 pair blocks, whose products are the dense matrix's to 1e-5 (the test above).
    n = len(st.x)
    m_mat = block_diag(*[a_mat[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(n)])
    lowest = eigh(a_mat, m_mat, eigvals_only=True).min()
    exact = np.linalg.solve(a_mat, (st.v + dt * tension).ravel())
    err = st.v.ravel() + dt * a.ravel() - exact
    bound = 1.01 * implicit_tension.TOLERANCE * m_norm(b) / math.sqrt(lowest)
    assert math.sqrt(err @ a_mat @ err) <= bound


def test_the_correction_solves_the_system_made_at_the_predicted_end(wetted_drop, one_thread):
    """corrected: with dv0 the linearised step's change and x1 = x + dt (v + dv0), the tension and
    K made again at x1 (the normals' fluid share there, the wetting solids' share of the start)
    and (I + dt^2 K1) e = dt (a_free + the tension at x1) - dv0 solved to CORRECTION_TOLERANCE of
    dv0's preconditioned norm. (K is only the Jacobian's resisting part, so this is a
    quasi-Newton step; what it buys is measured on the drops below: docs/method.md.)"""
    sim = wetted_drop
    st, const, walls, nb = sim.state, sim.constants, sim.walls.particles, sim.nb
    rho = passes.density(st.x, walls, const, nb)
    wall_normals = passes.wall_normal_share(rho, walls, const, nb)
    normals = passes.surface_normals(rho, const, nb) + wall_normals
    dt, free = 1e-3, np.zeros_like(st.v)
    lin, tension = implicit_tension.linearise(st.x, rho, normals, walls, const, nb)
    a0, _ = implicit_tension.acceleration(st.v, free, lin, tension, dt, nb)
    a1, iterations = implicit_tension.corrected(
        a0, st.v, free, st.x, rho, wall_normals, walls, const, dt, nb
    )
    assert 0 < iterations < implicit_tension.MAX_ITERATIONS
    x1 = st.x + dt * (st.v + dt * a0)
    n1 = wall_normals + implicit_tension.normals_at(x1, rho, const.m, const.mu, const.h, nb)
    lin1, tension1 = implicit_tension.linearise(x1, rho, n1, walls, const, nb)
    system = implicit_tension.at_step(lin1, dt)
    e = dt * (a1 - a0)
    r = dt * (free + tension1) - dt * a0 - implicit_tension.apply(e, system, dt, nb)

    def m_norm(y):  # the preconditioned norm, as in the test above
        return math.sqrt(float(np.sum(y * implicit_tension.precondition(y, system.inverse))))

    # 1 % over for the float32 pair blocks (the first test: products to 1e-5 of their size).
    assert m_norm(r) <= 1.01 * implicit_tension.CORRECTION_TOLERANCE * m_norm(dt * a0)
    # At the step's start positions normals_at is passes.surface_normals.
    same = implicit_tension.normals_at(st.x, rho, const.m, const.mu, const.h, nb)
    assert np.allclose(same, normals - wall_normals, rtol=0, atol=1e-9 * np.abs(same).max())


def test_the_solver_key_names_itself_and_the_default_stays_out_of_the_dump():
    doc = wm.sessile_scene(90.0, 6)
    doc["fluid"]["surface_tension"]["solver"] = "backward"
    with pytest.raises(SceneError, match="fluid.surface_tension.solver"):
        scene_io.validate(doc)
    doc["fluid"]["surface_tension"]["solver"] = "explicit"
    assert "solver = " not in scene_io.resolved_toml(scene_io.validate(doc))
    doc["fluid"]["surface_tension"]["solver"] = "implicit"
    assert 'solver = "implicit"' in scene_io.resolved_toml(scene_io.validate(doc))


def test_implicit_tension_steps_without_the_capillary_bound(one_thread):
    """The explicit drop's dt is the capillary bound's (97 us for this 12 r water drop); the
    implicit one's is set by the others (here the force bound) and goes past that bound, a
    step the explicit tension could not take stably, and the stats say which."""
    steps = {}
    for solver in ("explicit", "implicit"):
        doc = wm.sessile_scene(90.0, 12)
        doc["fluid"]["viscosity"] = 1e-6  # water's: its viscous bound is 4 ms, out of the way
        doc["fluid"]["surface_tension"]["solver"] = solver
        sim = make_sim(doc)
        stats = [sim.step(0.005) for _ in range(8)]
        steps[solver] = stats
    assert {s.dt_limit for s in steps["explicit"]} == {"capillary"}
    assert all(s.capillary_bound == math.inf for s in steps["implicit"])
    assert all(s.as_json()["capillary_bound"] is None for s in steps["implicit"])
    assert "capillary" not in {s.dt_limit for s in steps["implicit"]}
    assert steps["implicit"][-1].dt > steps["explicit"][-1].capillary_bound


# The physics, with the same calibration of sigma as the explicit tension (docs/method.md):
# the tolerances are the for implicit tension: Laplace pressure within 15 % of
# 2 sigma / R, Rayleigh's l = 2 period within 10 %, the contact angle within 5 degrees.
LAPLACE, RAYLEIGH, ANGLE = 0.15, 0.10, 5.0


@pytest.mark.slow
def test_resting_drop_holds_the_laplace_pressure(one_thread):
    """The 5 mm zero-gravity ball of tests/test_surface_tension.py (R = 12 r, nu = 5e-5 m^2/s)
    settles; the virial pressure of its core is 2 sigma / R within 15 %."""
    r = 0.005 / 12
    sim = make_sim(
        {
            "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
            "fluid": {
                "particle_radius": r,
                "viscosity": 5e-5,
                "surface_tension": {"sigma": WATER, "solver": "implicit"},
                "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.005}],
            },
            "time_step": {"dt_max": 0.002},
        }
    )
    radius = volume_radius(sim)
    samples, _ = resting_core(sim)
    ratio = np.mean([w["total"] for w in samples]) / (2 * WATER / radius)
    assert abs(ratio - 1) < LAPLACE, ratio


def ringing_drop(solver: str):
    """The 5 mm zero-gravity drop of tests/test_surface_tension.py at 16 r released as a prolate
    ellipsoid (e = 0.15), stepped to 0.17 s towards frames 10 ms apart: (times, quadrupole,
    steps, Rayleigh's period)."""
    r = 0.005 / 16
    doc = {
        "scene": {"gravity": [0, 0, 0], "domain": {"min": [-0.02] * 3, "max": [0.02] * 3}},
        "fluid": {
            "particle_radius": r,
            "viscosity": 1e-5,
            "surface_tension": {"sigma": WATER, "solver": solver},
            "source": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.005}],
        },
    }
    sim = make_sim(doc, lattice_ellipsoid(0.005, 2 * r, 0.15))
    radius = volume_radius(sim)
    ts, qs = [0.0], [quadrupole(sim.state.x)]
    while sim.state.t < 0.17 - 1e-12:
        sim.step(min(0.17, sim.state.t + 0.01))
        ts.append(sim.state.t)
        qs.append(quadrupole(sim.state.x))
    rayleigh = 2 * math.pi / math.sqrt(8 * WATER / (1000.0 * radius**3))
    return np.array(ts), np.array(qs), sim.state.steps, rayleigh


@pytest.mark.slow
def test_ringing_drop_keeps_rayleighs_period(one_thread):
    """Its first period is Rayleigh's within 10 %, and the swing decays (backward Euler damps)."""
    ts, qs, _, rayleigh = ringing_drop("implicit")
    period, decay = first_period(ts, qs)
    assert period == pytest.approx(rayleigh, rel=RAYLEIGH)
    assert decay < 0.95


@pytest.mark.slow
@pytest.mark.parametrize("theta", [60.0, 90.0])
def test_sessile_drop_settles_to_its_contact_angle(theta, one_thread):
    """The 10 r drop of tests/test_wetting.py (Bond number 0.2, 12 capillary times, the mean of
    the last three) reaches the board's contact angle within 5 degrees."""
    doc = wm.sessile_scene(theta, 10)
    doc["fluid"]["surface_tension"]["solver"] = "implicit"
    sim = make_sim(doc)
    angles, _ = wm.settle_measuring(sim, 10, 12)
    assert abs(np.mean(angles[-3:]) - theta) <= ANGLE, angles


RESUME_SCENE = """
[scene]
name = "implicit resume"
fps = 500
frames = [1, 6]
gravity = [0.0, 0.0, -9.81]
domain = {{ min = [-0.003, -0.003, -0.001], max = [0.003, 0.003, 0.003] }}

[fluid]
particle_radius = 0.000125
viscosity = 1e-6
surface_tension = {{ sigma = 0.072, solver = "implicit" }}

[[fluid.source]]
shape = "sphere"
center = [0.0, 0.0, {z}]
radius = 0.00075

[[boundary]]
name = "board"
shape = "box"
min = [-0.0025, -0.0025, -0.001]
max = [0.0025, 0.0025, 0.0]
adhesion = 50.0
"""


@pytest.mark.slow
def test_resume_after_a_kill_is_bitwise(tmp_path):
    """Killed (SIGKILL) after its checkpoint of frame 3, a bake of a 6 r drop landing on an
    adhesive board with implicit tension resumes to the same bytes in every frame: the solve
    starts from the step's own state and the checkpointed pressure acceleration (no warm start
    carried across steps)."""
    from harness import killed_and_resumed

    scene = tmp_path / "scene.toml"
    scene.write_text(RESUME_SCENE.format(z=0.00075 + 0.00025))
    killed_and_resumed(scene, tmp_path, threads=1, kill_from=4, timeout=120)
