"""Disk emitters (baker/emitters.py): the layer lattice, the layer schedule, exact spacing whatever
the steps, and the scene errors."""

import math
from pathlib import Path

import numpy as np
import pytest

from baker import scene_io
from baker.emitters import build_nozzles, disk_offsets, emit, emitted_particles, plane_basis
from baker.errors import SceneError


def scene_with(**emitter):
    e = {"shape": "disk", "center": [0.0, 0.0, 1.0], "normal": [0.0, 0.0, -1.0]}
    e.update(radius=0.15, speed=1.0)
    e.update(emitter)
    doc = {
        "scene": {"fps": 10, "frames": [1, 11], "domain": {"min": [-1, -1, 0], "max": [1, 1, 2]}},
        "fluid": {"particle_radius": 0.025, "emitter": [e]},
    }
    return scene_io.validate(doc, "scene.toml")


def test_disk_layer_is_whole_rings_nearest_the_area():
    s = 0.05
    off = disk_offsets(3 * s, s)
    assert len(off) == 29  # 9 pi = 28.3
    np.testing.assert_allclose(off.sum(axis=0), 0, atol=1e-12)  # square-symmetric
    assert np.linalg.norm(off, axis=1).max() <= 3 * s + 1e-12
    assert len(disk_offsets(0.4 * s, s)) == 1
    assert len(disk_offsets(1.25 * s, s)) == 5  # 4.9
    for radius in np.linspace(3, 8, 11) * s:
        area = math.pi * radius**2 / s**2
        assert abs(len(disk_offsets(radius, s)) - area) <= 0.1 * area


def test_plane_basis_is_right_handed_and_orthonormal():
    for normal in ([0, 0, -1], [1, 2, 3], [0, 1e-3, 5]):
        n, u, v = plane_basis(normal)
        frame = np.stack([u, v, n])
        np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(frame) == pytest.approx(1.0)
        np.testing.assert_allclose(n, np.array(normal) / np.linalg.norm(normal))


def test_layer_schedule_start_end():
    # s = 0.05, v = 0.5: a layer every 0.1 s, the first at start + 0.05.
    nz = build_nozzles(scene_with(speed=0.5, start=0.2, end=0.5))[0]
    assert nz.interval == pytest.approx(0.1)
    expected = {0.0: 0, 0.249: 0, 0.25: 1, 0.349: 1, 0.3501: 2, 0.4501: 3, 0.4999: 3, 0.55: 3, 9: 3}
    for t, k in expected.items():
        assert nz.layers_by(t) == k, t


def test_layers_leave_one_spacing_apart_whatever_the_steps():
    """Two step sequences (one even, one ragged) moving the emitted particles ballistically end
    with the same particles at the same places, and consecutive layers one spacing apart."""
    scene = scene_with(speed=1.3, normal=[1.0, 0.5, -2.0])
    nozzles = build_nozzles(scene)
    p = len(nozzles[0].points)

    def run(steps):
        x, v, layers, t = np.zeros((0, 3)), np.zeros((0, 3)), (0,), 0.0
        for dt in steps:
            t += dt
            x = x + dt * v
            xn, vn, layers = emit(nozzles, layers, t)
            x, v = np.concatenate([x, xn]), np.concatenate([v, vn])
        return x, v, layers

    even = run(np.full(100, 0.005))
    ragged = run(np.random.default_rng(3).permutation(np.r_[np.full(50, 0.002), np.full(40, 0.01)]))
    assert even[2] == ragged[2] == (int(0.5 * 1.3 / 0.05 + 0.5),)
    np.testing.assert_allclose(even[0], ragged[0], atol=1e-12)
    layers = even[0].reshape(-1, p, 3)
    gaps = np.linalg.norm(layers[:-1] - layers[1:], axis=2)
    np.testing.assert_allclose(gaps, scene.spacing, rtol=1e-9)
    np.testing.assert_allclose(even[1], np.broadcast_to(1.3 * nozzles[0].direction, even[1].shape))


def test_emitted_volume_matches_the_flow():
    """Over the bake (1 s) the count is within a layer of pi R^2 v t / s^3, times the ring count's
    own ratio to the area."""
    scene = scene_with(radius=0.15, speed=0.8)
    n = emitted_particles(scene)
    p = len(disk_offsets(0.15, 0.05))
    layers = 0.8 * 1.0 / 0.05
    assert n == p * round(layers)
    assert n == pytest.approx(math.pi * 0.15**2 * 0.8 / 0.05**3, rel=0.03)


