"""Deforming obstacles and moving emitters in a real headless Blender: an obstacle whose evaluated
mesh changes over the frame range (shape keys, an armature, an animated scale) is exported as a
vertex animation (input/NAME.deform.npz, one pose a frame), a rigidly moving one as keyframes, a
change of topology is refused naming the object and the frame, and an animated emitter exports
its motion as keyframes.

The scene keys `boundary[].deform` and `fluid.emitter[].keyframe` arrive in the scene model
with the baker's deforming obstacles and moving emitters. Until then the extension's bundled
schema lacks them and the extension leaves them out (schema.supports); these tests give
export.build the bundled schema with the two keys added where it lacks them (`_with_new_keys`),
which is the schema such a baker writes for what the extension reads. The bakes at the end need
the baker itself to have the keys and are skipped, saying so, until it has them.
"""

from __future__ import annotations

import copy
import subprocess
import tomllib
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from conftest import capilla_executable, run_capilla
from scenes import drop_on_plane

FPS = 24 / 1.001  # drop_on_plane's frame rate
# Blender keeps coordinates in float32: the file's points and an independent evaluation of the
# same mesh agree to float32 rounding of a world transform (about 1e-7 m at 1 m).
ATOL = 1e-6


def _with_new_keys(table: dict) -> dict:
    """The schema with boundary[].deform and fluid.emitter[].keyframe, where it lacks them."""
    table = copy.deepcopy(table)
    defs = table["$defs"]
    defs["MeshBoundary"]["properties"].setdefault(
        "deform",
        {
            "anyOf": [{"type": "string"}, {"type": "null"}],
            "default": None,
            "description": "vertex-animation file of a deforming obstacle (baker/deform_file.py)",
        },
    )
    keys = defs["MeshBoundary"]["properties"]["keyframe"]
    defs["DiskEmitter"]["properties"].setdefault("keyframe", copy.deepcopy(keys))
    return table


def _export(ext, scene, table=None) -> tuple[Path, dict]:
    """export.build and export.write into the scene's cache folder, as the Export operator does."""
    table = _with_new_keys(ext.schema.load()) if table is None else table
    exported = ext.export.build(scene, table)
    cache = ext.export.cache_folder(scene)
    scene_file = ext.export.write(cache, exported)
    return cache, {"doc": tomllib.loads(scene_file.read_text()), "warnings": exported.warnings}


def _evaluated_world(obj, frame: int) -> np.ndarray:
    """The object's evaluated mesh at `frame` in world space, looked up vertex by vertex."""
    bpy.context.scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        return np.array([list(ev.matrix_world @ v.co) for v in mesh.vertices])
    finally:
        ev.to_mesh_clear()


def _read_back(path: Path) -> SimpleNamespace:
    """The animation's arrays, after capilla's own reader (baker/deform_file.py, the bake's) has
    checked the file in a child process: importing capilla into this Blender would break
    test_extension's check that the extension never does."""
    python = Path(capilla_executable()).with_name("python")
    check = "import sys; from baker import deform_file; deform_file.load(sys.argv[1])"
    done = subprocess.run([python, "-c", check, path], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    with np.load(path) as data:
        return SimpleNamespace(**{k: data[k] for k in ("times", "points", "faces")})


def _check_one_pose_a_frame(cache: Path, item: dict, obj, frames: range) -> SimpleNamespace:
    assert item["deform"] == f"input/{obj.name}.deform.npz" and "keyframe" not in item
    anim = _read_back(cache / item["deform"])
    assert anim.times == pytest.approx([(f - frames[0]) / FPS for f in frames])
    for i, frame in enumerate(frames):
        np.testing.assert_allclose(anim.points[i], _evaluated_world(obj, frame), atol=ATOL)
    # The .ply is the first pose, with the animation's triangles.
    body = (cache / item["path"]).read_bytes().partition(b"end_header\n")[2]
    n = anim.points.shape[1]
    ply = np.frombuffer(body[: 12 * n], dtype="<f4").reshape(n, 3)
    np.testing.assert_array_equal(ply, anim.points[0].astype(np.float32))
    tris = np.frombuffer(body[12 * n :], dtype=[("n", "u1"), ("v", "<i4", (3,))])["v"]
    np.testing.assert_array_equal(tris, anim.faces)
    return anim


def _bulging_cube(name: str):
    """A cube whose shape key lifts its top face by 0.1, keyed 0 at frame 1 and 1 at frame 4."""
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.2, 0.0, 0.3))
    cube = bpy.context.object
    cube.name = name
    cube.capilla.role = "OBSTACLE"
    cube.shape_key_add(name="Basis")
    bulge = cube.shape_key_add(name="Bulge")
    for point in bulge.data:
        if point.co.z > 0:
            point.co.z += 0.1
    for frame, value in ((1, 0.0), (4, 1.0)):
        bulge.value = value
        bulge.keyframe_insert("value", frame=frame)
    return cube


