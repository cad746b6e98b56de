"""Emitters that move (keyframed disks) and mesh emitters (baker/emitters.py,
baker/mesh_emitters.py): the trail a sweeping nozzle lays, the clean rule of a turning one, the
time-step rule, a mesh emitter's rate, the errors naming their keys, the resolved scene of old
scenes, and a bitwise resume after a kill."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from baker import emitters, scene_io
from baker.errors import SceneError
from baker.mesh_emitters import CLEAR
from baker.solver import Simulation

R = 0.005  # particle radius of the bakes here: s = 1 cm, h = 2 cm
S, H = 2 * R, 4 * R


def disk(**keys) -> dict:
    e = {"shape": "disk", "center": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, -1.0]}
    e.update(radius=0.015, speed=1.0)
    e.update(keys)
    return e


def moving(t0: float, p0, t1: float, p1, turn1=(0.0, 0.0, 0.0)) -> list[dict]:
    return [
        {"time": t0, "translation": list(p0)},
        {"time": t1, "translation": list(p1), "rotation_euler": list(turn1)},
    ]


def scene_of(emitter: list[dict], boundary=(), frames=(0, 10), fps=20.0, gravity=None, **fluid):
    doc = {
        "scene": {
            **({} if gravity is None else {"gravity": list(gravity)}),
            "fps": fps,
            "frames": list(frames),
            "domain": {"min": [-0.4, -0.2, -0.3], "max": [0.5, 0.2, 0.3]},
        },
        "fluid": {"particle_radius": R, "emitter": emitter, **fluid},
        "boundary": list(boundary),
    }
    return scene_io.validate(doc, "scene.toml")


def run_to(sim: Simulation, t: float, each_step=None) -> None:
    while sim.state.t < t:
        sim.step(t)
        if each_step is not None:
            each_step(sim)


# -- a sweeping nozzle ---------------------------------------------------------------------------

SWEEP_U, SWEEP_END = 0.6, 0.5  # m/s along +x, s (the flow stops; the nozzle goes on to 0.6 s)


def test_a_sweeping_nozzle_lays_a_trail_as_long_as_its_path():
    """A nozzle 10 cm above a floor, pointing down at 1 m/s, sweeps along +x at 0.6 m/s for
    0.5 s. Its fluid leaves with the nozzle's velocity, so in flight every layer stays under the
    nozzle one spacing from the next (the lattice stays clean: no two particles of the upper half
    of the column under the nozzle nearer than 0.9 s; the lower half meets what has landed), and
    lands U t_fall ahead of where it left (t_fall the same for every layer: 74 ms down to 1.5 s
    above the floor). Where a layer lands (the median x of its particles when each first comes
    within 1.5 s of the floor) therefore follows the path: the trail between the first and the
    last five layers is as long as the path between their emission times, within one spacing
    (the lattice's resolution of where a particle lands: the layers' landing spots scatter by
    1-2 mm, one by 13 mm; measured 2026-12-22, a 27.06 cm trail for 27.0 cm of path), and each of
    those layers lands U t_fall = 4.4 cm ahead, within one spacing."""
    path = moving(0.0, (-0.15, 0.0, 0.1), 0.6, (-0.15 + 0.6 * SWEEP_U, 0.0, 0.1))
    floor = {"name": "floor", "shape": "box", "min": [-0.4, -0.2, -0.3], "max": [0.5, 0.2, 0.0]}
    floor["friction"] = 0.01  # sticky: what lands stays, so later layers land on the bare floor
    tension = {"cohesion": 0.0, "curvature": 0.0}  # a kinematic check: no beading up
    scene = scene_of(
        [disk(end=SWEEP_END, keyframe=path)], [floor], (0, 16), surface_tension=tension
    )
    sim = Simulation(scene, Path("."))
    nz = sim.nozzles[0]
    layer = len(nz.points)
    landed: dict[int, float] = {}
    closest = [math.inf]

    def watch(sim):
        st = sim.state
        for i in np.flatnonzero(st.x[:, 2] < 1.5 * S):
            landed.setdefault(int(st.ids[i]), float(st.x[i, 0]))
        # The falling column: under the nozzle (what splashes off the floor flies ahead of it),
        # the upper half of the fall (the lower half meets the fluid that has landed).
        under = np.abs(st.x[:, 0] - (-0.15 + SWEEP_U * st.t)) <= nz.reach
        flying = st.x[under & (st.x[:, 2] > 0.05)]
        if len(flying) > 1:
            d, _ = cKDTree(flying).query(flying, k=2)
            closest[0] = min(closest[0], float(d[:, 1].min()))

    run_to(sim, 0.8, watch)
    assert closest[0] > 0.9 * S, closest[0] / S
    n_layers = nz.layers_by(SWEEP_END)
    assert sim.state.next_id == n_layers * layer == 450
    ids = np.array(sorted(landed))
    assert len(ids) > 0.95 * sim.state.next_id
    k = ids // layer
    x = np.array([landed[i] for i in ids])
    spot = np.array([np.median(x[k == q]) for q in range(n_layers)])
    left = np.array([-0.15 + SWEEP_U * nz.layer_time(q) for q in range(n_layers)])
    first, last = slice(0, 5), slice(n_layers - 5, n_layers)
    trail = np.median(spot[last]) - np.median(spot[first])
    travelled = np.median(left[last]) - np.median(left[first])
    assert travelled == pytest.approx(0.27, abs=1e-9)
    assert abs(trail - travelled) < S, (trail, travelled)
    drop = 0.1 - 1.5 * S  # to where a landing is seen
    fall = (-1.0 + math.sqrt(1.0 + 2 * 9.81 * drop)) / 9.81  # from 1 m/s down: 74 ms
    ends = np.r_[spot[first] - left[first], spot[last] - left[last]]
    np.testing.assert_allclose(ends, SWEEP_U * fall, atol=S)


def test_the_fluid_leaves_with_the_nozzle_velocity_at_the_pose_of_its_time():
    """emit(): a layer due at t_k sits where the nozzle's pose at t_k put it, moved on by its
    velocity (speed along the posed normal plus the rigid velocity at its node) to the step's
    end; a nozzle turning about z at 1 rad/s while it moves."""
    keys = moving(0.0, (0.0, 0.0, 0.1), 1.0, (0.2, 0.1, 0.1), (0.0, 0.0, math.degrees(1.0)))
    scene = scene_of([disk(normal=[1.0, 0.0, -1.0], keyframe=keys)])
    nz = emitters.build_nozzles(scene)[0]
    new = emitters.emit((nz,), (3,), 0.0485)  # layer 3 leaves at 0.035 s, 4 at 0.045 s
    assert new.done == (5,)
    tk = nz.layer_time(4)
    pose = nz.motion.pose(tk)
    points = pose.apply(nz.local[0])
    n = pose.rotation @ np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)
    rigid = nz.motion.point_velocity(tk, points, pose)
    v = 1.0 * n + rigid
    p = len(nz.points)
    np.testing.assert_allclose(new.v[p:], v, atol=1e-12)
    np.testing.assert_allclose(new.x[p:], points + (0.0485 - tk) * v, atol=1e-12)
    # The rigid part: the translation's 0.2 m/s plus omega x (p - origin) about z.
    np.testing.assert_allclose(rigid[:, 2], 0.0, atol=1e-12)
    assert np.abs(rigid[:, :2] - [0.2, 0.1]).max() > 0.01
    np.testing.assert_array_equal(new.emitter, 0)


def test_the_spout_moves_with_the_nozzle():
    """in_spout at time t: the spout is the posed nozzle's (h ahead of its posed plane, within its
    reach of its posed axis), and holds its fluid at the flow speed along the posed normal plus
    the nozzle's rigid velocity where the fluid lies; after the last key the nozzle stands and
    only the flow is left."""
    keys = moving(0.0, (0.0, 0.0, 0.1), 0.5, (0.1, 0.0, 0.1), (0.0, 0.0, 90.0))
    nz = emitters.build_nozzles(scene_of([disk(normal=[1.0, 0.0, 0.0], keyframe=keys)]))[0]
    t = 0.25
    _, n, c, pose = nz.posed(t)
    np.testing.assert_allclose(n, [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0], atol=1e-12)
    np.testing.assert_allclose(c, [0.05, 0.0, 0.1], atol=1e-12)
    x = c + np.array([0.5 * H * n, 1.5 * H * n, -0.5 * H * n, [0.0, 0.0, 0.5 * H]])
    held, v = emitters.in_spout((nz,), x, t)
    np.testing.assert_array_equal(held, [True, False, False, True])
    rigid = nz.motion.point_velocity(t, x[held], pose)
    np.testing.assert_allclose(v[held], 1.0 * n + rigid, atol=1e-12)
    assert np.linalg.norm(rigid[0] - [0.2, 0.0, 0.0]) > 0.01  # it turns: not the origin's alone
    _, v_after = emitters.in_spout((nz,), nz.posed(0.6)[2][None], 0.6)
    np.testing.assert_allclose(v_after[0], 1.0 * nz.posed(0.6)[1], atol=1e-12)


def test_a_moving_nozzle_lays_the_same_fluid_whatever_the_steps():
    """Carried ballistically, the layers of a nozzle that moves and turns end at the same places
    after an even and a ragged sequence of steps (each layer from the pose of its own time), to
    rounding."""
    keys = moving(0.0, (-0.1, 0.0, 0.1), 0.5, (0.1, 0.05, 0.1), (20.0, 0.0, 45.0))
    nozzles = emitters.build_nozzles(scene_of([disk(radius=0.02, speed=1.3, keyframe=keys)]))

    def run(steps):
        x, v, done, t = np.zeros((0, 3)), np.zeros((0, 3)), (0,), 0.0
        for dt in steps:
            t += dt
            x = x + dt * v
            new = emitters.emit(nozzles, done, t, x)
            x, v, done = np.concatenate([x, new.x]), np.concatenate([v, new.v]), new.done
        return x, done

    even = run(np.full(100, 0.005))
    ragged = run(np.random.default_rng(3).permutation(np.r_[np.full(50, 0.002), np.full(40, 0.01)]))
    assert even[1] == ragged[1] == (nozzles[0].layers_by(0.5),)
    assert len(even[0]) == even[1][0] * len(nozzles[0].points)  # nothing left out
    np.testing.assert_allclose(even[0], ragged[0], atol=1e-12)


def test_a_nozzle_that_plunges_into_its_own_stream_keeps_its_lattice_clean():
    """A nozzle pouring down at 0.5 m/s stands still for 0.1 s, then plunges down at 2 m/s for
    0.1 s: faster than the fluid it laid, so it catches up with it and new layers would fall on
    old ones. With the fluid carried ballistically (no forces), every particle emitted lies at
    least CLEAN spacings from all fluid when it is laid, the layers that would overlap are left
    out, and a still nozzle drops none."""
    plunge = [
        {"time": 0.0, "translation": [0.0, 0.0, 0.25]},
        {"time": 0.1, "translation": [0.0, 0.0, 0.25]},
        {"time": 0.2, "translation": [0.0, 0.0, 0.05]},
    ]
    turning = emitters.build_nozzles(scene_of([disk(radius=0.03, speed=0.5, keyframe=plunge)]))
    still = emitters.build_nozzles(scene_of([disk(radius=0.03, speed=0.5)]))
    gap = emitters.CLEAN * S
    counts = []
    for nozzles in (turning, still):
        x, v, done, t, nearest = np.zeros((0, 3)), np.zeros((0, 3)), (0,), 0.0, math.inf
        for _ in range(100):
            t += 0.0025
            x = x + 0.0025 * v
            new = emitters.emit(nozzles, done, t, x)
            if len(new.x) and len(x):
                nearest = min(nearest, float(cKDTree(x).query(new.x)[0].min()))
            if len(new.x) > 1:
                d, _ = cKDTree(new.x).query(new.x, k=2)
                nearest = min(nearest, float(d[:, 1].min()))
            x, v, done = np.concatenate([x, new.x]), np.concatenate([v, new.v]), new.done
        assert nearest >= gap * (1 - 1e-12)
        counts.append((len(x), done[0] * len(nozzles[0].points)))
    (laid, due), (still_laid, still_due) = counts
    assert still_laid == still_due and due == still_due
    assert laid < due


def test_a_moving_nozzle_moves_at_most_cfl_h_a_step_while_it_emits():
    """The nozzle's node speed counts in the CFL bound while it emits (and not after its end):
    with fluid slower than it, each step moves the nozzle at most time_step.cfl h."""
    u = 3.0  # m/s, faster than the 1 m/s flow
    keys = moving(0.0, (-0.3, 0.0, 0.1), 0.2, (-0.3 + 0.2 * u, 0.0, 0.1))
    scene = scene_of([disk(end=0.1, keyframe=keys)], surface_tension={"cohesion": 0.0})
    sim = Simulation(scene, Path("."))
    nz = sim.nozzles[0]
    assert emitters.max_speed(sim.nozzles, 0.0, 0.01) == pytest.approx(u)
    assert emitters.max_speed(sim.nozzles, 0.1, 0.11) == 0.0  # the flow has stopped
    steps = []
    while sim.state.t < 0.1:
        steps.append(sim.step(0.1))
    bound = scene.time_step.cfl * H
    assert all(s.dt * u <= bound * (1 + 1e-9) for s in steps)
    assert steps[0].v_max == pytest.approx(u)  # no fluid yet: the nozzle's speed sets the step
    assert sim.state.next_id == nz.layers_by(0.1) * len(nz.points)


# -- mesh emitters -------------------------------------------------------------------------------


@pytest.fixture
def ball(tmp_path) -> Path:
    """A watertight ball of radius 3 cm (93 lattice sites at s = 1 cm), in tmp_path."""
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(tmp_path / "ball.ply")
    return tmp_path


def mesh(rate: float, **keys) -> dict:
    return {"shape": "mesh", "path": "ball.ply", "rate": rate, **keys}


def test_a_mesh_emitter_pours_its_rate(ball):
    """A ball emitter 8 cm above a floor pours 4e-4 m^3/s (400 particles a second, more than
    four times its own 93 sites) for 1 s while it moves sideways at 5 cm/s: its fluid must flow
    out for the next to enter. The volume emitted (particles times (2r)^3) follows rate x time
    within 5 % at every frame; new particles lie on free sites (none nearer than CLEAR spacings
    to fluid when laid) and leave at the emitter's velocity plus its own motion."""
    rate, drift = 4e-4, np.array([0.05, 0.0, 0.0])
    keys = moving(0.0, (0.0, 0.0, 0.08), 1.0, tuple(drift + [0.0, 0.0, 0.08]))
    floor = {"name": "floor", "shape": "box", "min": [-0.4, -0.2, -0.3], "max": [0.5, 0.2, 0.0]}
    e = mesh(rate, velocity=[0.0, 0.0, -0.3], keyframe=keys, color=[1.0, 0.0, 0.0])
    scene = scene_of([e], [floor], (0, 10), fps=10.0)
    sim = Simulation(scene, ball)
    nearest = [math.inf]

    def watch(sim):
        st = sim.state
        new = st.ids >= watch.before
        if new.any() and (~new).any():
            d, _ = cKDTree(st.x[~new]).query(st.x[new])
            nearest[0] = min(nearest[0], float(d.min()))
        np.testing.assert_allclose(st.v[new], np.broadcast_to([0.05, 0, -0.3], st.v[new].shape))
        watch.before = st.next_id

    watch.before = 0
    for frame in range(1, 11):
        t = scene.frame_time(frame)
        run_to(sim, t, watch)
        volume = sim.state.next_id * S**3
        assert volume == pytest.approx(rate * t, rel=0.05), (frame, volume / (rate * t))
    assert nearest[0] >= CLEAR * S * (1 - 1e-9)
    assert np.all(sim.state.source == 0)


