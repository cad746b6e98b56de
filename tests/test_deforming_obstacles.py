"""Deforming obstacles (baker/deforming.py, boundary.py, moving.py): the riding kernel against
NumPy, the resampling rule, the scene key's errors, walls rebuilt from the time alone, and bakes
of a flexing plate, a growing sphere and a closing hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from baker import deform_file, scene_io
from baker.boundary import build_boundary, sample_triangles
from baker.deforming import STRETCH, DeformingBody, ride
from baker.errors import SceneError
from baker.moving import Walls
from baker.solver import Simulation

# -- meshes and their animations ------------------------------------------------------------------


def slab(extents, centre, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed box mesh subdivided to edges of at most `edge` (vertices, faces)."""
    box = trimesh.creation.box(extents=extents)
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, edge)
    return np.asarray(v) + centre, np.asarray(f)


def strip_slab(length: float, width: float, thickness: float, step: float):
    """A closed slab centred at the origin, long in x: vertices only on its long edges (y = +-width
    / 2) every `step` along x, so that its top and bottom are strips of right triangles the
    sampler covers with its square lattice (vertices, faces wound outwards)."""
    xs = np.linspace(-length / 2, length / 2, int(np.ceil(length / step - 1e-9)) + 1)
    n = len(xs)
    corner = [(y, z) for y in (-width / 2, width / 2) for z in (-thickness / 2, thickness / 2)]
    v = np.array([[x, y, z] for y, z in corner for x in xs])  # block k = corner k, n each
    quads = []
    for i in range(n - 1):
        for k0, k1 in ((1, 3), (2, 0), (0, 1), (3, 2)):  # top, bottom, y-, y+ faces
            quads.append((k0 * n + i, k0 * n + i + 1, k1 * n + i + 1, k1 * n + i))
    quads.append((0, n, 3 * n, 2 * n))  # the two ends
    quads.append((n - 1, 3 * n - 1, 4 * n - 1, 2 * n - 1))
    f = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    return v, f


def write_body(folder: Path, name: str, rest, faces, times, poses) -> dict:
    """The rest mesh as PLY and its animation; the scene's boundary table for them."""
    trimesh.Trimesh(rest, faces, process=False).export(folder / f"{name}.ply")
    deform_file.save(folder / f"{name}.npz", times, np.stack(poses), faces)
    return {"name": name, "shape": "mesh", "path": f"{name}.ply", "deform": f"{name}.npz"}


def base_doc(r, fluid, boundary, domain, frames, fps=20, **extra) -> dict:
    return {
        "scene": {"fps": fps, "frames": [1, frames], "domain": domain},
        "fluid": {
            "particle_radius": r,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "source": fluid,
        },
        "boundary": boundary,
        **extra,
    }


def frames_of(sim: Simulation, on_step=None):
    """Step the simulation frame by frame; yields after each frame."""
    scene = sim.scene
    first, last = scene.scene.frames
    for frame in range(first + 1, last + 1):
        target = scene.frame_time(frame)
        while sim.state.t < target:
            st = sim.step(target)
            if on_step:
                on_step(sim, st)
        yield frame


# -- the kernel and the rule ----------------------------------------------------------------------


def ride_numpy(vertices, velocities, corners, tri, uw, share_start, share_tri, side):
    a, b, c = (vertices[corners[tri, k]] for k in range(3))
    va, vb, vc = (velocities[corners[tri, k]] for k in range(3))
    u, w = uw[:, :1], uw[:, 1:]
    x = a + u * (b - a) + w * (c - a)
    v = va + u * (vb - va) + w * (vc - va)
    t = vertices[corners]
    face = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True) + 1e-300
    n = np.zeros_like(x)
    for p in range(len(tri)):
        s = face[share_tri[share_start[p] : share_start[p + 1]]].sum(axis=0)
        n[p] = side * s / (np.linalg.norm(s) + 1e-300)
    return x, v, n


def sphere_body(spacing=0.025, radius=0.05, side=1.0):
    ico = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    times = np.array([0.0, 1.0])
    poses = np.stack([v, 2.0 * v])
    anim = deform_file.VertexAnimation(times, poses, f.astype(np.int64))
    return DeformingBody.build(0, v, f, anim, side, spacing)


