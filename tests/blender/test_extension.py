"""The extension in a real headless Blender: install, register, parity with the scene model,
scene export, and the bad inputs that must come back as reports."""

from __future__ import annotations

import ast
import json
import shutil
import sys
import tomllib
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import MODULE, poll_until, run_capilla
from scenes import ADHESION, RADIUS, drop_on_plane

# Scene keys that come from Blender itself (docs/blender.md, "Which scene key becomes what"): the
# blend's name, fps and frame range, the scene's gravity, the Domain object's box, and
# Scene.capilla.cache_dir.
FROM_BLENDER = {
    "scene.name",
    "scene.fps",
    "scene.frames",
    "scene.gravity",
    "scene.domain.min",
    "scene.domain.max",
    "output.cache",
}
# Names that scripts rely on (the README's Blender section: `bpy.ops.capilla.bake(blocking=True)`).
OPERATORS = (
    "bake",
    "bake_from_frame",
    "cancel",
    "resume",
    "estimate",
    "free",
    "load",
    "export_scene",
)
OBJECT_SETTINGS = ("adhesion", "friction", "inside", "velocity", "speed", "start", "end")


@pytest.fixture(scope="module")
def model_schema():
    """The scene model's schema from the project's capilla, independent of the extension."""
    result = run_capilla("scene-schema")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def _scene_keys(schema: dict) -> dict[str, dict]:
    """Every key path outside the object lists, with its schema node."""
    defs = schema["$defs"]

    def resolve(node):
        while "$ref" in node:
            node = {
                **defs[node["$ref"].rsplit("/", 1)[-1]],
                **{k: v for k, v in node.items() if k != "$ref"},
            }
        return node

    out = {}

    def walk(node, path):
        node = resolve(node)
        if "properties" in node:
            for name, sub in node["properties"].items():
                walk(sub, [*path, name])
        else:
            out[".".join(path)] = node

    walk(schema, [])
    return out


def _classes(module) -> list[type]:
    return list(module._registered)


def test_installs_and_every_class_registers_and_unregisters(ext):
    classes = _classes(ext)
    assert len(classes) == 1 + 2 + len(OPERATORS) + 4  # preferences, settings, operators, panels
    for op in OPERATORS:
        assert hasattr(bpy.types, f"CAPILLA_OT_{op}"), op
        assert hasattr(bpy.ops.capilla, op)
    assert all(cls.is_registered for cls in classes)
    assert hasattr(bpy.types.Scene, "capilla") and hasattr(bpy.types.Object, "capilla")
    bpy.ops.preferences.addon_disable(module=MODULE)
    for cls in classes:
        assert not cls.is_registered and not hasattr(bpy.types, cls.__name__), cls.__name__
    assert not hasattr(bpy.types.Scene, "capilla")
    assert not hasattr(bpy.types.Object, "capilla")
    bpy.ops.preferences.addon_enable(module=MODULE)
    assert all(cls.is_registered for cls in _classes(sys.modules[MODULE]))
    assert "numba" not in sys.modules and "baker" not in sys.modules


def test_the_extension_needs_only_what_blenders_python_has(ext):
    """Its modules import the standard library, Blender's own modules and NumPy (which Blender
    bundles), never the solver: Blender runs `capilla` instead."""
    source = Path(ext.__file__).parent
    allowed = set(sys.stdlib_module_names) | {"bpy", "mathutils", "numpy"}
    modules = sorted(source.glob("*.py"))
    assert len(modules) >= 8
    for path in modules:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                assert name.split(".")[0] in allowed, f"{path.name} imports {name}"


def test_every_artist_key_has_a_property_and_every_property_a_key(ext, model_schema):
    keys = _scene_keys(model_schema)
    artist = {k: n for k, n in keys.items() if k not in FROM_BLENDER and "items" not in n}
    assert "fluid.particle_radius" in artist and "time_step.mode" in artist
    rna = bpy.types.Scene.bl_rna.properties["capilla"].fixed_type.properties
    props = {p.identifier for p in rna} - {"rna_type", "name", "cache_dir"}
    assert props == {k.replace(".", "_") for k in artist}
    for key, node in artist.items():
        prop = rna[key.replace(".", "_")]
        assert node["description"] in prop.description, key
        if "default" in node and node["default"] is not None and prop.type in {"FLOAT", "INT"}:
            assert prop.default == pytest.approx(node["default"], rel=1e-6), key
        if "minimum" in node:
            assert prop.hard_min == pytest.approx(node["minimum"]), key
        if "maximum" in node:
            assert prop.hard_max == pytest.approx(node["maximum"]), key
        if "enum" in node:
            assert {i.identifier for i in prop.enum_items} == set(node["enum"]), key
    assert rna["fluid_particle_radius"].default == pytest.approx(0.05)
    assert "[m]" in rna["fluid_particle_radius"].description