def test_a_full_mesh_emitter_stops_where_its_sites_are_taken(ball):
    """Without gravity or velocity nothing leaves the ball: it fills its 93 sites and stops,
    though more is due; the count laid is the phase the checkpoint keeps."""
    still = {"cohesion": 0.0, "curvature": 0.0}  # and no force that moves a lattice at rest
    scene = scene_of(
        [mesh(4e-4, end=0.4)], frames=(0, 5), fps=10.0, gravity=(0, 0, 0), surface_tension=still
    )
    sim = Simulation(scene, ball)
    inflow = sim.nozzles[0]
    run_to(sim, 0.1)
    assert sim.state.emitted == (40,) and sim.state.next_id == 40
    run_to(sim, 0.5)
    assert inflow.count_by(0.5) == 160  # due by its end at 0.4 s
    assert sim.state.next_id == sim.state.emitted[0] == len(inflow.sites) == 93


# -- errors and the resolved scene --------------------------------------------------------------


@pytest.mark.parametrize(
    "keys, key, needle",
    [
        ({"rate": 0.0}, "fluid.emitter[0].rate", "greater than 0"),
        ({"rate": -1e-3}, "fluid.emitter[0].rate", "greater than 0"),
        ({"end": 0.0}, "fluid.emitter[0].end", "must be after start"),
        (
            {"keyframe": [{"time": 0.5}, {"time": 0.2}]},
            "fluid.emitter[0].keyframe",
            "increasing time",
        ),
    ],
)
def test_bad_mesh_emitter_keys_name_the_key(keys, key, needle):
    with pytest.raises(SceneError) as err:
        scene_of([mesh(**{"rate": 1e-4, **keys})])
    assert err.value.key == key and needle in str(err.value)


