"""What Load gives an artist, in a real headless Blender: a picture of the liquid with nothing
else the extension made in it, and objects that keep the artist's changes through Load, Free and
re-bakes. Also the headless path (blocking by default, progress lines, Ctrl-C, cancel and resume
without timers) and the checks that speak in Blender's terms."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import MODULE, capilla_executable

RADIUS = 0.006  # m: an 8 cm drop of about 150 particles, meshed in a second
DROP = 0.04  # m, the drop's radius
RES = (48, 36)  # pixels: enough to tell the liquid from its surroundings
CAMERA_DISTANCE = 0.45  # m, from the drop


def _drop_scene(folder: Path, frames: int = 2, name: str = "drop") -> bpy.types.Scene:
    """A drop in a domain (no obstacle: the render of the liquid alone is then the whole
    picture), a camera looking at it and a sun; saved as folder/NAME.blend."""
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0.0, 0.0, 0.15))
    domain = bpy.context.object
    domain.name, domain.capilla.role = "Domain", "DOMAIN"
    bpy.ops.mesh.primitive_uv_sphere_add(radius=DROP, location=(0.0, 0.0, 0.15))
    drop = bpy.context.object
    drop.name, drop.capilla.role = "Drop", "FLUID"
    bpy.ops.object.camera_add(
        location=(0.0, -CAMERA_DISTANCE, 0.15), rotation=(np.pi / 2, 0.0, 0.0)
    )
    scene.camera = bpy.context.object
    bpy.ops.object.light_add(type="SUN", rotation=(0.6, 0.3, 0.0))
    scene.capilla.fluid_particle_radius = RADIUS
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.cycles.seed = 0
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = RES
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    scene.render.image_settings.file_format = "OPEN_EXR"
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"{name}.blend"))
    return scene


def _render(scene, path: Path) -> np.ndarray:
    """RGBA floats, (height, width, 4)."""
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(RES[1], RES[0], 4)


def _alone(scene, keep) -> dict:
    """Hide every object but `keep` from the render; returns what to restore."""
    was = {o.name: o.hide_render for o in scene.objects}
    for obj in scene.objects:
        obj.hide_render = obj is not keep and obj.type != "LIGHT"
    return was


def _restore(scene, was: dict) -> None:
    for obj in scene.objects:
        obj.hide_render = was[obj.name]


def _loaded(ext, scene) -> dict[str, bpy.types.Object]:
    cache = ext.export.cache_folder(scene)
    return {o["capilla_kind"]: o for o in ext.load.loaded_objects(cache)}


def test_load_renders_the_liquid_and_only_the_liquid(ext, tmp_path):
    scene = _drop_scene(tmp_path, frames=3)
    drop = bpy.data.objects["Drop"]
    scene.frame_set(1)
    was = _alone(scene, drop)
    drop_alpha = _render(scene, tmp_path / "drop.exr")[..., 3]
    _restore(scene, was)
    assert bpy.ops.capilla.bake() == {"FINISHED"}  # headless: blocks by default
    assert bpy.ops.capilla.load() == {"FINISHED"}
    objects = _loaded(ext, scene)
    mesh = objects["mesh"]
    assert mesh.active_material.name == ext.load.MATERIAL
    bsdf = next(n for n in mesh.active_material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    assert bsdf.inputs["Transmission Weight"].default_value == 1.0
    assert bsdf.inputs["IOR"].default_value == pytest.approx(1.333, abs=1e-6)
    assert bsdf.inputs["Roughness"].default_value <= 0.05
    assert objects["pointcloud"].hide_render and not objects["pointcloud"].hide_viewport
    assert objects["volume"].hide_render and not objects["volume"].hide_viewport
    for name in ("Domain", "Drop"):
        assert bpy.data.objects[name].hide_render, name
    # Smooth normals: every face smooth, and the corners around a vertex share one normal (the
    # file's, when it has normals: then Blender holds them as custom normals).
    scene.frame_set(1)
    evaluated = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    assert len(evaluated.polygons) > 0
    assert all(p.use_smooth for p in evaluated.polygons)
    corner = np.array([tuple(n.vector) for n in evaluated.corner_normals])
    at = np.array([c.vertex_index for c in evaluated.loops])
    first = np.zeros((len(evaluated.vertices), 3))
    first[at[::-1]] = corner[::-1]  # each vertex's first corner (the last write wins)
    assert np.abs(corner - first[at]).max() < 1e-4
    ply = ext.export.cache_folder(scene) / "mesh" / "fluid_0001.ply"
    if re.search(rb"property \w+ nx\b", ply.read_bytes().split(b"end_header", 1)[0]):
        assert evaluated.has_custom_normals
    # The velocity Cycles' motion blur reads: a point attribute in m/s on the evaluated mesh.
    assert evaluated.attributes["velocity"].domain == "POINT"
    assert mesh.cycles.use_motion_blur

    full = _render(scene, tmp_path / "full.exr")
    was = _alone(scene, mesh)
    alone = _render(scene, tmp_path / "alone.exr")
    _restore(scene, was)
    # Same seed, same samples, same geometry: objects left out of the render change nothing.
    # Cycles is deterministic for a given scene on one device, so only float noise remains.
    assert np.abs(full - alone).max() < 1e-3
    # At frame 1 the liquid is the drop, as far as a lattice can say: capilla fills the lattice
    # nodes (spacing 2r) inside the sphere, so the outermost particles lie up to 2r inside it,
    # and the surface about r beyond them. So the liquid covers the drop's pixels less a rim of
    # 2r, and reaches at most r past them.
    inside = drop_alpha > 0.5
    liquid = full[..., 3] > 0.5
    per_metre = RES[0] / (2.0 * CAMERA_DISTANCE * np.tan(scene.camera.data.angle / 2.0))
    rim = int(np.ceil(2.0 * RADIUS * per_metre))
    core = _eroded(inside, rim)
    assert core.sum() > 20
    assert liquid[core].mean() > 0.95, liquid[core].mean()
    assert _eroded(~inside, int(np.ceil(RADIUS * per_metre)))[liquid].mean() < 0.05

    # Motion blur: the mesh object stands still and each frame has its own topology, so only
    # the `velocity` attribute can blur it. At frame 3 the drop falls at g t = 0.8 m/s, 3 cm in
    # a shutter of one frame, about 5 pixels here: its edges turn partly transparent.
    scene.frame_set(3)
    sharp = _render(scene, tmp_path / "sharp.exr")[..., 3]
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    blurred = _render(scene, tmp_path / "blurred.exr")[..., 3]

    def partial(alpha):
        return int(((alpha > 0.05) & (alpha < 0.95)).sum())

    assert partial(blurred) > 1.5 * partial(sharp), (partial(sharp), partial(blurred))


def _eroded(mask: np.ndarray, pixels: int) -> np.ndarray:
    """The pixels whose square neighbourhood of `pixels` either side lies wholly in the mask."""
    out = mask.copy()
    for dy in range(-pixels, pixels + 1):
        for dx in range(-pixels, pixels + 1):
            out &= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


def _artist_changes(objects) -> None:
    mat = bpy.data.materials.new("Artist's water")
    objects["mesh"].data.materials[0] = mat
    objects["mesh"].modifiers.new("Artist's smooth", "SMOOTH")
    objects["pointcloud"].hide_render = False  # the artist wants the spray in the picture
    objects["volume"].hide_viewport = True


def _assert_kept(objects) -> None:
    assert objects["mesh"].active_material.name == "Artist's water"
    assert [m.name for m in objects["mesh"].modifiers][-1] == "Artist's smooth"
    assert objects["pointcloud"].hide_render is False
    assert objects["volume"].hide_viewport is True


def test_load_free_and_rebake_keep_the_artists_changes(ext, tmp_path):
    scene = _drop_scene(tmp_path, frames=2)
    assert bpy.ops.capilla.bake() == {"FINISHED"}
    assert bpy.ops.capilla.load() == {"FINISHED"}
    objects = _loaded(ext, scene)
    names = {k: o.name for k, o in objects.items()}
    _artist_changes(objects)
    assert bpy.ops.capilla.load() == {"FINISHED"}
    again = _loaded(ext, scene)
    assert {k: o.name for k, o in again.items()} == names  # the same objects, not new ones
    _assert_kept(again)
    assert bpy.ops.capilla.free() == {"FINISHED"}
    _assert_kept(_loaded(ext, scene))
    assert not bpy.data.objects["Domain"].hide_render  # no liquid: the roles render again
    scene.frame_end = 3
    assert bpy.ops.capilla.bake() == {"FINISHED"}  # a finished bake updates what was loaded
    objects = _loaded(ext, scene)
    assert {k: o.name for k, o in objects.items()} == names
    _assert_kept(objects)
    assert objects["volume"].data.frame_duration == 3
    assert bpy.data.objects["Domain"].hide_render
    cache = ext.export.cache_folder(scene)
    scene.frame_set(3)
    with np.load(cache / "particles" / "fluid_0003.npz") as data:
        n = len(data["position"])
    cloud = objects["pointcloud"].evaluated_get(bpy.context.evaluated_depsgraph_get())
    assert len(cloud.data.points) == n
    # The artist's modifier runs after the cache's: the mesh it reads is frame 3's.
    assert objects["mesh"].modifiers[0].type == "MESH_SEQUENCE_CACHE"
    # A kind the artist deleted comes back alone, under the same root, reading the same file.
    bpy.data.objects.remove(objects["pointcloud"])
    assert bpy.ops.capilla.load() == {"FINISHED"}
    objects = _loaded(ext, scene)
    assert set(objects) == {"volume", "mesh", "pointcloud", "empty"}
    assert objects["mesh"].name == names["mesh"] and objects["mesh"].active_material
    assert objects["pointcloud"].parent == objects["empty"]
    assert objects["pointcloud"].hide_render  # new, so dressed as new
    assert len(bpy.data.cache_files) == 1


def test_ctrl_c_in_a_headless_bake_stops_with_a_message_and_resumes(ext, tmp_path):
    """A script that bakes the way the README says, interrupted like Ctrl-C in a terminal (SIGINT
    to its process group): the bake checkpoints, the script ends without a traceback, and Resume
    in another session finishes the cache."""
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import bpy
        bpy.ops.preferences.addon_enable(module={MODULE!r})
        prefs = bpy.context.preferences.addons[{MODULE!r}].preferences
        prefs.capilla_executable = {capilla_executable()!r}
        from pathlib import Path
        from scenes import drop_on_plane
        drop_on_plane(Path({str(tmp_path)!r}), frames=30)
        result = bpy.ops.capilla.bake()
        print("RESULT", sorted(result), flush=True)
        if result != {{"FINISHED"}}:
            sys.exit(130)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-u", "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell gives a command
    )
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("capilla: frame 2"):
            os.killpg(proc.pid, signal.SIGINT)
            break
    out, err = proc.communicate(timeout=120)
    out = "".join(lines) + out
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "Traceback" not in out, err[-3000:]
    assert "fluid particles at the start" in out  # estimated from the Water cube's volume
    assert "capilla: frame 1 (1/30)" in out and ", 64 particles" in out
    assert "capilla: bake interrupted after frame" in out and "Resume continues" in out, out
    assert "RESULT ['CANCELLED']" in out
    cache = tmp_path / "capilla_drop"
    assert json.loads((cache / "manifest.json").read_text())["complete"] is False
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "drop.blend"))
    assert bpy.ops.capilla.resume() == {"FINISHED"}  # blocks headless
    assert json.loads((cache / "manifest.json").read_text())["complete"] is True


def test_cancel_then_resume_without_timers(ext, tmp_path):
    from scenes import drop_on_plane

    scene = drop_on_plane(tmp_path, frames=6)
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = ext.ops.session.jobs.get(ext.export.cache_folder(scene))
    while job.poll() and job.frames_done < 2:  # the polling step, as the timer would call it
        pass
    assert bpy.ops.capilla.cancel() == {"FINISHED"}  # headless: waits for the checkpoint
    assert job.state == "CANCELLED"
    assert bpy.ops.capilla.resume() == {"FINISHED"}  # nobody polled the job in between
    manifest = json.loads((tmp_path / "capilla_drop" / "manifest.json").read_text())
    assert manifest["complete"] is True


def test_a_bad_scene_message_names_the_object(ext, tmp_path):
    _drop_scene(tmp_path)
    bpy.data.objects["Drop"].location = (0.0, 0.0, 2.0)  # wholly outside the domain
    with pytest.raises(RuntimeError, match=r'"Drop" \(fluid\.source\[0\]\)'):
        bpy.ops.capilla.bake()


def test_warnings_in_blender_terms(ext, tmp_path):
    scene = _drop_scene(tmp_path)
    table = ext.ops.session.table
    assert ext.export.build(scene, table).warnings == []
    bpy.data.objects["Drop"].location = (0.0, 0.0, 0.3)  # its upper half above the domain
    domain = bpy.data.objects["Domain"]
    domain.keyframe_insert("location", frame=1)
    domain.location.x = 0.05
    domain.keyframe_insert("location", frame=2)
    bpy.ops.mesh.primitive_plane_add(size=0.02, location=(0.0, 0.0, 0.25))
    nozzle = bpy.context.object
    nozzle.name, nozzle.capilla.role, nozzle.capilla.speed = "Nozzle", "EMITTER", 0.5
    nozzle.keyframe_insert("location", frame=1)
    nozzle.location.y = 0.05
    nozzle.keyframe_insert("location", frame=2)
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 0.01
    warnings = "\n".join(ext.export.build(scene, table).warnings)
    assert "Drop: about 50% of its bounding box lies outside the Domain" in warnings
    assert "Domain (the Domain) is animated" in warnings
    if not ext.schema.supports(table, "fluid.emitter", "disk", "keyframe"):
        # A capilla whose emitters move takes its keys instead (test_deforming_export.py).
        assert "Nozzle is animated, but capilla's emitters do not move" in warnings
    assert "gravity is 0.0981 m/s^2" in warnings and "set it to 980.7" in warnings


def test_lost_fluid_is_reported_and_another_blends_cache_needs_a_confirmation(ext, tmp_path):
    scene = _drop_scene(tmp_path, frames=4)
    bpy.data.objects["Drop"].location = (0.0, 0.0, DROP + 0.005)  # falls out of the bottom
    assert bpy.ops.capilla.bake() == {"FINISHED"}
    job = ext.ops.session.jobs.get(ext.export.cache_folder(scene))
    assert "of the fluid) left the Domain and were removed" in job.message, job.message
    cache = ext.export.cache_folder(scene)
    manifest = cache / "manifest.json"
    doc = json.loads(manifest.read_text())
    if ext.ops.session.accepts(capilla_executable(), "--blend-file"):
        assert doc["blend_file"] == bpy.data.filepath
    other = str(tmp_path / "elsewhere" / "other.blend")
    doc["blend_file"] = other
    manifest.write_text(json.dumps(doc))
    for op in (bpy.ops.capilla.load, bpy.ops.capilla.resume, bpy.ops.capilla.free):
        with pytest.raises(RuntimeError, match=f"was made by {other}, not by this file"):
            op()
    assert cache.exists()
    assert bpy.ops.capilla.free(other_blend=True) == {"FINISHED"}
    assert not cache.exists()


@pytest.mark.skipif(
    "--blend-file"
    not in subprocess.run(
        [capilla_executable(), "bake", "--help"], capture_output=True, text=True
    ).stdout,
    reason="this capilla's bake has no --blend-file: the manifest cannot name the .blend",
)
def test_the_bake_records_its_blend(ext, tmp_path):
    scene = _drop_scene(tmp_path)
    assert bpy.ops.capilla.bake() == {"FINISHED"}
    doc = json.loads((ext.export.cache_folder(scene) / "manifest.json").read_text())
    assert Path(doc["blend_file"]).resolve() == Path(bpy.data.filepath).resolve()