def _bent_cube(name: str):
    """A cube whose upper half follows a bone that turns 30 degrees about X over frames 1-4."""
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(-0.2, 0.0, 0.3))
    cube = bpy.context.object
    cube.name = name
    cube.capilla.role = "OBSTACLE"
    group = cube.vertex_groups.new(name="Bone")
    group.add([v.index for v in cube.data.vertices if v.co.z > 0], 1.0, "REPLACE")
    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    bone = rig.data.edit_bones.new("Bone")
    bone.head, bone.tail = (-0.2, 0.0, 0.3), (-0.2, 0.0, 0.5)
    bpy.ops.object.mode_set(mode="OBJECT")
    cube.modifiers.new("Armature", "ARMATURE").object = rig
    pose = rig.pose.bones["Bone"]
    pose.rotation_mode = "XYZ"
    for frame, angle in ((1, 0.0), (4, np.radians(30.0))):
        pose.rotation_euler.x = angle
        pose.keyframe_insert("rotation_euler", frame=frame)
    return cube


def test_shape_keys_and_an_armature_export_one_pose_a_frame(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=4)
    bulging, bent = _bulging_cube("Bulge"), _bent_cube("Bent")
    # A rigidly moving cube with a modifier that does not change over time stays keyframes.
    bpy.ops.mesh.primitive_cube_add(size=0.1, location=(0.0, 0.2, 0.3))
    rigid = bpy.context.object
    rigid.name, rigid.capilla.role = "Rigid", "OBSTACLE"
    rigid.modifiers.new("Bevel", "BEVEL")
    for frame, x in ((1, 0.0), (4, 0.1)):
        rigid.location.x = x
        rigid.keyframe_insert("location", frame=frame)
    cache, out = _export(ext, scene)
    items = {b["name"]: b for b in out["doc"]["boundary"]}
    anim = _check_one_pose_a_frame(cache, items["Bulge"], bulging, range(1, 5))
    top = anim.points[:, :, 2].max(axis=1)
    assert top[-1] - top[0] == pytest.approx(0.1, abs=ATOL)  # the shape key's full lift
    anim = _check_one_pose_a_frame(cache, items["Bent"], bent, range(1, 5))
    assert np.abs(anim.points[-1] - anim.points[0]).max() > 0.01  # it bent
    assert "deform" not in items["Rigid"] and len(items["Rigid"]["keyframe"]) == 4
    assert "deform" not in items["Board"] and "keyframe" not in items["Board"]
    assert sorted(p.name for p in (cache / "input").iterdir()) == [
        "Bent.deform.npz",
        "Bent.ply",
        "Board.ply",
        "Bulge.deform.npz",
        "Bulge.ply",
        "Rigid.ply",
        "Water.ply",
    ]
    # Renamed, the old files go with the next export.
    bulging.name = "Bulged"
    _export(ext, scene)
    assert not (cache / "input" / "Bulge.deform.npz").exists()
    assert (cache / "input" / "Bulged.deform.npz").is_file()


def test_an_animated_scale_deforms_and_an_older_capilla_keeps_it_rigid(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=3)
    board = bpy.data.objects["Board"]
    for frame, sx in ((1, 1.0), (3, 1.5)):
        board.scale.x = sx
        board.keyframe_insert("scale", frame=frame)
    cache, out = _export(ext, scene)
    (item,) = out["doc"]["boundary"]
    anim = _check_one_pose_a_frame(cache, item, board, range(1, 4))
    assert np.ptp(anim.points[-1][:, 0]) == pytest.approx(1.5 * 0.8, abs=ATOL)
    # The bundled schema of a capilla without boundary[].deform: keyframes and a warning.
    if not ext.schema.supports(ext.schema.load(), "boundary", "mesh", "deform"):
        _, out = _export(ext, scene, ext.schema.load())
        (item,) = out["doc"]["boundary"]
        assert "deform" not in item and len(item["keyframe"]) == 3
        assert any("Board's scale changes" in w for w in out["warnings"])


