"""Rigidly moving boundaries (baker/moving.py, boundary.py, the passes' boundary velocity): kernels
against NumPy, boundary particles against their keyframes, and small bakes with numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import reference_sph as ref

from baker import passes, scene_io
from baker.boundary import build_boundary
from baker.emitters import build_nozzles
from baker.grid import NeighbourGrid, Neighbours, neighbour_pairs
from baker.moving import Walls, merged
from baker.solver import Simulation

H = 0.1
RHO0 = 1000.0
M = 0.125


@pytest.fixture(scope="module")
def setup():
    """Fluid in cell order, static boundary points in cell order, moving ones in any order, with
    random rigid velocities: the lists the solver builds, merged."""
    rng = np.random.default_rng(11)
    x = NeighbourGrid(rng.uniform(0, 0.4, (300, 3)), H).sorted_points
    xs = NeighbourGrid(rng.uniform(-0.05, 0.45, (200, 3)), H).sorted_points
    xm = rng.uniform(0.0, 0.4, (150, 3))
    mgrid = NeighbourGrid(xm, H)
    static = neighbour_pairs(x, NeighbourGrid(xs, H), H)
    moving = neighbour_pairs(x, mgrid, H)
    fb = merged(static, moving, (len(xs) + mgrid.order).astype(np.int32))
    xb = np.concatenate([xs, xm])
    vb = np.concatenate([np.zeros_like(xs), rng.normal(0, 0.7, xm.shape)])
    nb = Neighbours(neighbour_pairs(x, NeighbourGrid(x, H), H), fb)
    psi = rng.uniform(0.05, 0.2, len(xb))
    normal = rng.normal(size=xb.shape)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    walls = passes.BoundaryParticles(
        xb,
        psi,
        np.zeros(len(xb)),
        rng.uniform(0, 0.02, len(xb)),
        normal,
        vb,
        np.zeros(len(xb)),
        np.zeros(len(xb)),
        np.full(len(xb), -1.0),
    )
    v = rng.normal(0, 0.5, x.shape)
    return dict(x=x, xb=xb, vb=vb, nb=nb, static=static, n_static=len(xs), v=v, walls=walls)


def test_merged_lists_are_all_pairs(setup):
    """Static pairs first, then moving ones mapped to [static | moving] indices: the same sets
    and gradients as a brute-force search over every boundary point."""
    x, xb, fb, static = setup["x"], setup["xb"], setup["nb"].fb, setup["static"]
    _, _, near = ref.pairs(x, xb, H)
    g = ref.grad(x, xb, H)
    for i in range(len(x)):
        row = fb.nbr[fb.start[i] : fb.start[i + 1]]
        assert sorted(row.tolist()) == np.flatnonzero(near[i]).tolist()
        first = static.start[i + 1] - static.start[i]
        assert np.all(row[:first] < setup["n_static"]) and np.all(row[first:] >= setup["n_static"])
        np.testing.assert_allclose(fb.grad[fb.start[i] : fb.start[i + 1]], g[i, row], atol=1e-9)


def test_friction_uses_the_relative_velocity(setup):
    s, w = setup, setup["walls"]
    rho = ref.density(s["x"], s["xb"], w.psi, M, H) + 500.0
    const = ref.constants(M, RHO0, H)
    got = passes.nonpressure_acceleration(
        s["x"], s["v"], rho, np.zeros_like(s["x"]), w, const, s["nb"]
    )
    d, r, near = ref.pairs(s["x"], s["xb"], H)
    vib = s["v"][:, None, :] - s["vb"][None, :, :]
    f = 10 * w.friction[None, :] * (w.psi[None, :] / RHO0) * (vib * d).sum(2) / (r**2 + 0.01 * H**2)
    want = (f[..., None] * ref.grad(s["x"], s["xb"], H)).sum(1)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_advected_density_sees_the_boundary_velocity(setup):
    """rho_adv = rho + dt (sum_j m v_ij . grad W_ij + sum_b psi_b (v_i - v_b) . grad W_ib)."""
    s, w, dt = setup, setup["walls"], 0.002
    rho = ref.density(s["x"], s["xb"], w.psi, M, H) + 500.0
    d_ii = np.zeros_like(s["x"])
    got, _ = passes.predict_density(s["v"], d_ii, rho, w, ref.constants(M, RHO0, H), dt, s["nb"])
    g, gb = ref.grad(s["x"], s["x"], H), ref.grad(s["x"], s["xb"], H)
    vij = s["v"][:, None, :] - s["v"][None, :, :]
    vib = s["v"][:, None, :] - s["vb"][None, :, :]
    want = rho + dt * ((M * (vij * g).sum(2)).sum(1) + (w.psi * (vib * gb).sum(2)).sum(1))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_safety_net_keeps_the_wall_normal_velocity(setup):
    """A particle pushed out of a moving wall leaves with at least the wall's normal speed."""
    s, w = setup, setup["walls"]
    x_new, v_new = passes.keep_out_of_solids(s["x"], s["x"], s["v"], w, 0.5 * H, s["nb"])
    d, r, near = ref.pairs(s["x"], s["xb"], H)
    r = np.where(near, r, np.inf)
    best = np.argmin(r, axis=1)
    has = np.isfinite(r[np.arange(len(r)), best])
    n = w.normal[best]
    gap = ((s["x"] - s["xb"][best]) * n).sum(1)
    pushed = has & (gap < 0.5 * H)
    assert pushed.sum() > 20
    np.testing.assert_allclose(((x_new - s["xb"][best]) * n).sum(1)[pushed], 0.5 * H, rtol=1e-9)
    rel = ((v_new - s["vb"][best]) * n).sum(1)
    assert np.all(rel[pushed] >= -1e-12)
    np.testing.assert_array_equal(x_new[~pushed], s["x"][~pushed])