@pytest.mark.parametrize(
    "change, key",
    [
        ({"center": [0.0, 0.0, 2.5]}, "fluid.emitter[0].center"),
        ({"center": [0.9, 0.0, 1.0]}, "fluid.emitter[0].center"),  # the rim pokes out
    ],
)
def test_nozzle_outside_domain(change, key):
    with pytest.raises(SceneError) as err:
        build_nozzles(scene_with(**change))
    assert err.value.key == key
    assert "scene.domain" in str(err.value)


@pytest.mark.slow
def test_bake_emits_the_flow_at_the_nozzle_speed():
    """A nozzle of radius 0.15 m (three spacings at r = 0.025) pointing along +x at 1 m/s, gravity
    down, in an empty domain: at every frame the count is within 5 % of rho0 pi R^2 v t / m, and
    the newest layer leaves at the emitter speed (mean velocity along the normal within 5 %)."""
    from pathlib import Path

    from baker.solver import Simulation

    doc = {
        "scene": {
            "fps": 10,
            "frames": [1, 6],
            "domain": {"min": [-0.5, -0.5, -1.5], "max": [1.5, 0.5, 1.5]},
        },
        "fluid": {
            "particle_radius": 0.025,
            "surface_tension": {"cohesion": 0.0, "curvature": 0.0},
            "emitter": [
                {
                    "shape": "disk",
                    "center": [0.0, 0.0, 1.0],
                    "normal": [1.0, 0.0, 0.0],
                    "radius": 0.15,
                    "speed": 1.0,
                }
            ],
        },
    }
    scene = scene_io.validate(doc, "scene.toml")
    sim = Simulation(scene, Path("."))
    assert len(sim.state.x) == 0
    layer = len(sim.nozzles[0].points)
    for frame in range(2, 7):
        t = scene.frame_time(frame)
        while sim.state.t < t:
            sim.step(t)
        want = scene.fluid.rest_density * math.pi * 0.15**2 * 1.0 * t / sim.mass
        assert len(sim.state.x) == pytest.approx(want, rel=0.05)
        newest = sim.state.ids >= sim.state.next_id - layer
        assert newest.sum() == layer
        assert sim.state.v[newest, 0].mean() == pytest.approx(1.0, rel=0.05)
    # Ids: 0 .. n-1 in emission order, none reused.
    np.testing.assert_array_equal(np.sort(sim.state.ids), np.arange(len(sim.state.ids)))


