"""Disk emitters (baker/emitters.py): the layer lattice, the layer schedule, exact spacing whatever
the steps, and the scene errors."""

import math
from pathlib import Path

import numpy as np
import pytest

from baker import scene_io
from baker.emitters import (
    build_nozzles,
    disk_offsets,
    emit,
    emitted_particles,
    in_spout,
    plane_basis,
)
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
            new = emit(nozzles, layers, t)
            x, v, layers = np.concatenate([x, new.x]), np.concatenate([v, new.v]), new.done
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


def clusters(x, link: float) -> np.ndarray:
    """Label of each particle's connected cluster (particles within `link` chained)."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    tree = cKDTree(x)
    _, label = connected_components(
        tree.sparse_distance_matrix(tree, link, output_type="coo_matrix"), directed=False
    )
    return label


# The tap (docs/moving.md, "A dripping tap"): a nozzle of radius 1 cm (5 particles a layer at
# r = 5 mm) under a tap body, 35 cm above the floor, letting fluid out at 1.6 m/s.
TAP_R, TAP_SPEED, TAP_FALL, TAP_SIGMA = 0.01, 1.6, 0.35, 70.0


def tap(sigma: float):
    """The tap with surface tension sigma (N/m), 1.2 s at 50 fps, above the domain's floor (fluid
    that reaches it leaves). Returns, for each frame from 0.2 s on, the cluster holding the
    newest layer (the one at the nozzle: its size and lowest point above the floor) and the sizes
    of the other clusters lying wholly above 2 h; and the last frame's positions and ids.
    Connected means within the support h, the range of every force."""
    from baker.solver import Simulation

    doc = {
        "scene": {
            "fps": 50,
            "frames": [0, 60],
            "domain": {"min": [-0.15, -0.15, 0.0], "max": [0.15, 0.15, TAP_FALL + 0.1]},
        },
        "fluid": {
            "particle_radius": 0.005,
            "surface_tension": {"sigma": sigma},
            "emitter": [
                {
                    "shape": "disk",
                    "center": [0.0, 0.0, TAP_FALL],
                    "normal": [0.0, 0.0, -1.0],
                    "radius": TAP_R,
                    "speed": TAP_SPEED,
                }
            ],
        },
        "boundary": [
            {
                "name": "tap",
                "shape": "box",
                "min": [-0.04, -0.04, TAP_FALL + 0.01],
                "max": [0.04, 0.04, TAP_FALL + 0.06],
            },
        ],
    }
    scene = scene_io.validate(doc, "scene.toml")
    sim = Simulation(scene, Path("."))
    h = scene.support_radius
    layer = len(sim.nozzles[0].points)
    assert layer == 5
    out = []
    for frame in range(1, 61):
        t = scene.frame_time(frame)
        while sim.state.t < t:
            sim.step(t)
        if t < 0.2 - 1e-9:
            continue
        x = sim.state.x
        label = clusters(x, h)
        nozzle = label[sim.state.ids >= sim.state.next_id - layer]
        assert np.all(nozzle == nozzle[0])
        at_nozzle = label == nozzle[0]
        low = np.full(label.max() + 1, np.inf)
        np.minimum.at(low, label, x[:, 2])
        sizes = np.bincount(label)
        airborne = [int(sizes[c]) for c in range(len(sizes)) if c != nozzle[0] and low[c] > 2 * h]
        out.append(
            {
                "nozzle": int(at_nozzle.sum()),
                "nozzle_low": float(x[at_nozzle, 2].min()),
                "airborne": airborne,
            }
        )
    return out, sim.state.x.copy(), sim.state.ids.copy()


def test_the_spout_holds_the_fluid_within_h_of_the_nozzle():
    """in_spout: ahead of the plane by less than h = 2 spacings and within the outermost node plus
    half a spacing of the axis; not behind the plane, not beside the nozzle, not past h."""
    nz = build_nozzles(scene_with(radius=0.15, speed=0.8, normal=[0.0, 0.0, -1.0]))[0]
    assert nz.spout == pytest.approx(0.1)
    assert nz.reach == pytest.approx(0.15 + 0.025)
    c = np.array([0.0, 0.0, 1.0])
    x = c + np.array(
        [
            [0.0, 0.0, 0.0],  # on the plane: a layer just emitted
            [0.1, 0.1, -0.099],  # near the rim, almost h ahead
            [0.0, 0.0, -0.101],  # past h
            [0.0, 0.0, 0.01],  # behind the plane (upstream)
            [0.18, 0.0, -0.05],  # beside the nozzle
        ]
    )
    held, v = in_spout((nz,), x)
    np.testing.assert_array_equal(held, [True, True, False, False, False])
    np.testing.assert_allclose(v[:2], [[0, 0, -0.8]] * 2)
    np.testing.assert_array_equal(v[2:], 0.0)


@pytest.mark.slow
def test_slow_tap_drips_with_surface_tension_and_streams_without():
    """A dripping tap is the low-Weber regime: We = rho v^2 D / sigma = 0.73 here, with a capillary
    length sqrt(sigma / (rho g)) of 8.4 nozzle radii (water, 2.7 mm, from a needle of 0.32 mm
    radius at 0.29 m/s, 11 mm above a plate has the same We, Bond and Froude numbers). A stream
    without surface tension is a free-falling column whose layers, released at the spout's end h
    below the nozzle, are stretched apart to 2r v(z) / v0, v(z) = sqrt(v0^2 + 2 g (L - h - z)):
    1.88 x 2r at the floor, inside the support h = 4r, so it stays connected if it falls as it
    should.

    With surface tension (70 N/m) the nozzle holds a pendant drop that grows to more than 30
    layers, never comes within 5 cm of the floor, and pinches off more than once in the 1.2 s
    (the nozzle's cluster loses at least ten layers between two frames); the median drop that
    falls has a pendant drop's size, Tate's 2 pi R sigma / (rho g) = 448 particles, within
    0.5-1.1 of it (measured 2026-12-22: 0.67, three pinches; a thread that breaks by itself gives
    drops of about 25; Akinci's spline, before sigma moved to the density spline, gave 0.25-0.5
    of Tate, its resting pressure being 0.5-0.8 of sigma's). Without
    surface tension (sigma 0: no cohesion, no curvature term) the same tap streams: the nozzle's
    cluster reaches down to the floor at every frame, nothing separates from it, and the gaps
    between its layers are the free-fall stretch (each within 8 %, the column's length within
    2 %)."""
    layer, g, r = 5, 9.81, 0.005
    h = 4 * r
    wet, _, _ = tap(TAP_SIGMA)
    assert all(f["nozzle_low"] > 0.05 for f in wet), [f["nozzle_low"] for f in wet]
    sizes = [f["nozzle"] for f in wet]
    pinches = sum(b <= a - 10 * layer for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    assert pinches >= 2, sizes
    assert max(sizes) >= 30 * layer, sizes
    drops = [size for f in wet for size in f["airborne"] if size >= 2 * layer]
    tate = 2 * math.pi * TAP_R * TAP_SIGMA / g / (1000.0 * (2 * r) ** 3)  # 448 particles
    # Harkins & Brown (1919): a drop that falls from a tip carries 0.6-1 of Tate's weight (the
    # rest stays on the tip); 0.5 and 1.1 leave a tenth for counting drops in particles.
    assert 0.5 * tate < np.median(drops) < 1.1 * tate, (tate, drops)

    dry, x, ids = tap(0.0)
    assert all(f["nozzle_low"] < h for f in dry), [f["nozzle_low"] for f in dry]
    assert all(f["airborne"] == [] for f in dry)
    # The column's layers (ids k*5 .. k*5+4, one emitter, no other fluid) between 2 h above the
    # floor and the spout: each gap between consecutive layers against the free-fall stretch.
    k = ids // layer
    release = TAP_FALL - h
    column = [
        k_
        for k_ in np.unique(k)
        if (k == k_).sum() == layer
        and x[k == k_, 2].min() > 2 * h
        and x[k == k_, 2].max() < release
    ]
    z = np.array([x[k == k_, 2].mean() for k_ in column])
    gaps, mid = np.diff(z), 0.5 * (z[1:] + z[:-1])
    assert len(gaps) >= 8 and np.all(np.diff(column) == 1)
    want = 2 * r * np.sqrt(1 + 2 * g * (release - mid) / TAP_SPEED**2)
    # Neighbouring gaps alternate by a few per cent (pairs of layers nudge each other near the
    # nozzle, where they leave at the rest spacing); the column's length is the free fall's.
    np.testing.assert_allclose(gaps, want, rtol=0.08)
    assert gaps.sum() == pytest.approx(want.sum(), rel=0.02)
    assert gaps.max() < 4 * r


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
    """examples/tap_drip at r = 5 mm for 1.25 s: every layer emitted is still there (none leaves
    the domain: the jet does not spray), the layer ids run 0..n-1, and the drops that fell lie on
    the board: more than a quarter of the water (0.35 measured on 2026-12-22; the rest hangs
    from the nozzle as a pendant drop of up to Tate's size, or falls)."""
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
    assert on_board.mean() > 0.25, on_board.mean()