def test_safety_net_projects_onto_the_surface_a_particle_came_from(setup):
    """Moved in a step from x_start (where the lists were built) to x, a particle is measured
    against its nearest boundary particle at x, unless x_start lies behind that particle's plane:
    then against the one nearest to x_start (plain NumPy over the same lists)."""
    s, w = setup, setup["walls"]
    x0 = s["x"]
    x1 = x0 + np.random.default_rng(5).normal(0, 0.3 * H, x0.shape)
    x_new, _ = passes.keep_out_of_solids(x1, x0, s["v"], w, 0.5 * H, s["nb"])
    _, r0, near = ref.pairs(x0, s["xb"], H)
    r1 = np.linalg.norm(x1[:, None, :] - s["xb"][None, :, :], axis=2)
    best_end = np.argmin(np.where(near, r1, np.inf), axis=1)
    best_start = np.argmin(np.where(near, r0, np.inf), axis=1)
    has = near.any(axis=1)
    behind = ((x0 - s["xb"][best_end]) * w.normal[best_end]).sum(1) < 0
    best = np.where(behind, best_start, best_end)
    assert (has & behind & (best_start != best_end)).sum() > 10  # the rule is exercised
    n = w.normal[best]
    gap = ((x1 - s["xb"][best]) * n).sum(1)
    pushed = has & (gap < 0.5 * H)
    want = np.where(pushed[:, None], x1 + (0.5 * H - gap)[:, None] * n, x1)
    np.testing.assert_allclose(x_new, want, rtol=1e-12, atol=1e-15)


SCENE_DIR = Path(".")


def bake_scene(boundaries, fluid=None, **kw):
    doc = {
        "scene": {
            "fps": kw.pop("fps", 20),
            "frames": [1, kw.pop("frames", 11)],
            "gravity": kw.pop("gravity", [0.0, 0.0, -9.81]),
            "domain": kw.pop("domain", {"min": [-0.1, -0.1, -0.1], "max": [1.3, 0.5, 0.8]}),
        },
        "fluid": {
            "particle_radius": kw.pop("r", 0.025),
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": fluid or [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [1.2, 0.4, 0.25]}],
            **kw.pop("fluid_extra", {}),
        },
        "boundary": boundaries,
        **kw,
    }
    return scene_io.validate(doc, "test.toml")


