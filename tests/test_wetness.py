"""The obstacles' wetness map (baker/wetness.py): the Numba gather against a NumPy version, the
linear drying, and a real bake: wet under a drop on a board, dry far away, drying once the board
has slid out from under the drop; saved per frame and exported as the collider's primvar."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import run_capilla as capilla

from baker.cache import Cache
from baker.wetness import Wetness, dry, touched


def _touched_numpy(boundary_x: np.ndarray, fluid_x: np.ndarray, h: float) -> np.ndarray:
    d2 = ((boundary_x[:, None, :] - fluid_x[None, :, :]) ** 2).sum(axis=2)
    return (d2 <= h * h).any(axis=1)


def test_touched_matches_numpy_on_random_particles():
    rng = np.random.default_rng(7)
    h = 0.2
    fluid = rng.uniform(-1, 1, (400, 3))
    boundary = rng.uniform(-1.5, 1.5, (300, 3))
    got = touched(boundary, fluid, h)
    want = _touched_numpy(boundary, fluid, h)
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < len(want)  # both kinds present
    assert not touched(boundary, np.zeros((0, 3)), h).any()


def test_wetness_is_one_where_touched_and_dries_linearly():
    w = Wetness(np.array([0, 0, 1]), [1.0, 0.5], h=0.1)
    boundary = np.array([[0.0, 0, 0], [5.0, 0, 0], [0.0, 0, 0.05]])
    drop = np.array([[0.0, 0, 0.02]])
    np.testing.assert_array_equal(w.update(boundary, drop, 0.0), [1, 0, 1])
    away = np.zeros((0, 3))
    np.testing.assert_allclose(w.update(boundary, away, 0.25), [0.75, 0, 0.5], atol=1e-7)
    np.testing.assert_allclose(w.update(boundary, away, 0.5), [0.5, 0, 0.0], atol=1e-7)
    np.testing.assert_allclose(w.update(boundary, away, 1.5), [0.0, 0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(dry(np.array([0.3]), np.array([True]), 1.0, np.ones(1)), [1.0])


# A block of fluid resting on a board that slides out from under it at t = 0.25 s (free slip):
# the wet patch moves with the board, and dries over drying_time = 0.25 s once the fluid has
# fallen off; the domain's floor removes the fallen fluid.
SCENE = """
[scene]
name = "wet"
fps = 24
frames = [1, 24]
[scene.domain]
min = [-3.0, -3.0, -1.0]
max = [3.0, 3.0, 3.0]
[fluid]
particle_radius = 0.05
[[fluid.source]]
shape = "box"
min = [-0.3, -0.3, 0.1]
max = [0.3, 0.3, 0.3]
[[boundary]]
name = "board"
shape = "box"
min = [-0.6, -0.6, -0.1]
max = [0.6, 0.6, 0.0]
drying_time = 0.25
keyframe = [
  { time = 0.25, translation = [0.0, 0.0, 0.0] },
  { time = 0.5, translation = [2.2, 0.0, 0.0] },
]
"""


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("wetness")
    (folder / "scene.toml").write_text(SCENE)
    res = capilla("bake", str(folder / "scene.toml"), "--cache", str(folder / "cache"))
    assert res.returncode == 0, res.stderr
    return folder / "cache"


def test_wet_under_the_drop_dry_far_away_drying_after_it_leaves(cache):
    c = Cache(cache)
    b = c.read_boundary()
    x = b["position"]  # the board's own space: the wet patch moves with it
    top = x[:, 2] > -0.01
    under = top & (np.abs(x[:, 0]) < 0.2) & (np.abs(x[:, 1]) < 0.2)
    far = top & ((np.abs(x[:, 0]) > 0.45) | (np.abs(x[:, 1]) > 0.45))
    assert under.sum() >= 9 and far.sum() > 10
    frame_5 = c.read_wetness(5)  # t = 0.17 s: the block rests on the board
    assert len(frame_5) == len(x)
    assert np.all(frame_5[under] == 1)
    assert np.all(frame_5[far] == 0)
    # The board slides away from t = 0.25 s (frame 7): the patch under the fluid is left dry
    # within a frame or two, then dries linearly, 1 / 24 s / 0.25 s = 1/6 a frame.
    wet = {f: c.read_wetness(f)[under] for f in range(1, 25)}
    last_wet = max(f for f in wet if np.all(wet[f] == 1))
    assert 7 <= last_wet <= 9
    for k in range(1, 7):
        # float16 files: within 1e-3 of the linear drying.
        np.testing.assert_allclose(wet[last_wet + k], max(1 - k / 6, 0.0), atol=1e-3)
    assert all(np.all(wet[f] == 0) for f in range(last_wet + 6, 25))


def test_the_collider_carries_the_wetness_primvar(cache):
    res = capilla("export", str(cache))
    assert res.returncode == 0, res.stderr
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(cache / "fluid.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/board"))
    pv = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("wetness")
    assert pv and pv.GetInterpolation() == UsdGeom.Tokens.vertex
    points = np.array(mesh.GetPointsAttr().Get())
    assert len(points) > 100  # the box subdivided, so that the map shows
    at5 = np.array(pv.Get(5))
    assert len(at5) == len(points)
    top = points[:, 2] > -0.01
    centre = top & (np.abs(points[:, 0]) < 0.1) & (np.abs(points[:, 1]) < 0.1)
    rim = top & (np.abs(points[:, 0]) > 0.5)
    assert at5[centre].min() > 0.9 and at5[rim].max() < 0.1
    assert pv.GetAttr().GetNumTimeSamples() == 24
    assert np.array(pv.Get(24))[centre].max() < 0.1  # dried