def test_a_keyframe_list_out_of_order_names_the_disk_emitter_key():
    with pytest.raises(SceneError) as err:
        scene_of([disk(keyframe=[{"time": 0.5}, {"time": 0.5}])])
    assert err.value.key == "fluid.emitter[0].keyframe"


def open_box() -> trimesh.Trimesh:
    """A 10 cm box without its top (two triangles left out): not watertight."""
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    up = box.face_normals[:, 2] > 0.5
    return trimesh.Trimesh(box.vertices, box.faces[~up], process=False)


@pytest.mark.parametrize(
    "make, key, needle",
    [
        (
            lambda: open_box(),
            "fluid.emitter[0].path",
            "not watertight",
        ),
        (
            lambda: trimesh.creation.icosphere(radius=0.004),
            "fluid.emitter[0].path",
            "no node of the particle lattice",
        ),
        (
            lambda: trimesh.creation.icosphere(radius=0.03).apply_translation([2.0, 0, 0]),
            "fluid.emitter[0]",
            "outside scene.domain",
        ),
    ],
    ids=["open", "thinner than a particle", "outside the domain"],
)
def test_a_bad_emitter_mesh_names_the_key(tmp_path, make, key, needle):
    make().export(tmp_path / "ball.ply")
    scene = scene_of([mesh(1e-4)])
    with pytest.raises(SceneError) as err:
        emitters.build_emitters(scene, tmp_path)
    assert err.value.key == key and needle in str(err.value), str(err.value)