def test_object_settings_are_scene_list_keys(ext, model_schema):
    defs = model_schema["$defs"]
    item_keys = {name for d in defs.values() for name in d.get("properties", {})}
    rna = bpy.types.Object.bl_rna.properties["capilla"].fixed_type.properties
    props = {p.identifier for p in rna} - {"rna_type", "name", "role"}
    assert set(OBJECT_SETTINGS) <= props
    assert props <= item_keys
    roles = {i.identifier for i in rna["role"].enum_items}
    assert roles == {"NONE", "DOMAIN", "FLUID", "OBSTACLE", "EMITTER"}
    mesh_boundary = defs["MeshBoundary"]["properties"]
    assert rna["adhesion"].default == mesh_boundary["adhesion"]["default"]
    assert mesh_boundary["adhesion"]["description"] in rna["adhesion"].description


def test_export_only_writes_a_self_contained_cache_that_capilla_bakes(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=3)
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 0.5  # one Blender unit is half a metre
    board = bpy.data.objects["Board"]
    array = board.modifiers.new("array", "ARRAY")  # evaluated: the modifier counts
    array.count = 2
    scene.render.fps, scene.render.fps_base = 30, 1.0
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    assert scene.capilla.cache_dir == "//capilla_drop/"
    assert not (cache / "manifest.json").exists()
    doc = tomllib.loads((cache / "scene.toml").read_text())
    assert doc["scene"]["fps"] == 30.0 and doc["scene"]["frames"] == [1, 3]
    assert doc["scene"]["domain"]["min"] == pytest.approx([-0.25, -0.25, -0.1])
    assert doc["scene"]["domain"]["max"] == pytest.approx([0.25, 0.25, 0.5])
    assert doc["scene"]["gravity"] == pytest.approx([0.0, 0.0, -9.81 * 0.5])
    assert doc["fluid"]["particle_radius"] == RADIUS  # exactly what was typed, not float32
    assert doc["output"]["cache"] == "."
    (board_item,) = doc["boundary"]
    assert board_item["adhesion"] == ADHESION and board_item["path"] == "input/Board.ply"
    ply = (cache / "input" / "Board.ply").read_bytes()
    header, _, body = ply.partition(b"end_header\n")
    assert b"element vertex 8\n" in header  # 4 corners, twice through the array modifier
    verts = np.frombuffer(body[: 8 * 12], dtype="<f4").reshape(8, 3)
    assert verts[:, 2] == pytest.approx(0.05)  # z = 0.1 Blender units, world space, in metres
    assert verts[:, 0].max() == pytest.approx((0.4 + 0.8) * 0.5)  # the array's second copy
    (source,) = doc["fluid"]["source"]
    assert source["path"] == "input/Water.ply" and (cache / source["path"]).is_file()
    # The folder is all a farm needs: moved elsewhere, without the blend, capilla bakes it there.
    farm = tmp_path / "farm" / "shot"
    shutil.move(cache, farm)
    (tmp_path / "drop.blend").unlink()
    result = run_capilla("bake", str(farm / "scene.toml"), "--progress", "none")
    assert result.returncode == 0, result.stderr
    manifest = json.loads((farm / "manifest.json").read_text())
    assert manifest["frames"] == [1, 3] and len(manifest["frame_stats"]) == 3


def test_no_fluid_object_is_a_report_not_a_traceback(ext, tmp_path):
    drop_on_plane(tmp_path)
    bpy.data.objects["Water"].capilla.role = "NONE"
    with pytest.raises(
        RuntimeError, match=r"Error: capilla: No fluid: mark a closed mesh as"
    ) as err:
        bpy.ops.capilla.bake(blocking=True)
    assert "Traceback" not in str(err.value)
    assert not (tmp_path / "capilla_drop" / "manifest.json").exists()
    assert ext.ops.session.jobs.running() == []


def test_unsaved_file_is_asked_to_be_saved(ext):
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.capilla.role = "FLUID"
    with pytest.raises(RuntimeError, match="Save the .blend file first"):
        bpy.ops.capilla.bake(blocking=True)


def test_a_bad_scene_setting_comes_back_from_capilla_as_a_report(ext, tmp_path):
    scene = drop_on_plane(tmp_path)
    scene.capilla.time_step_dt_min = 0.01  # above dt_max: capilla refuses it (exit 2)
    with pytest.raises(RuntimeError, match=r"Error: capilla: .*dt_min must be below dt_max"):
        bpy.ops.capilla.bake(blocking=True)
    job = ext.ops.session.jobs.get(tmp_path / "capilla_drop")
    assert job.state == "FAILED" and job.returncode == 2