def test_a_topology_change_names_the_object_and_the_frame(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=4)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1, location=(0.2, 0.0, 0.3))
    ball = bpy.context.object
    ball.name, ball.capilla.role = "Ball", "OBSTACLE"
    decimate = ball.modifiers.new("Decimate", "DECIMATE")
    for frame, ratio in ((1, 1.0), (2, 1.0), (3, 0.5)):
        decimate.ratio = ratio
        decimate.keyframe_insert("ratio", frame=frame)
    scene.frame_set(2)
    message = r"^Ball: its mesh changes topology at frame 3 \(\d+ vertices, \d+ faces; frame 1: "
    with pytest.raises(ext.export.ExportError, match=message):
        _export(ext, scene)
    assert scene.frame_current == 2  # the export leaves the frame where it was


def test_an_animated_emitter_exports_its_motion_as_keyframes(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=3)
    bpy.ops.mesh.primitive_circle_add(radius=0.05, fill_type="NGON", location=(0.1, 0.0, 0.6))
    nozzle = bpy.context.object
    nozzle.name, nozzle.capilla.role = "Nozzle", "EMITTER"
    nozzle.capilla.speed = 1.0
    for frame, (x, rx) in ((1, (0.1, np.pi)), (3, (-0.1, np.pi - 0.4))):
        nozzle.location.x, nozzle.rotation_euler.x = x, rx
        nozzle.keyframe_insert("location", frame=frame)
        nozzle.keyframe_insert("rotation_euler", frame=frame)
    _, out = _export(ext, scene)
    (item,) = out["doc"]["fluid"]["emitter"]
    assert item["center"] == [0.0, 0.0, 0.0] and item["normal"] == [0.0, 0.0, 1.0]
    assert item["radius"] == pytest.approx(0.05, rel=1e-5)
    keys = item["keyframe"]
    assert [k["time"] for k in keys] == pytest.approx([0.0, 1 / FPS, 2 / FPS])
    for key, frame in zip(keys, (1, 2, 3), strict=True):
        scene.frame_set(frame)
        loc, rot, _ = nozzle.matrix_world.decompose()
        assert key["translation"] == pytest.approx(list(loc), abs=ATOL)
        assert key["rotation_euler"] == pytest.approx(np.degrees(rot.to_euler("XYZ")), abs=1e-4)
    assert not any("Nozzle is animated" in w for w in out["warnings"])
    # A capilla whose emitters do not move: where it is at the first frame, and a warning.
    if not ext.schema.supports(ext.schema.load(), "fluid.emitter", "disk", "keyframe"):
        _, out = _export(ext, scene, ext.schema.load())
        (item,) = out["doc"]["fluid"]["emitter"]
        assert "keyframe" not in item and item["center"] == pytest.approx([0.1, 0.0, 0.6])
        assert any("Nozzle is animated" in w for w in out["warnings"])


def _baker_has(ext, list_key: str, shape: str, key: str) -> bool:
    """Does the project's capilla (the one that bakes, not the extension's copy) take `key`?"""
    import json

    result = run_capilla("scene-schema")
    assert result.returncode == 0, result.stderr
    return ext.schema.supports(json.loads(result.stdout), list_key, shape, key)


def test_a_deforming_obstacle_and_a_moving_emitter_bake(ext, tmp_path):
    """The extension's own Export (its bundled schema, which `make blender-extension` takes from
    the baker) and a real `capilla bake`; the baker must take both keys."""
    for key in (("boundary", "mesh", "deform"), ("fluid.emitter", "disk", "keyframe")):
        assert _baker_has(ext, *key), f"capilla's scene model has no {key[0]}[].{key[2]}"
    drop_on_plane(tmp_path, frames=3)
    _bulging_cube("Bulge")
    bpy.ops.mesh.primitive_circle_add(radius=0.04, fill_type="NGON", location=(0.0, 0.0, 0.7))
    nozzle = bpy.context.object
    nozzle.name, nozzle.capilla.role = "Nozzle", "EMITTER"
    nozzle.rotation_euler.x, nozzle.capilla.speed = np.pi, 1.0
    for frame, x in ((1, 0.0), (3, 0.1)):
        nozzle.location.x = x
        nozzle.keyframe_insert("location", frame=frame)
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    doc = tomllib.loads((cache / "scene.toml").read_text())
    assert doc["boundary"][1]["deform"] == "input/Bulge.deform.npz"
    assert len(doc["fluid"]["emitter"][0]["keyframe"]) == 3
    result = run_capilla("bake", str(cache / "scene.toml"), "--progress", "none")
    assert result.returncode == 0, result.stderr
    assert (cache / "input" / "Bulge.deform.npz").is_file()
    with np.load(cache / "particles" / "fluid_0003.npz") as data:
        assert len(data["position"]) > 0