def test_ride_matches_numpy():
    """Positions, velocities and normals of random lattice points on a randomly posed mesh."""
    rng = np.random.default_rng(3)
    body = sphere_body()
    s = body.sampling(body.rest_steps * 2)
    verts = body.rest + rng.normal(0, 0.005, body.rest.shape)
    vel = rng.normal(0, 1, body.rest.shape)
    got = tuple(np.empty((s.count, 3)) for _ in range(3))
    lattice = (body.corners, s.tri, s.uw, s.share_start, s.share_tri)
    ride((verts, vel), lattice, -1.0, got)
    for g, w in zip(got, ride_numpy(verts, vel, *lattice, -1.0), strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)


def test_rest_lattice_is_the_static_sampler():
    """At rest the deforming body's particles are the points sample_triangles gives the same mesh
    (the sampler is shared), with the same normals."""
    body = sphere_body()
    s = body.sampling(body.rest_steps)
    x, _, n = body.pose(0.0, s)
    want_x, want_n = sample_triangles(body.rest, body.corners, 0.025)
    assert len(x) == len(want_x)
    np.testing.assert_allclose(x, want_x, atol=1e-12)
    np.testing.assert_allclose(n, want_n, atol=1e-9)


def test_stretched_triangles_refine_by_halving():
    """The sphere at twice its radius: every lattice step back within STRETCH spacings, at most
    halved once per edge (steps at rest are at most one spacing); at rest the rest counts."""
    body = sphere_body()
    np.testing.assert_array_equal(body.steps_at(body.rest), body.rest_steps)
    steps = body.steps_at(2.0 * body.rest)
    assert np.all((steps == body.rest_steps) | (steps == 2 * body.rest_steps))
    assert (steps > body.rest_steps).any()
    t = 2.0 * body.rest[body.corners]
    for k, e in ((0, 1), (1, 2)):
        step = np.linalg.norm(t[:, e] - t[:, 0], axis=1) / steps[:, k]
        assert step.max() <= STRETCH * body.spacing * (1 + 1e-12)
    # Squeezed, a triangle keeps its rest lattice.
    np.testing.assert_array_equal(body.steps_at(0.5 * body.rest), body.rest_steps)


def test_speed_bound_covers_every_point():
    body = sphere_body()
    for t in (0.2, 0.7):
        s = body.sampling(body.steps_at(body.animation.pose(t)))
        _, v, _ = body.pose(t, s)
        assert np.linalg.norm(v, axis=1).max() <= body.max_speed(t - 0.01, t + 0.01) * (1 + 1e-12)
    assert body.max_speed(1.0, 2.0) == 0.0  # the pose holds after the last time


# -- scene keys and files -------------------------------------------------------------------------

FLUID = [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.1]}]
DOMAIN = {"min": [-0.3, -0.3, -0.3], "max": [0.5, 0.5, 0.5]}


def test_deform_key_errors():
    box = {"shape": "box", "min": [0, 0, 0], "max": [1, 1, 1], "deform": "a.npz"}
    with pytest.raises(SceneError, match="deform is for mesh boundaries only") as e:
        scene_io.validate(base_doc(0.05, FLUID, [box], DOMAIN, 2))
    assert e.value.key == "boundary[0]"
    both = {"shape": "mesh", "path": "a.ply", "deform": "a.npz", "keyframe": [{"time": 0.0}]}
    with pytest.raises(SceneError, match="deform and keyframe exclude each other"):
        scene_io.validate(base_doc(0.05, FLUID, [both], DOMAIN, 2))
    # Unset, the key stays out of the resolved scene (old caches keep their hash).
    mesh = {"shape": "mesh", "path": "a.ply"}
    plain = scene_io.validate(base_doc(0.05, FLUID, [mesh], DOMAIN, 2))
    assert "deform" not in scene_io.resolved_toml(plain)
    with_it = {"shape": "mesh", "path": "a.ply", "deform": "a.npz"}
    assert 'deform = "a.npz"' in scene_io.resolved_toml(
        scene_io.validate(base_doc(0.05, FLUID, [with_it], DOMAIN, 2))
    )