PADDLE = {
    "name": "paddle",
    "shape": "box",
    "min": [-0.05, -0.15, -0.2],
    "max": [0.05, 0.15, 0.2],
    "keyframe": [
        {"time": 0.0, "translation": [0.3, 0.2, 0.3], "rotation_euler": [0.0, 0.0, 0.0]},
        {"time": 1.0, "translation": [0.6, 0.5, 0.3], "rotation_euler": [0.0, 30.0, 90.0]},
    ],
}
TANK = {"name": "tank", "shape": "box", "min": [0.0, 0.0, 0.0], "max": [1.2, 0.4, 0.6]}


def test_walls_follow_the_keyframes():
    """Boundary particles of a moving body sit at R x + t of its own-space samples, move at the
    rigid velocity, keep their (per-body) volumes; static particles never move."""
    scene = bake_scene([dict(TANK, inside=True), PADDLE])
    b = build_boundary(scene, SCENE_DIR)
    ((i, lo, hi),) = b.moving
    assert i == 1 and hi == b.count and lo == b.n_static
    walls = Walls(b, RHO0, scene.support_radius, 0.0)
    motion = b.motions[1]
    static_before = walls.x[:lo].copy()
    volume = walls.psi.copy()
    for t in (0.25, 0.7, 1.5):
        walls.move_to(t)
        pose = motion.pose(t)
        np.testing.assert_allclose(
            walls.x[lo:], b.rest_position[lo:] @ pose.rotation.T + pose.translation
        )
        np.testing.assert_allclose(walls.normal[lo:], b.rest_normal[lo:] @ pose.rotation.T)
        np.testing.assert_allclose(walls.v[lo:], motion.point_velocity(t, walls.x[lo:]))
        np.testing.assert_array_equal(walls.x[:lo], static_before)
        np.testing.assert_array_equal(walls.psi, volume)
        assert np.all(walls.v[:lo] == 0)
    # After the last key it holds.
    assert not walls.v[lo:].any()
    # A moving body's volumes are its own: the same body alone gets the same volumes.
    alone = build_boundary(bake_scene([PADDLE]), SCENE_DIR)
    np.testing.assert_allclose(np.sort(alone.volume), np.sort(b.volume[lo:]), rtol=1e-12)
    # The speed bound covers the fastest particle.
    walls.move_to(0.5)
    assert np.linalg.norm(walls.v, axis=1).max() <= walls.max_speed(0.4, 0.6) * (1 + 1e-12)


def run(scene, on_step=None):
    """Bake in memory frame by frame; yields (frame time, simulation) after each frame."""
    sim = Simulation(scene, SCENE_DIR)
    first, last = scene.scene.frames
    for frame in range(first + 1, last + 1):
        target = scene.frame_time(frame)
        while sim.state.t < target:
            st = sim.step(target)
            if on_step:
                on_step(sim, st)
        yield target, sim


def inside_box(sim, body: int, half) -> np.ndarray:
    """Which fluid particles lie inside the box of half-extents `half` of moving body `body`."""
    motion = sim.walls.bodies[body][0]
    local = motion.pose(sim.state.t).to_local(sim.state.x)
    return np.all(np.abs(local) < half, axis=1)


@pytest.mark.slow
def test_paddle_drags_the_fluid_in_front_of_it():
    """A paddle (0.1 x 0.3 x 0.4 m) moved at 0.3 m/s through a resting tank 0.25 m deep (r =
    0.025): the fluid within h of its front face moves with it (within 20 % over t = 0.3-0.5 s),
    momentum goes into the fluid, and no particle ever enters the paddle."""
    speed = 0.3
    paddle = dict(
        PADDLE,
        keyframe=[
            {"time": 0.0, "translation": [0.3, 0.2, 0.3]},
            {"time": 1.0, "translation": [0.3 + speed, 0.2, 0.3]},
        ],
    )
    scene = bake_scene([dict(TANK, inside=True), paddle])
    half = np.array([0.05, 0.15, 0.2])
    entered = []

    def check(sim, st):
        entered.append(int(inside_box(sim, 0, half).sum()))

    h = scene.support_radius
    fronts = []
    for t, sim in run(scene, check):
        x, v = sim.state.x, sim.state.v
        local = sim.walls.bodies[0][0].pose(t).to_local(x)
        front = (local[:, 0] > half[0]) & (local[:, 0] < half[0] + h)
        front &= np.all(np.abs(local[:, 1:]) < half[1:], axis=1)
        assert v[:, 0].mean() > 0, t
        if t >= 0.3 - 1e-9:
            assert front.sum() >= 15
            fronts.append(v[front, 0].mean())
    assert max(entered) == 0
    assert len(fronts) == 5
    # Over the five frames from t = 0.3 s (the fluid at the face itself keeps the paddle's speed,
    # that a support radius ahead lags; single frames scatter by about 10 %).
    assert np.mean(fronts) == pytest.approx(speed, rel=0.2)
    assert min(fronts) > 0.7 * speed