def test_surface_tension_in_n_per_m_exports_without_the_coefficients(ext, tmp_path):
    """sigma excludes Akinci's coefficients in the scene model: the panel always holds them, so
    the export leaves them out when sigma is set, and capilla takes the scene."""
    scene = drop_on_plane(tmp_path, frames=2)
    scene.capilla.fluid_surface_tension_sigma = 0.072
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    tension = tomllib.loads((cache / "scene.toml").read_text())["fluid"]["surface_tension"]
    assert tension["sigma"] == pytest.approx(0.072)
    assert "cohesion" not in tension and "curvature" not in tension
    assert tension["spline"] == "auto"
    result = run_capilla("bake", str(cache / "scene.toml"), "--progress", "none")
    assert result.returncode == 0, result.stderr


def test_missing_capilla_is_a_clear_message(ext, tmp_path):
    drop_on_plane(tmp_path)
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.capilla_executable = "capilla-not-installed-here"
    with pytest.raises(RuntimeError, match="is not on PATH"):
        bpy.ops.capilla.bake(blocking=True)
    # A capilla from before `scene-schema` (as argparse answers an unknown command).
    old = tmp_path / "old-capilla"
    old.write_text("#!/bin/sh\necho \"capilla: error: invalid choice: '$1'\" >&2\nexit 2\n")
    old.chmod(0o755)
    prefs.capilla_executable = str(old)
    with pytest.raises(RuntimeError, match="is too old for this extension"):
        bpy.ops.capilla.bake(blocking=True)
    assert not (tmp_path / "capilla_drop" / "manifest.json").exists()


def test_an_animated_obstacle_is_exported_one_keyframe_a_frame(ext, tmp_path, model_schema, capfd):
    assert "keyframe" in model_schema["$defs"]["MeshBoundary"]["properties"]
    drop_on_plane(tmp_path, frames=3)
    board = bpy.data.objects["Board"]
    board.scale = (2.0, 1.0, 1.0)
    for frame, (x, rz) in ((1, (0.0, 0.0)), (3, (0.3, 0.5))):
        board.location.x, board.rotation_euler.z = x, rz
        board.keyframe_insert("location", frame=frame)
        board.keyframe_insert("rotation_euler", frame=frame)
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    doc = tomllib.loads((cache / "scene.toml").read_text())
    keys = doc["boundary"][0]["keyframe"]
    assert [k["time"] for k in keys] == pytest.approx([0.0, 1.001 / 24, 2 * 1.001 / 24])
    assert keys[0]["translation"] == pytest.approx([0.0, 0.0, 0.1], abs=1e-6)
    assert keys[-1]["translation"] == pytest.approx([0.3, 0.0, 0.1], abs=1e-6)
    assert keys[-1]["rotation_euler"][2] == pytest.approx(np.degrees(0.5), abs=1e-4)
    # The mesh is in the board's own space, its scale applied: x spans 2 * 0.8.
    body = (cache / "input" / "Board.ply").read_bytes().partition(b"end_header\n")[2]
    verts = np.frombuffer(body[: 4 * 12], dtype="<f4").reshape(4, 3)
    assert np.ptp(verts[:, 0]) == pytest.approx(1.6) and verts[:, 2] == pytest.approx(0.0)
    assert "scale changes" not in capfd.readouterr().out
    board.keyframe_insert("scale", frame=1)
    board.scale.x = 3.0
    board.keyframe_insert("scale", frame=3)
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    if "deform" in model_schema["$defs"]["MeshBoundary"]["properties"]:
        # A changing scale is a deformation (tests/blender/test_deforming_export.py).
        doc = tomllib.loads((cache / "scene.toml").read_text())
        assert doc["boundary"][0]["deform"] == "input/Board.deform.npz"
    else:  # a capilla without deforming obstacles moves it rigidly and says so
        assert "Board's scale changes during the frame range" in capfd.readouterr().out
    result = run_capilla("bake", str(cache / "scene.toml"), "--progress", "none")
    assert result.returncode == 0, result.stderr