def test_animation_must_match_the_mesh(tmp_path):
    v, f = slab([0.2, 0.2, 0.05], [0.1, 0.1, 0.2], 0.05)
    entry = write_body(tmp_path, "plate", v, f, [0.0], [v])
    extra = np.concatenate([v, v[:1]])
    deform_file.save(tmp_path / "more.npz", [0.0], extra[None], f)
    for name, words in (("more.npz", "animates"), ("gone.npz", "no such file")):
        doc = base_doc(0.025, FLUID, [dict(entry, deform=name)], DOMAIN, 2)
        with pytest.raises(SceneError, match=words) as e:
            build_boundary(scene_io.validate(doc), tmp_path)
        assert e.value.key == "boundary[0].deform"
    build_boundary(scene_io.validate(base_doc(0.025, FLUID, [entry], DOMAIN, 2)), tmp_path)


def test_walls_rebuilt_from_the_time_equal_the_walls_moved_there(tmp_path):
    """Walls made at time t (a resume) hold the same bits as walls moved step by step to t,
    through resampling of the growing sphere; the wetness points keep boundary.npz's count."""
    r = 0.0125
    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    v = np.asarray(ico.vertices) + 0.2
    entry = write_body(tmp_path, "ball", v, ico.faces, [0.0, 1.0], [v, 2 * (v - 0.2) + 0.2])
    tank = {"shape": "box", "min": [0, 0, 0], "max": [0.4, 0.4, 0.4], "inside": True}
    scene = scene_io.validate(base_doc(r, FLUID, [tank, entry], DOMAIN, 2))
    b = build_boundary(scene, tmp_path)
    walls = Walls(b, 1000.0, scene.support_radius, 0.0)
    counts = set()
    for t in np.linspace(0.0, 1.0, 41)[1:]:
        walls.move_to(float(t))
        counts.add(walls.count)
        assert len(walls.x) == b.count
    assert len(counts) > 2  # resampled on the way
    fresh = Walls(b, 1000.0, scene.support_radius, 1.0)
    for name in ("world", "normal", "v", "psi"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(walls, name), err_msg=name)
    np.testing.assert_array_equal(fresh.moving_grid.order, walls.moving_grid.order)


def test_a_fast_deforming_body_bounds_the_step(tmp_path):
    """The CFL rule holds for a deforming body: a sphere whose vertices move at 5 m/s with dt_max
    far above the bound takes steps in which none of its points moves more than cfl h."""
    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    v = np.asarray(ico.vertices) + 0.2
    grown = 2 * (v - 0.2) + 0.2  # 5 cm further out in 10 ms: 5 m/s at every vertex
    ball = write_body(tmp_path, "ball", v, ico.faces, [0.0, 0.01], [v, grown])
    doc = base_doc(0.0125, FLUID, [ball], DOMAIN, 2, time_step={"dt_max": 0.05})
    sim = Simulation(scene_io.validate(doc), tmp_path)
    speed = sim.walls.max_speed(0.0, 0.01)
    assert speed == pytest.approx(5.0, rel=1e-9)
    cfl_step = sim.scene.time_step.cfl * sim.scene.support_radius
    before = sim.walls.world.copy()
    st = sim.step(0.05)
    assert st.v_max >= speed and st.dt * speed <= cfl_step * (1 + 1e-9)
    moved = np.linalg.norm(sim.walls.world - before, axis=1).max()  # no resampling yet
    assert len(sim.walls.world) == len(before) and moved <= cfl_step * (1 + 1e-9)


# -- a flexing plate ------------------------------------------------------------------------------

R_PLATE = 0.02  # coarse: 2 particle layers of the plate's thickness
WAVE = {"amplitude": 0.025, "wavelength": 0.4, "frequency": 2.0, "ramp": 0.1}
PLATE_Z = 0.08  # the plate's mid-plane at rest


def plate_heave(x: np.ndarray, t: float) -> np.ndarray:
    """The plate's travelling wave (+x) at x and t, ramped in over its first 0.1 s."""
    k, om = 2 * np.pi / WAVE["wavelength"], 2 * np.pi * WAVE["frequency"]
    return WAVE["amplitude"] * np.sin(k * x - om * t) * min(t / WAVE["ramp"], 1.0)