def test_a_bad_emitter_mesh_is_exit_2_from_the_command(tmp_path):
    from conftest import run_capilla

    open_box().export(tmp_path / "open.ply")
    (tmp_path / "scene.toml").write_text(
        '[fluid]\nparticle_radius = 0.02\n[[fluid.emitter]]\nshape = "mesh"\n'
        'path = "open.ply"\nrate = 0.001\n'
    )
    res = run_capilla("bake", str(tmp_path / "scene.toml"), "--progress", "none")
    assert res.returncode == 2, res.stderr
    assert "fluid.emitter[0].path:" in res.stderr and "not watertight" in res.stderr
    assert "Traceback" not in res.stderr


def test_a_still_disk_emitter_resolves_as_before_it_could_move():
    """No keyframe list in the resolved scene of a disk emitter without keys (the scene hash of
    caches baked before emitters moved, and their --resume, stay); a moving one keeps its keys."""
    still = scene_io.resolved_toml(scene_of([disk()]))
    assert "keyframe" not in still
    keys = moving(0.0, (0.0, 0.0, 0.1), 1.0, (0.1, 0.0, 0.1))
    assert "keyframe" in scene_io.resolved_toml(scene_of([disk(keyframe=keys)]))
    doc = scene_of([disk(keyframe=keys), mesh(1e-4)]).model_dump(mode="json")
    again = scene_io.validate(doc, "scene.toml")
    assert scene_io.resolved_toml(again) == scene_io.resolved_toml(scene_io.validate(doc))