def angular_momentum(sim, center) -> float:
    x, v = sim.state.x, sim.state.v
    return sim.mass * float(
        ((x[:, 0] - center[0]) * v[:, 1] - (x[:, 1] - center[1]) * v[:, 0]).sum()
    )


@pytest.mark.slow
@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_stirrer_spins_the_pool_its_way(sense):
    """A blade (0.4 x 0.1 x 0.3 m) turning at 2 pi rad/s about the vertical axis of a square pool
    (keys every 90 degrees, slerp between): the fluid's angular momentum about that axis takes
    the blade's sign and grows from frame to frame."""
    keys = [
        {
            "time": 0.25 * k,
            "translation": [0.4, 0.4, 0.25],
            "rotation_euler": [0, 0, sense * 90 * k],
        }
        for k in range(5)
    ]
    blade = {
        "name": "stirrer",
        "shape": "box",
        "min": [-0.2, -0.05, -0.15],
        "max": [0.2, 0.05, 0.15],
    }
    scene = bake_scene(
        [
            {
                "name": "pool",
                "shape": "box",
                "min": [0, 0, 0],
                "max": [0.8, 0.8, 0.5],
                "inside": True,
            },
            dict(blade, keyframe=keys),
        ],
        fluid=[{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.8, 0.8, 0.25]}],
        domain={"min": [-0.1, -0.1, -0.1], "max": [0.9, 0.9, 0.7]},
    )
    spin = [sense * angular_momentum(sim, (0.4, 0.4)) for _, sim in run(scene)]
    assert min(spin) > 0
    assert spin[-1] > 3 * spin[0]
    # Grows (a frame may lag while the blade pushes the wave it made).
    assert sum(b > a for a, b in zip(spin, spin[1:], strict=False)) >= 8


@pytest.mark.slow
def test_fast_thin_plate_pushes_no_fluid_through_itself():
    """A board 0.2 m thick (one support radius at r = 0.05) swept at 2 m/s through a resting pool
    0.4 m deep, with dt_max large enough that only the CFL bound holds the step: the board moves
    at most cfl h a step (its speed counts in the bound), no fluid particle is ever inside it, and
    none crosses it from the front face to the back within its faces' extent."""
    speed = 2.0
    board = {
        "name": "board",
        "shape": "box",
        "min": [-0.1, -0.15, -0.3],
        "max": [0.1, 0.15, 0.3],
        "keyframe": [
            {"time": 0.0, "translation": [0.4, 0.3, 0.4]},
            {"time": 0.6, "translation": [0.4 + 0.6 * speed, 0.3, 0.4]},
        ],
    }
    scene = bake_scene(
        [
            {
                "name": "pool",
                "shape": "box",
                "min": [0, 0, 0],
                "max": [2.4, 0.6, 1.0],
                "inside": True,
            },
            board,
        ],
        fluid=[{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [2.4, 0.6, 0.4]}],
        r=0.05,
        fps=10,
        frames=7,
        domain={"min": [-0.2, -0.2, -0.2], "max": [2.6, 0.8, 1.4]},
        time_step={"dt_max": 0.05},
    )
    half = np.array([0.1, 0.15, 0.3])
    cfl_step = scene.time_step.cfl * scene.support_radius
    seen = {"inside": 0, "through": set(), "move": 0.0, "steps": 0}
    motion = None
    last = {}

    def check(sim, st):
        nonlocal motion
        motion = sim.walls.bodies[0][0]
        local = motion.pose(sim.state.t).to_local(sim.state.x)
        seen["inside"] = max(seen["inside"], int(np.all(np.abs(local) < half, axis=1).sum()))
        seen["move"] = max(seen["move"], speed * st.dt if st.t <= 0.6 else 0.0)
        seen["steps"] += 1
        within = np.all(np.abs(local[:, 1:]) < half[1:], axis=1)
        for i, lx, w in zip(sim.state.ids.tolist(), local[:, 0], within, strict=True):
            if w and lx < 0 and last.get(i, -1.0) > 0:
                seen["through"].add(i)
            last[i] = lx

    for _ in run(scene, check):
        pass
    assert seen["steps"] > 30
    assert seen["move"] <= cfl_step * (1 + 1e-9)
    assert seen["inside"] == 0
    assert not seen["through"]