def plate_scene(folder: Path, frames: int) -> dict:
    """A plate 0.7 x 0.32 x 0.05 m across a tank 0.8 x 0.32 m wide (whole spacings: the fluid does
    not slosh across), under fluid to 0.3 m, its vertices heaving with a travelling wave (20 poses
    a second, linear between)."""
    v, f = slab([0.7, 0.32, 0.05], [0.4, 0.16, PLATE_Z], 0.03)
    times = np.linspace(0.0, 0.6, 61)
    poses = [v + np.stack([0 * v[:, 0], 0 * v[:, 0], plate_heave(v[:, 0], t)], 1) for t in times]
    plate = write_body(folder, "plate", v, f, times, poses)
    tank = {"name": "tank", "shape": "box", "min": [0, 0, 0], "max": [0.8, 0.32, 0.4]}
    fluid = [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.8, 0.32, 0.3]}]
    domain = {"min": [-0.05, -0.05, -0.05], "max": [0.85, 0.37, 0.45]}
    return base_doc(R_PLATE, fluid, [dict(tank, inside=True), plate], domain, frames)


@pytest.mark.slow
def test_flexing_plate_keeps_the_fluid_out_and_pushes_it_along(tmp_path, one_thread):
    """A travelling wave along a plate under a layer of fluid (r = 2 cm, 0.6 s): no fluid particle
    is ever inside the posed plate or crosses its mid-surface within its extent, and the fluid
    gains momentum in the wave's direction (+x; the streaming of a waving sheet, Taylor 1951),
    more than across it."""
    sim = Simulation(scene_io.validate(plate_scene(tmp_path, 13)), tmp_path)
    body = sim.walls.deforming[0][0]
    assert len(sim.state.x) > 250
    seen = {"inside": 0, "through": set()}
    side_of: dict[int, float] = {}

    def check(sim, st):
        x, t = sim.state.x, sim.state.t
        posed = trimesh.Trimesh(body.animation.pose(t), body.corners, process=False)
        seen["inside"] = max(seen["inside"], int(posed.contains(x).sum()))
        over = (x[:, 0] > 0.05) & (x[:, 0] < 0.75)  # the plate's extent along the tank
        side = np.sign(x[:, 2] - PLATE_Z - plate_heave(x[:, 0], t))
        for i, s, o in zip(sim.state.ids.tolist(), side.tolist(), over.tolist(), strict=True):
            if o and side_of.get(i, s) != s:
                seen["through"].add(i)
            if o:
                side_of[i] = s
            else:
                side_of.pop(i, None)

    along, across = [], []
    for _ in frames_of(sim, check):
        if sim.state.t > 2 * WAVE["ramp"] + 1e-9:  # the start's settling has passed
            along.append(sim.state.v[:, 0].mean())
            across.append(abs(sim.state.v[:, 1].mean()))
    assert seen["inside"] == 0
    assert not seen["through"]
    assert min(along) > 0
    assert np.mean(along) > 5 * np.mean(across)


@pytest.mark.slow
def test_flexing_plate_resumes_bitwise_after_sigkill(tmp_path):
    """Killed (SIGKILL) after its checkpoint of frame 3, the plate's bake resumes to the same
    bytes in every frame as an uninterrupted bake: the plate's particles are a function of the
    time (their lattice too), the fluid's state comes from the checkpoint."""
    import json

    from harness import killed_and_resumed

    doc = plate_scene(tmp_path, 6)
    doc["output"] = {"checkpoint_every": 1}
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(doc))
    ref, c = killed_and_resumed(scene, tmp_path, threads=1, kill_from=4, timeout=120)
    assert ref.frames() == list(range(1, 7))
    assert (c.root / "input" / "plate.npz").is_file()  # the animation travels with the cache


# -- a growing sphere -----------------------------------------------------------------------------


