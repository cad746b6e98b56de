"""`capilla preview` draws the colliders at each frame's pose (plugin/tools/preview.py): a
keyframed paddle where its keys put it at that frame, a deforming one as its vertex animation has
it, on a synthetic cache with no fluid (so nothing but the paddle changes between frames)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from baker import deform_file
from baker.cache import Cache, read_manifest, write_manifest
from plugin.tools import preview

try:
    from tests.test_cache_synthetic import FPS, build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import FPS, build_cache

SIZE = (320, 180)
# The paddle's own shape, a 10 x 20 x 30 cm slab, and where its keys take it: x from -0.6 m at
# frame 1 to +0.6 m at frame 4, in front of the synthetic cache's board and post.
PADDLE = {"shape": "box", "name": "paddle", "min": [-0.05, -0.1, 0.0], "max": [0.05, 0.1, 0.3]}
KEYS = [
    {"time": 0.0, "translation": [-0.6, -0.4, 0.0], "rotation_euler": [0.0, 0.0, 0.0]},
    {"time": 3 / FPS, "translation": [0.6, -0.4, 0.0], "rotation_euler": [0.0, 0.0, 90.0]},
]


def _cache_with(tmp_path: Path, boundary: dict) -> Path:
    cache = build_cache(tmp_path / "cache", n_frames=4, meshed=(), empty=True)
    doc = read_manifest(cache)
    doc["scene"]["boundary"].append(boundary)
    write_manifest(cache, doc)
    return cache


def _png(path: Path) -> np.ndarray:
    from matplotlib.image import imread

    return imread(path)[..., :3]


def _pixel(cam: preview.Camera, point) -> tuple[int, int]:
    """(row, column) of a world point in a SIZE picture of this camera."""
    (x0, x1), (y0, y1) = cam.limits
    (x, y), _ = cam.project(np.asarray(point, float))
    return int((y1 - y) / (y1 - y0) * SIZE[1]), int((x - x0) / (x1 - x0) * SIZE[0])


def _change_at(a: np.ndarray, b: np.ndarray, pixel: tuple[int, int]) -> float:
    """The largest colour difference in the 5 x 5 pixels around `pixel`."""
    r, c = pixel
    return float(np.abs(a[r - 2 : r + 3, c - 2 : c + 3] - b[r - 2 : r + 3, c - 2 : c + 3]).max())


def _render_first_and_last(cache: Path, tmp_path: Path):
    paths = preview.preview(cache, tmp_path / "seq", frames=(1, 4), size=SIZE)
    c = Cache(cache)
    cam, _, _, _ = preview._sequence_view(c, c.manifest(), dict.fromkeys([1, 2, 3, 4]), 16 / 9)
    return cam, _png(paths[0]), _png(paths[-1])


def test_a_keyframed_paddle_is_drawn_where_its_keys_put_it(tmp_path):
    cache = _cache_with(tmp_path, {**PADDLE, "keyframe": KEYS})
    c = Cache(cache)
    colliders = preview._Colliders(c, c.manifest(), [1, 2, 3, 4])
    (posed,) = [p for p in colliders.posed(2) if p["name"] == "paddle"]
    # Frame 2 is a third of the way: x = -0.2, turned 30 degrees (slerp) about the paddle's z.
    centre = posed["vertices"].mean(axis=0)
    np.testing.assert_allclose(centre, [-0.2, -0.4, 0.15], atol=1e-9)
    first = posed["vertices"][1] - posed["vertices"][0]  # box_mesh's first edge, along its x
    assert np.degrees(np.arctan2(first[1], first[0])) == pytest.approx(30.0, abs=1e-6)

    cam, one, four = _render_first_and_last(cache, tmp_path)
    at_one, at_four = _pixel(cam, [-0.6, -0.4, 0.15]), _pixel(cam, [0.6, -0.4, 0.15])
    rest = _pixel(cam, [0.0, -0.4, 0.15])  # its own space's place, which no key gives
    # A keyframed collider drawn at rest would leave the two pictures alike everywhere but the
    # label: here frame 1 has the paddle at x = -0.6 and not at +0.6, frame 4 the other way.
    assert _change_at(one, four, at_one) > 0.1 and _change_at(one, four, at_four) > 0.1
    assert _change_at(one, four, rest) < 0.01


def test_a_deforming_paddle_is_drawn_as_its_animation_has_it(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    box.apply_translation([0.0, -0.4, 0.15])
    times = np.array([0.0, 3 / FPS])
    points = np.stack([box.vertices + [-0.6, 0.0, 0.0], box.vertices * [1, 1, 1.5] + [0.6, 0, 0]])
    cache_dir = tmp_path / "c"
    cache_dir.mkdir()
    cache = build_cache(cache_dir / "cache", n_frames=4, meshed=(), empty=True)
    deform_file.save(cache / "input" / "paddle.deform.npz", times, points, box.faces)
    trimesh.Trimesh(points[0], box.faces).export(cache / "input" / "paddle.ply")
    doc = read_manifest(cache)
    doc["scene"]["boundary"].append(
        {"shape": "mesh", "name": "paddle", "path": "input/paddle.ply",
         "deform": "input/paddle.deform.npz"}
    )  # fmt: skip
    write_manifest(cache, doc)
    c = Cache(cache)
    (posed,) = preview._Colliders(c, c.manifest(), [1, 2, 3, 4]).posed(4)
    np.testing.assert_allclose(posed["vertices"], points[1])
    cam, one, four = _render_first_and_last(cache, tmp_path)
    at_one, at_four = _pixel(cam, [-0.6, -0.4, 0.15]), _pixel(cam, [0.6, -0.4, 0.2])
    assert _change_at(one, four, at_one) > 0.1 and _change_at(one, four, at_four) > 0.1