def test_an_emitter_needs_its_speed_and_is_exported_from_the_object(ext, tmp_path, model_schema):
    assert "DiskEmitter" in model_schema["$defs"]
    drop_on_plane(tmp_path, frames=3)
    bpy.ops.mesh.primitive_circle_add(radius=0.05, fill_type="NGON", location=(0.1, 0.0, 0.6))
    nozzle = bpy.context.object
    nozzle.name = "Nozzle"
    nozzle.capilla.role = "EMITTER"
    nozzle.rotation_euler.x = np.pi  # local Z points down: the flow goes down
    with pytest.raises(RuntimeError, match="Nozzle: set its Speed"):
        bpy.ops.capilla.export_scene()
    nozzle.capilla.speed = 1.0
    nozzle.capilla.end = 0.05
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    doc = tomllib.loads((cache / "scene.toml").read_text())
    (item,) = doc["fluid"]["emitter"]
    assert item["shape"] == "disk" and item["speed"] == 1.0 and item["end"] == 0.05
    assert item["center"] == pytest.approx([0.1, 0.0, 0.6])
    assert item["normal"] == pytest.approx([0.0, 0.0, -1.0], abs=1e-6)
    assert item["radius"] == pytest.approx(0.05, rel=1e-5)
    # A scene may start without fluid and fill from the nozzle: capilla takes it.
    bpy.data.objects["Water"].capilla.role = "NONE"
    assert bpy.ops.capilla.export_scene() == {"FINISHED"}
    assert tomllib.loads((cache / "scene.toml").read_text())["fluid"]["source"] == []
    result = run_capilla("bake", str(cache / "scene.toml"), "--progress", "none")
    assert result.returncode == 0, result.stderr
    counts = []
    for frame in (1, 3):
        with np.load(cache / "particles" / f"fluid_{frame:04d}.npz") as data:
            counts.append(len(data["position"]))
    assert counts[0] == 0 and counts[1] > 0


class RecordingLayout:
    """Stands in for bpy.types.UILayout, which only Blender's UI creates: records what a panel
    draws and checks each call as UILayout would (property names, operator ids, icon names)."""

    ICONS = {
        i.identifier
        for i in bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items
    }

    def __init__(self, log: list):
        self.log = log
        self.enabled = True
        self.use_property_split = False

    def prop(self, data, name: str, **_kw) -> None:
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def label(self, text: str = "", icon: str = "NONE") -> None:
        assert icon in self.ICONS, icon
        self.log.append(("label", text))

    def operator(self, idname: str, icon: str = "NONE", **_kw) -> None:
        group, name = idname.split(".")
        assert hasattr(bpy.types, f"{group.upper()}_OT_{name}"), idname
        assert icon in self.ICONS, icon
        self.log.append(("operator", idname, self.enabled))

    def row(self, align: bool = False) -> RecordingLayout:
        return RecordingLayout(self.log)

    column = box = row

    def separator(self) -> None:
        pass


def _draw(ext, name: str) -> list:
    log: list = []
    (panel,) = [c for c in ext._registered if c.__name__ == f"CAPILLA_{name}"]
    panel.draw(type("Panel", (), {"layout": RecordingLayout(log)})(), bpy.context)
    return log


def test_the_panels_draw_every_setting_and_the_bake_state(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=40)
    board = bpy.data.objects["Board"]
    board.keyframe_insert("location", frame=1)
    bpy.context.view_layer.objects.active = board
    main = _draw(ext, "PT_physics")
    props = {e[1] for e in main if e[0] == "prop"}
    assert {"role", "adhesion", "friction", "inside", "cache_dir"} <= props
    assert "velocity" not in props  # a fluid's setting, not an obstacle's
    labels = [e[1] for e in main if e[0] == "label"]
    assert any("motion is baked" in t for t in labels)
    ops_drawn = {e[1]: e[2] for e in main if e[0] == "operator"}
    assert set(ops_drawn) == {f"capilla.{op}" for op in OPERATORS}
    assert ops_drawn["capilla.bake"] and not ops_drawn["capilla.cancel"]
    settings = {e[1] for e in _draw(ext, "PT_sidebar_settings") if e[0] == "prop"}
    assert settings == {p.prop for p in ext.schema.scene_params(ext.ops.session.table)}
    assert "fluid_particle_radius" in settings

    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}  # the panel shows it running
    job = ext.ops.session.jobs.get(tmp_path / "capilla_drop")
    poll_until(lambda: not job.poll() or job.frames_done >= 2, interval=0.005)
    assert job.running
    running = _draw(ext, "PT_sidebar")
    ops_drawn = {e[1]: e[2] for e in running if e[0] == "operator"}
    assert ops_drawn["capilla.cancel"] and not ops_drawn["capilla.bake"]
    assert any(e[0] == "label" and e[1].startswith("capilla: frame ") for e in running)
    bpy.ops.capilla.cancel()
    job.wait()
    assert scene.capilla.cache_dir == "//capilla_drop/"