@pytest.mark.slow
def test_growing_sphere_raises_the_level_by_its_volume(tmp_path, one_thread):
    """A sphere of radius R = 5 cm under 30 cm of fluid in a tank 36 cm square (r = 1.25 cm)
    grows to 2R over 0.5 s once the fluid has settled: the fluid above a plane over the grown
    sphere gains the volume the sphere gained, which is the level's rise times the tank's area.

    The volume is the sphere's as the fluid sees it: fluid rests one spacing s from a wall's
    particles (boundary.py, WALL_GAP) and each particle stands for s^3 of fluid, so every solid
    reaches s / 2 beyond its mesh, here 4/3 pi ((2R + s/2)^3 - (R + s/2)^3); within 5 % (the
    tolerance the feature was asked for). The mesh's own gain, 28/3 pi R^3, is 26 % below
    it at this size."""
    r, radius, side = 0.0125, 0.05, 0.36
    centre = np.array([side / 2, side / 2, 0.12])
    ico = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    v = np.asarray(ico.vertices)
    times = np.linspace(0.25, 0.75, 11)  # held until the fluid has settled from its lattice
    poses = [v * (1 + (t - 0.25) / 0.5) + centre for t in times]
    ball = write_body(tmp_path, "ball", v + centre, ico.faces, times, poses)
    tank = {"shape": "box", "min": [0, 0, 0], "max": [side, side, 0.5], "inside": True}
    fluid = [{"shape": "box", "min": [0, 0, 0], "max": [side, side, 0.3]}]
    domain = {"min": [-0.05] * 3, "max": [side + 0.05, side + 0.05, 0.55]}
    sim = Simulation(scene_io.validate(base_doc(r, fluid, [tank, ball], domain, 21)), tmp_path)
    plane = 0.25  # over the grown sphere (top at 0.22 m), under the surface's troughs
    above = {}
    for frame in frames_of(sim):
        above[frame] = int((sim.state.x[:, 2] > plane).sum())
    assert not sim.state.removed
    gained = (above[21] - above[6]) * sim.mass / sim.rho0  # frame 6: t = 0.25 s, settled
    s = sim.scene.spacing
    want = 4 / 3 * np.pi * ((2 * radius + s / 2) ** 3 - (radius + s / 2) ** 3)
    assert gained == pytest.approx(want, rel=0.05)


# -- a closing hand -------------------------------------------------------------------------------


def hinge(rest: np.ndarray, theta: float, half_width: float) -> np.ndarray:
    """The flat slab (long in x) folded up at x = 0: each board turned by theta about the y axis,
    tips up, and the hinge between x = -half_width and half_width bent through the angles in
    between (its outer face stretches, its inner face squeezes)."""
    phi = theta * np.clip(rest[:, 0] / half_width, -1.0, 1.0)
    x, z = rest[:, 0], rest[:, 2]
    return np.stack(
        [x * np.cos(phi) - z * np.sin(phi), rest[:, 1], x * np.sin(phi) + z * np.cos(phi)], 1
    )


@pytest.mark.slow
def test_closing_hand_squeezes_a_drop_out_sideways(tmp_path, one_thread):
    """Two boards 0.25 m long and 0.16 m wide joined by a bending hinge (one mesh, flat at rest)
    close from 30 to 70 degrees each over 0.4 s on a ball of fluid (R = 6 cm, r = 7.5 mm, no
    gravity): no particle is ever inside the solid, none is lost or made (the mass is kept), the
    hinge's stretched face is resampled, and the fluid leaves between the boards sideways (along
    the hinge), past their edges."""
    r, width, radius, half_width = 0.0075, 0.16, 0.06, 0.05
    rest, faces = strip_slab(0.5, width, 4 * r, 2 * r)
    times = np.linspace(0.0, 0.6, 31)
    angle = np.radians(30.0 + 40.0 * np.clip((times - 0.1) / 0.4, 0.0, 1.0))
    hand = write_body(
        tmp_path, "hand", rest, faces, times, [hinge(rest, a, half_width) for a in angle]
    )
    ball = {
        "shape": "sphere",
        "center": [0.0, 0.0, 2 * r + 1.05 * radius / np.cos(angle[0])],
        "radius": radius,
    }
    domain = {"min": [-0.4, -0.4, -0.3], "max": [0.4, 0.4, 0.5]}
    doc = base_doc(r, [ball], [hand], domain, 13)
    doc["scene"]["gravity"] = [0.0, 0.0, 0.0]
    sim = Simulation(scene_io.validate(doc), tmp_path)
    body = sim.walls.deforming[0][0]
    n, counts, inside = len(sim.state.x), {sim.walls.count}, []

    def check(sim, st):
        posed = trimesh.Trimesh(body.animation.pose(sim.state.t), body.corners, process=False)
        inside.append(int(posed.contains(sim.state.x).sum()))
        counts.add(sim.walls.count)

    for _ in frames_of(sim, check):
        assert len(sim.state.x) == n and sim.state.removed == 0
    assert n > 200 and max(inside) == 0
    assert len(counts) > 1  # resampled while it closed
    out = np.abs(sim.state.x[:, 1]) > width / 2
    assert out.mean() > 0.25