@pytest.mark.slow
def test_spoon_example_bakes_at_a_coarse_size(tmp_path):
    """examples/spoon at r = 2.5 mm until the spoon has been dragged 6 cm: no fluid particle is
    inside the spoon at any frame, and the pool is pushed the way the spoon goes."""
    from conftest import ROOT, run_capilla

    from baker.cache import Cache
    from baker.motion import Motion

    cache = tmp_path / "cache"
    res = run_capilla(
        "bake",
        str(ROOT / "examples/spoon/scene.toml"),
        "--cache",
        str(cache),
        "--progress",
        "none",
        "--set",
        "fluid.particle_radius=0.0025",
        "--set",
        "scene.frames=[1, 17]",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    c = Cache(cache)
    scene = scene_io.validate(c.manifest().scene)
    spoon = scene.boundary[1]
    motion = Motion.from_keyframes(spoon.keyframe)
    import trimesh

    mesh = trimesh.load(ROOT / "examples/spoon/spoon.obj", force="mesh")
    drift = []
    for frame in c.frames():
        data = c.read_frame(frame)
        local = motion.pose(scene.frame_time(frame)).to_local(data["position"].astype(float))
        assert not mesh.contains(local).any(), frame
        drift.append(float(data["velocity"][:, 0].mean()))
    assert np.mean(drift[6:]) > 0  # dragging from t = 0.2 s


RESUME_SCENE = """
[scene]
fps = 20
frames = [1, 9]
domain = { min = [-0.1, -0.1, -0.1], max = [0.7, 0.5, 0.7] }

[fluid]
particle_radius = 0.025
surface_tension = { cohesion = 0.5, curvature = 0.5 }

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.6, 0.4, 0.15]

[[fluid.emitter]]
shape = "disk"
center = [0.45, 0.2, 0.45]
normal = [0.0, 0.0, -1.0]
radius = 0.05
speed = 1.0

[[boundary]]
name = "tank"
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.6, 0.4, 0.6]
inside = true

[[boundary]]
name = "paddle"
shape = "box"
min = [-0.04, -0.1, -0.1]
max = [0.04, 0.1, 0.1]
friction = 0.01
adhesion = 1.0

[[boundary.keyframe]]
time = 0.0
translation = [0.15, 0.2, 0.15]

[[boundary.keyframe]]
time = 0.4
translation = [0.3, 0.2, 0.15]
rotation_euler = [0.0, 0.0, 60.0]
"""


@pytest.mark.slow
def test_resume_after_sigkill_with_a_moving_obstacle_and_an_emitter_is_bitwise(tmp_path):
    """Killed (SIGKILL) after its checkpoint of frame 4, a bake with a keyframed paddle and an
    emitter resumes to the same bytes in every frame file as an uninterrupted bake: the paddle's
    pose comes from the time, the emitter's phase and the next id from the checkpoint. The
    manifest holds the paddle's pose per frame and boundary.npz its rest pose."""

    from harness import killed_and_resumed

    from baker.motion import Motion

    scene = tmp_path / "scene.toml"
    scene.write_text(RESUME_SCENE)
    ref, c = killed_and_resumed(scene, tmp_path, threads=2, kill_from=5, timeout=300)
    assert ref.frames() == list(range(1, 10))
    last = ref.read_frame(9)
    doc = scene_io.validate(ref.manifest().scene)
    emitted = len(build_nozzles(doc)[0].points) * build_nozzles(doc)[0].layers_by(0.4)
    assert emitted > 0 and len(np.unique(last["id"])) == len(last["id"])
    assert last["id"].max() >= emitted  # emitted ids come after the source's
    # Poses per frame in the manifest, equal to the keyframes'; boundary.npz in the rest pose.
    motion = Motion.from_keyframes(doc.boundary[1].keyframe)
    stats = c.manifest().frame_stats
    for f in ref.frames():
        pose = motion.pose(doc.frame_time(f))
        stored = stats[f"{f:04d}"]["poses"]["1"]
        np.testing.assert_allclose(stored["rotation"], pose.rotation, atol=1e-12)
        np.testing.assert_allclose(stored["translation"], pose.translation, atol=1e-12)
    b = c.read_boundary()
    paddle = b["position"][b["object"] == 1]
    assert np.abs(paddle).max() <= 0.1 + 1e-6


@pytest.mark.slow
def test_usd_colliders_move_with_their_keyframes(tmp_path):
    """`capilla export`: /Colliders/paddle carries a transform time-sampled at every frame that
    equals its keyframed pose there (world = R x + t); the static tank has none."""
    from conftest import run_capilla
    from pxr import Gf, Usd, UsdGeom

    from baker.motion import Motion, matrix

    scene = tmp_path / "scene.toml"
    scene.write_text(RESUME_SCENE.replace("frames = [1, 9]", "frames = [1, 5]"))
    cache = tmp_path / "cache"
    res = run_capilla("bake", str(scene), "--cache", str(cache), "--progress", "none")
    assert res.returncode == 0, res.stderr
    res = run_capilla("export", str(cache))
    assert res.returncode == 0, res.stderr
    stage = Usd.Stage.Open(str(cache / "fluid.usdc"))
    doc = scene_io.validate(scene_io.read_document(scene), scene)
    motion = Motion.from_keyframes(doc.boundary[1].keyframe)
    paddle = UsdGeom.Xformable(stage.GetPrimAtPath("/Colliders/paddle"))
    ops = paddle.GetOrderedXformOps()
    assert len(ops) == 1
    assert ops[0].GetTimeSamples() == [1.0, 2.0, 3.0, 4.0, 5.0]
    corner = np.array([0.04, 0.1, 0.1])
    for frame in range(1, 6):
        pose = motion.pose(doc.frame_time(frame))
        m = np.array(paddle.GetLocalTransformation(Usd.TimeCode(frame)))
        np.testing.assert_allclose(m.T, matrix(pose.rotation, pose.translation), atol=1e-12)
        moved = m.T @ np.r_[corner, 1.0]
        np.testing.assert_allclose(moved[:3], pose.apply(corner[None])[0], atol=1e-12)
        assert Gf.Matrix4d(m.tolist()) == paddle.GetLocalTransformation(Usd.TimeCode(frame))
    tank = UsdGeom.Xformable(stage.GetPrimAtPath("/Colliders/tank"))
    assert not tank.GetOrderedXformOps()


def test_one_keyframe_places_a_static_boundary():
    """A boundary with one keyframe (or keys that never change) is static, sampled where its pose
    puts it: the same particles as the same box given in world coordinates, and fluid placement
    keeps out of it there."""
    placed = dict(
        PADDLE,
        keyframe=[{"time": 0.0, "translation": [0.6, 0.2, 0.3], "rotation_euler": [0, 0, 90]}],
    )
    world = dict(PADDLE, min=[0.45, 0.15, 0.1], max=[0.75, 0.25, 0.5])
    world.pop("keyframe")
    a = build_boundary(bake_scene([placed]), SCENE_DIR)
    b = build_boundary(bake_scene([world]), SCENE_DIR)
    assert not a.moving and a.n_static == a.count == b.count
    key = lambda x: np.round(x, 9).tolist()  # noqa: E731
    assert sorted(map(key, a.position)) == sorted(map(key, b.position))
    sim = Simulation(bake_scene([dict(TANK, inside=True), placed]), SCENE_DIR)
    assert not np.all(np.abs(sim.state.x - [0.6, 0.2, 0.3]) < [0.15, 0.05, 0.2], axis=1).any()
    assert len(sim.state.x) > 0