# -- resume --------------------------------------------------------------------------------------

RESUME_SCENE = """
[scene]
fps = 20
frames = [1, 6]
domain = { min = [-0.3, -0.2, -0.2], max = [0.3, 0.2, 0.3] }

[fluid]
particle_radius = 0.01

[[fluid.emitter]]
shape = "disk"
center = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, -1.0]
radius = 0.03
speed = 1.0
[[fluid.emitter.keyframe]]
time = 0.0
translation = [-0.15, 0.0, 0.15]
[[fluid.emitter.keyframe]]
time = 0.4
translation = [0.1, 0.0, 0.15]
rotation_euler = [30.0, 0.0, 0.0]

[[fluid.emitter]]
shape = "mesh"
path = "ball.ply"
rate = 0.0005
velocity = [0.0, 0.0, -0.2]
[[fluid.emitter.keyframe]]
time = 0.0
translation = [0.1, 0.0, 0.1]
[[fluid.emitter.keyframe]]
time = 0.4
translation = [-0.1, 0.0, 0.1]

[[boundary]]
shape = "box"
min = [-0.3, -0.2, -0.2]
max = [0.3, 0.2, 0.0]
"""


@pytest.mark.slow
def test_resume_after_a_kill_with_moving_and_mesh_emitters_is_bitwise(tmp_path):
    """Killed (SIGKILL) after its checkpoint of frame 3, a bake with a moving disk and a moving
    mesh emitter resumes to the same bytes in every frame as an uninterrupted bake: the poses
    come from the time, each emitter's phase (layers, particles) from the checkpoint, the free
    sites from the fluid's positions."""

    from harness import killed_and_resumed

    trimesh.creation.icosphere(subdivisions=2, radius=0.05).export(tmp_path / "ball.ply")
    scene = tmp_path / "scene.toml"
    scene.write_text(RESUME_SCENE)
    ref, c = killed_and_resumed(scene, tmp_path, threads=1, kill_from=4, timeout=120)
    assert ref.frames() == list(range(1, 7))
    last = ref.read_frame(6)
    assert set(np.unique(last["source"]).tolist()) == {0, 1}
    assert len(np.unique(last["id"])) == len(last["id"])