def airborne_clusters(x, above: float, link: float) -> np.ndarray:
    """Sizes of the connected clusters (particles within `link` chained) of the fluid above
    height `above`, largest first."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    x = x[x[:, 2] > above]
    if len(x) == 0:
        return np.zeros(0, int)
    tree = cKDTree(x)
    _, label = connected_components(
        tree.sparse_distance_matrix(tree, link, output_type="coo_matrix"), directed=False
    )
    return np.sort(np.bincount(label))[::-1]


def drip(cohesion: float) -> list[np.ndarray]:
    """A slow tap (radius 1.5 cm, 0.3 m/s, r = 5 mm) 0.28 m above a board with adhesion; the
    airborne cluster sizes at every frame (10 fps) from 0.2 s to 0.8 s."""
    from pathlib import Path

    from baker.solver import Simulation

    doc = {
        "scene": {
            "fps": 10,
            "frames": [1, 9],
            "domain": {"min": [-0.15, -0.15, -0.05], "max": [0.15, 0.15, 0.4]},
        },
        "fluid": {
            "particle_radius": 0.005,
            "surface_tension": {"cohesion": cohesion, "curvature": cohesion},
            "emitter": [
                {
                    "shape": "disk",
                    "center": [0.0, 0.0, 0.3],
                    "normal": [0.0, 0.0, -1.0],
                    "radius": 0.015,
                    "speed": 0.3,
                }
            ],
        },
        "boundary": [
            {
                "name": "board",
                "shape": "box",
                "min": [-0.1, -0.1, 0.0],
                "max": [0.1, 0.1, 0.02],
                "adhesion": 0.5,
            }
        ],
    }
    scene = scene_io.validate(doc, "scene.toml")
    sim = Simulation(scene, Path("."))
    out = []
    for frame in range(2, 10):
        t = scene.frame_time(frame)
        while sim.state.t < t:
            sim.step(t)
        if t >= 0.2:
            out.append(
                airborne_clusters(
                    sim.state.x, 0.02 + 2 * scene.support_radius, scene.support_radius
                )
            )
    return out


@pytest.mark.slow
def test_slow_tap_drips_with_surface_tension_and_not_without():
    """With surface tension the layers leaving a slow tap gather into drops (clusters of two
    layers and more, 9 particles a layer) that fall apart from each other (more than one
    airborne cluster at every frame); without it no layer ever joins the next: the column falls
    as separate sheets of one layer (gravity pulls each away from the next faster than the
    0.3 m/s nozzle refills the gap). Deviation from the issue's wording: in this model the slow
    tap without surface tension does not stream as one column; at 1 m/s both stream."""
    layer = 9
    wet = drip(1.0)
    assert all(len(sizes) > 1 for sizes in wet)
    assert sum(int(sizes[0]) >= 2 * layer for sizes in wet) >= len(wet) - 1
    dry = drip(0.0)
    assert all(len(sizes) > 1 for sizes in dry)
    assert max(int(sizes[0]) for sizes in dry) <= layer + 2


def test_memory_estimate_counts_what_the_emitters_add():
    from baker import memory

    scene = scene_with(radius=0.15, speed=0.8)
    est = memory.estimate(scene, Path("."))
    assert est.fluid_particles == emitted_particles(scene) > 300


BAD_EMITTERS = [
    ("center = [0.0, 0.0, 5.0]", "fluid.emitter[0].center", "scene.domain"),
    ("radius = 0.0", "fluid.emitter[0].radius", "greater than 0"),
    ("radius = -0.1", "fluid.emitter[0].radius", "greater than 0"),
    ("speed = 0.0", "fluid.emitter[0].speed", "greater than 0"),
    ("end = 0.1", "fluid.emitter[0].end", "must be after start"),
    ("normal = [0.0, 0.0, 0.0]", "fluid.emitter[0].normal", "zero length"),
]


@pytest.mark.parametrize("line, key, needle", BAD_EMITTERS)
def test_bad_emitter_is_exit_2_naming_the_key(tmp_path, line, key, needle):
    from conftest import run_capilla

    emitter = {
        "center": "center = [0.0, 0.0, 1.0]",
        "radius": "radius = 0.1",
        "speed": "speed = 1.0",
        "end": "end = 0.5",
        "normal": "normal = [0.0, 0.0, -1.0]",
    }
    emitter[line.split(" =")[0]] = line
    text = (
        "[scene]\nframes = [1, 3]\ndomain = { min = [-1.0, -1.0, 0.0], max = [1.0, 1.0, 2.0] }\n"
        '[fluid]\nparticle_radius = 0.05\n[[fluid.emitter]]\nshape = "disk"\nstart = 0.2\n'
        + "\n".join(emitter.values())
        + "\n"
    )
    (tmp_path / "scene.toml").write_text(text)
    res = run_capilla("bake", str(tmp_path / "scene.toml"), "--progress", "none")
    assert res.returncode == 2, res.stderr
    assert f"{key}:" in res.stderr and needle in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "cache").exists()


@pytest.mark.slow
def test_tap_drip_example_bakes_at_a_coarse_size(tmp_path):
    """examples/tap_drip at r = 5 mm for 1.2 s: every layer emitted is still there (none leaves
    the domain), most of the water has landed on the board and the layer ids run 0..n-1."""
    from conftest import ROOT, run_capilla

    from baker.cache import Cache

    cache = tmp_path / "cache"
    res = run_capilla(
        "bake",
        str(ROOT / "examples/tap_drip/scene.toml"),
        "--cache",
        str(cache),
        "--progress",
        "none",
        "--set",
        "fluid.particle_radius=0.005",
        "--set",
        "scene.frames=[1, 30]",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    c = Cache(cache)
    assert c.frames() == list(range(1, 31))
    last = c.read_frame(30)
    scene = scene_io.validate(c.manifest().scene)
    nozzle = build_nozzles(scene)[0]
    assert len(last["id"]) == len(nozzle.points) * nozzle.layers_by(scene.frame_time(30))
    np.testing.assert_array_equal(np.sort(last["id"]), np.arange(len(last["id"])))
    assert c.manifest().removed_particles == 0
    on_board = last["position"][:, 2] < 0.02 + 2 * scene.support_radius
    assert on_board.mean() > 0.5
