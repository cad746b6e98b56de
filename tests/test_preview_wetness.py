"""`capilla preview --wetness` colours each collider by its wetness map (plugin/tools/preview.py):
on a synthetic cache with no fluid, a board wet on one half and dry on the other is drawn teal
there and grey here, whether it stands still, stands turned by keys that never change (its
boundary particles where they stand, as the bake keeps them) or moves (its particles in its own
space); a frame without a wetness file is refused, naming it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from baker.cache import Cache, read_manifest, write_manifest
from baker.errors import CacheError
from baker.motion import Motion, euler_xyz_quaternion, quat_matrix
from plugin.tools import preview

try:
    from tests.test_cache_synthetic import FPS, build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import FPS, build_cache

SIZE = (320, 180)
SPACING = 0.05  # m, the board's particles on a grid over its top face
TURN = [0.0, 0.0, 90.0]  # degrees about z: a quarter turn, so a map read in the wrong space flips


def _board_particles() -> np.ndarray:
    """The top face of the synthetic cache's board, in its own space, on a SPACING grid."""
    g = np.arange(-1.0, 1.0001, SPACING)
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]


def _cache(tmp_path: Path, how: str) -> tuple[Path, np.ndarray]:
    """A cache whose board (boundary 0) is wet where its own x < 0, and the 4x4 that places the
    board at frame 2. `how`: still, keyed (one pose for ever) or moving (turned by frame 2)."""
    cache = build_cache(tmp_path / "cache", n_frames=2, meshed=(), empty=True)
    doc = read_manifest(cache)
    board = doc["scene"]["boundary"][0]
    own = _board_particles()
    place = np.eye(4)
    if how == "keyed":
        board["keyframe"] = [{"time": 0.0, "translation": [0.0] * 3, "rotation_euler": TURN}]
        place[:3, :3] = quat_matrix(euler_xyz_quaternion(TURN))
    elif how == "moving":
        board["keyframe"] = [
            {"time": 0.0, "translation": [0.0] * 3, "rotation_euler": [0.0] * 3},
            {"time": 1 / FPS, "translation": [0.0] * 3, "rotation_euler": TURN},
        ]
        place[:3, :3] = quat_matrix(euler_xyz_quaternion(TURN))
    write_manifest(cache, doc)
    # What the bake keeps (baker/bake.py, boundary.rest_position): a moving body's particles in
    # its own space, every other body's where they stand.
    stored = own if how == "moving" else own @ place[:3, :3].T
    c = Cache(cache)
    c.write_boundary(stored, np.ones(len(own)), np.zeros(len(own), np.int32))
    for f in (1, 2):
        c.write_wetness(f, (own[:, 0] < 0).astype(np.float32))
    return cache, place


def _colour_at(cam: preview.Camera, picture: np.ndarray, point) -> np.ndarray:
    (x0, x1), (y0, y1) = cam.limits
    (x, y), _ = cam.project(np.asarray(point, float))
    r, c = int((y1 - y) / (y1 - y0) * SIZE[1]), int((x - x0) / (x1 - x0) * SIZE[0])
    return picture[r - 1 : r + 2, c - 1 : c + 2].reshape(-1, 3).mean(axis=0)


def _teal(rgb: np.ndarray) -> float:
    """How far a colour leans from the dry grey (red a little above green and blue) to the wet
    teal (green and blue well above red)."""
    return float(0.5 * (rgb[1] + rgb[2]) - rgb[0])


@pytest.mark.parametrize("how", ["still", "keyed", "moving"])
def test_the_board_is_teal_where_wet_and_grey_where_dry(tmp_path, how):
    from matplotlib.image import imread

    cache, place = _cache(tmp_path, how)
    (path,) = preview.preview(cache, tmp_path / "wet.png", frame=2, size=SIZE, wetness=True)
    picture = imread(path)[..., :3]
    c = Cache(cache)
    cam, *_ = preview._sequence_view(c, c.manifest(), {2: None}, SIZE[0] / SIZE[1], True)
    if how == "moving":  # the pose the preview takes from the keys at frame 2's time
        keys = read_manifest(cache)["scene"]["boundary"][0]["keyframe"]
        from types import SimpleNamespace

        pose = Motion.from_keyframes([SimpleNamespace(**k) for k in keys]).pose(1 / FPS)
        np.testing.assert_allclose(pose.rotation, place[:3, :3], atol=1e-9)
    wet = _colour_at(cam, picture, place[:3, :3] @ [-0.5, 0.2, 0.0])
    dry = _colour_at(cam, picture, place[:3, :3] @ [0.5, 0.2, 0.0])
    # WET_RGB leans 0.45 towards teal and the grey -0.05; shading scales both by its light.
    assert _teal(wet) > 0.15 > 0.0 > _teal(dry), (wet, dry)
    if how == "still":  # and without --wetness, grey everywhere
        plain = imread(preview.preview(cache, tmp_path / "plain.png", frame=2, size=SIZE)[0])
        assert _teal(_colour_at(cam, plain[..., :3], [-0.5, 0.2, 0.0])) < 0.0


def test_a_frame_without_a_wetness_map_is_refused_naming_it(tmp_path):
    cache, _ = _cache(tmp_path, "still")
    Cache(cache).wetness(2).unlink()
    with pytest.raises(CacheError, match=r"wetness/fluid_0002\.npz: no wetness map for frame 2"):
        preview.preview(cache, tmp_path / "wet.png", frame=2, size=SIZE, wetness=True)


def test_a_wetness_map_of_another_size_is_refused_naming_it(tmp_path):
    cache, _ = _cache(tmp_path, "still")
    Cache(cache).write_wetness(2, np.zeros(7, np.float32))
    with pytest.raises(CacheError, match=r"fluid_0002\.npz: 7 values for the \d+ boundary"):
        preview.preview(cache, tmp_path / "wet.png", frame=2, size=SIZE, wetness=True)


@pytest.mark.parametrize("how", ["still", "keyed", "moving"])
def test_the_usd_collider_is_wet_on_the_same_half(tmp_path, how):
    """The USD export's wetness primvar reads the same particles as the preview: a board turned
    by keys that never change (its particles stored where they stand, its mesh in its own space)
    is wet on its own x < 0 half, not on the half a world-space lookup would give."""
    from pxr import Usd, UsdGeom

    from plugin.export.usd import define_colliders

    cache, _ = _cache(tmp_path, how)
    c = Cache(cache)
    stage = Usd.Stage.CreateInMemory()
    n, skipped = define_colliders(stage, c, c.manifest(), frames=[2])
    assert n >= 1, skipped
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/board"))
    points = np.array(mesh.GetPointsAttr().Get())  # the board's own space
    wet = np.array(UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("wetness").Get(2))
    top = np.abs(points[:, 2]) < 0.01
    inner = top & (np.abs(points[:, 1]) < 0.8)
    left, right = inner & (points[:, 0] < -0.2), inner & (points[:, 0] > 0.2)
    assert left.sum() > 4 and right.sum() > 4
    # The map is 1 on x < 0 and 0 beyond; 4 inverse-distance neighbours on a 0.05 m grid keep
    # a vertex 0.2 m from the edge at its side's value.
    assert wet[left].min() > 0.99 and wet[right].max() < 0.01, (wet[left].min(), wet[right].max())
