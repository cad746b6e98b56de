"""Per-particle attributes (speed, age, source, color) through the frames, the mesh vertices and
the USD points and mesh, and the meshes' vertex normals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import run_capilla as capilla

from baker import scene_io
from baker.cache import Cache
from baker.errors import SceneError
from baker.scene import WATER_COLOR
from meshing.ply import read_ply_vertices, vertex_attributes, vertex_normals
from plugin.tools.cachetools import read_surface_mesh

RED, GREEN = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
# Two blocks of fluid side by side, 0.1 m apart, and a nozzle above them that starts late.
SCENE = f"""
[scene]
name = "two"
fps = 24
frames = [1, 6]
[fluid]
particle_radius = 0.05
[[fluid.source]]
shape = "box"
min = [-0.6, -0.25, 0.1]
max = [-0.05, 0.25, 0.5]
color = {list(RED)}
[[fluid.source]]
shape = "box"
min = [0.05, -0.25, 0.1]
max = [0.6, 0.25, 0.5]
color = {list(GREEN)}
[[fluid.emitter]]
shape = "disk"
center = [0.0, 0.0, 1.2]
normal = [0.0, 0.0, -1.0]
radius = 0.1
speed = 1.0
start = 0.1
[[boundary]]
shape = "box"
min = [-1.0, -1.0, -0.2]
max = [1.0, 1.0, 0.0]
"""


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("attributes")
    scene = folder / "scene.toml"
    scene.write_text(SCENE)
    res = capilla("bake", str(scene), "--cache", str(folder / "cache"))
    assert res.returncode == 0, res.stderr
    res = capilla("mesh", str(folder / "cache"))
    assert res.returncode == 0, res.stderr
    return folder / "cache"


def test_age_grows_by_the_frame_time_and_emitted_fluid_starts_at_zero(cache):
    c = Cache(cache)
    first = c.read_frame(1)
    assert np.all(first["age"] == 0)
    for f in range(2, 7):
        a, b = c.read_frame(f - 1), c.read_frame(f)
        common, ia, ib = np.intersect1d(a["id"], b["id"], return_indices=True)
        assert len(common) >= 200
        # float32 ages (the frame file's dtype): equal within its rounding of ~0.25 s.
        np.testing.assert_allclose(b["age"][ib] - a["age"][ia], 1 / 24, atol=1e-6)
        new = ~np.isin(b["id"], a["id"])
        # Particles the nozzle released during the frame are younger than it.
        assert np.all(b["age"][new] < 1 / 24 + 1e-6)
    last = c.read_frame(6)
    t = 5 / 24
    start = last["source"] < 2
    np.testing.assert_allclose(last["age"][start], t, atol=1e-6)
    assert np.all(last["age"][~start] <= t - 0.1 + 1e-6)  # the nozzle started at 0.1 s


def test_source_ids_follow_the_two_sources_and_the_emitter_comes_after(cache):
    c = Cache(cache)
    first = c.read_frame(1)
    x, src = first["position"], first["source"]
    assert set(np.unique(src)) == {0, 1}
    assert np.all(x[src == 0, 0] < 0) and np.all(x[src == 1, 0] > 0)
    ids0 = set(first["id"][src == 0].tolist())
    last = c.read_frame(6)
    assert 2 in set(last["source"].tolist())  # the emitter: numbered after the 2 sources
    # A particle keeps its source through the bake.
    assert set(last["id"][last["source"] == 0].tolist()) <= ids0
    np.testing.assert_array_equal(
        last["color"][last["source"] == 0], [RED] * (last["source"] == 0).sum()
    )
    np.testing.assert_array_equal(
        last["color"][last["source"] == 2],
        np.full(((last["source"] == 2).sum(), 3), WATER_COLOR, np.float32),
    )


def test_speed_is_the_norm_of_the_velocity(cache):
    for f in (1, 4, 6):
        d = Cache(cache).read_frame(f)
        want = np.linalg.norm(d["velocity"].astype(np.float64), axis=1)
        np.testing.assert_allclose(d["speed"], want, rtol=1e-6, atol=1e-9)
        assert d["speed"].max() > 0.1 or f == 1


def test_the_colours_of_two_sources_reach_the_mesh_vertices_near_each(cache):
    c = Cache(cache)
    m, d = read_surface_mesh(c, 1), c.read_frame(1)
    v, color, src = m["vertices"], m["color"], m["source"]
    red_edge = d["position"][d["source"] == 0, 0].max()
    green_edge = d["position"][d["source"] == 1, 0].min()
    # Farther than the meshing kernel's radius (4 r = 0.2 m) from the other liquid: pure.
    left, right = v[:, 0] < green_edge - 0.2, v[:, 0] > red_edge + 0.2
    assert left.sum() > 100 and right.sum() > 100
    np.testing.assert_allclose(color[left], [RED] * left.sum(), atol=1 / 255)
    np.testing.assert_allclose(color[right], [GREEN] * right.sum(), atol=1 / 255)
    assert np.all(src[left] == 0) and np.all(src[right] == 1)
    # Where the two meet the colour blends (the kernel-weighted mean of both), only there.
    mixed = (color[:, 0] > 0.1) & (color[:, 1] > 0.1)
    assert mixed.sum() > 50
    assert np.all((v[mixed, 0] > red_edge - 0.2) & (v[mixed, 0] < green_edge + 0.2))
    np.testing.assert_allclose(m["speed"], np.linalg.norm(m["velocity"], axis=1), rtol=1e-5)
    assert np.all(m["age"] == 0)


def test_meshes_carry_outward_unit_normals(cache):
    data = Cache(cache).mesh(4).read_bytes()
    table, faces = read_ply_vertices(data)
    attrs = vertex_attributes(table)
    n = attrs["normal"]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)
    v = np.stack([table["x"], table["y"], table["z"]], axis=1)
    np.testing.assert_array_equal(n, vertex_normals(v, faces))
    # Outward: the normals point away from the fluid's centre on the whole (a closed surface).
    outward = ((v - v.mean(axis=0)) * n).sum(axis=1)
    assert (outward > 0).mean() > 0.9


def test_vertex_normals_of_a_cube_are_its_diagonals():
    from plugin.tools.cachetools import box_mesh

    v, f = box_mesh((-1, -1, -1), (1, 1, 1))
    n = vertex_normals(v, f)
    # Each corner touches three faces; the area weights differ by corner (two triangles a face,
    # split along a diagonal), so the normal is within 20 degrees of the diagonal, outward.
    cos = (n * v / np.linalg.norm(v, axis=1, keepdims=True)).sum(axis=1)
    assert np.all(cos > np.cos(np.radians(20)))


def test_usd_points_and_mesh_carry_the_primvars_and_normals(cache):
    res = capilla("export", str(cache))
    assert res.returncode == 0, res.stderr
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(cache / "fluid.usdc"))
    d = Cache(cache).read_frame(3)
    pts = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Fluid/Particles"))
    for name in ("speed", "age", "source", "color"):
        pv = pts.GetPrimvar(name)
        assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
        np.testing.assert_array_equal(np.array(pv.Get(3)), d[name])
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Fluid/Surface"))
    m = read_surface_mesh(Cache(cache), 3)
    np.testing.assert_array_equal(np.array(mesh.GetNormalsAttr().Get(3)), m["normal"])
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    mpv = UsdGeom.PrimvarsAPI(mesh.GetPrim())
    np.testing.assert_array_equal(np.array(mpv.GetPrimvar("color").Get(3)), m["color"])
    np.testing.assert_array_equal(np.array(mpv.GetPrimvar("source").Get(3)), m["source"])


def test_info_lists_the_attributes(cache):
    res = capilla("info", str(cache))
    assert res.returncode == 0, res.stderr
    assert "particles: position, velocity, id, speed, age, source, color" in res.stdout
    assert "mesh vertices: normal, velocity, speed, age, source, color" in res.stdout


def test_a_colour_out_of_range_names_the_key(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.replace(f"color = {list(GREEN)}", "color = [0.0, 1.5, 0.0]"))
    with pytest.raises(SceneError) as e:
        scene_io.load(path)
    assert "fluid.source[1].color" in str(e.value) and "[0, 1]" in str(e.value)


def test_the_default_colour_stays_out_of_the_resolved_scene(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.replace(f"color = {list(GREEN)}", ""))
    scene, _ = scene_io.load(path)
    assert scene.fluid.source[1].color == WATER_COLOR
    text = scene_io.resolved_toml(scene)
    assert text.count("color") == 1  # the red source's; the default keeps old scene hashes


def test_per_frame_clips_carry_the_same_primvars(cache, tmp_path):
    usd = tmp_path / "clips.usda"
    res = capilla("export", str(cache), "--usd", str(usd), "--per-frame")
    assert res.returncode == 0, res.stderr
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(usd))
    d = Cache(cache).read_frame(5)
    pts = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Fluid/Particles"))
    np.testing.assert_array_equal(np.array(pts.GetPrimvar("color").Get(5)), d["color"])
    np.testing.assert_array_equal(np.array(pts.GetPrimvar("age").Get(5)), d["age"])
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Fluid/Surface"))
    m = read_surface_mesh(Cache(cache), 5)
    np.testing.assert_array_equal(np.array(mesh.GetNormalsAttr().Get(5)), m["normal"])
