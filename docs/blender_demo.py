"""The README's Blender picture: the demo drop (examples/drop_on_board) set up, baked and loaded
through the capilla extension in a headless Blender, rendered by Cycles on the CPU.

    make blender-extension
    .venv-bpy50/bin/python docs/blender_demo.py [--frame 48] [--samples 16] [-o FILE.png]

It installs dist/capilla-*.zip into a private user folder, builds the scene the way an artist
would (the board as an Obstacle, a sphere as the Fluid, a box as the Domain, the scene settings of
examples/drop_on_board/scene.toml on Scene.capilla), bakes through capilla.bake(blocking=True),
loads the result with capilla.load and renders the surface mesh at one frame.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "drop_on_board"
MODULE = "bl_ext.user_default.capilla"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frame", type=int, default=48)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--size", default="960x540")
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "blender_drop.png")
    parser.add_argument("--work", type=Path, help="folder for the .blend and its cache")
    parser.add_argument("--capilla", default=str(ROOT / ".venv" / "bin" / "capilla"))
    args = parser.parse_args()

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="capilla-bur-"))
    import bpy

    (zip_path,) = sorted((ROOT / "dist").glob("capilla-*.zip"))[-1:]
    bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo="user_default", enable_on_install=True
    )
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_enable(module=MODULE)
    bpy.context.preferences.addons[MODULE].preferences.capilla_executable = args.capilla

    example = tomllib.loads((EXAMPLE / "scene.toml").read_text())
    scene = bpy.context.scene
    first, last = example["scene"]["frames"]
    scene.frame_start, scene.frame_end = first, max(last, args.frame)
    scene.render.fps = int(example["scene"]["fps"])

    # Domain: the example's box.
    lo, hi = example["scene"]["domain"]["min"], example["scene"]["domain"]["max"]
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    domain = bpy.context.object
    domain.name = "Domain"
    domain.location = [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
    domain.scale = [b - a for a, b in zip(lo, hi, strict=True)]
    domain.capilla.role = "DOMAIN"
    domain.hide_render = True
    domain.display_type = "BOUNDS"

    # Obstacle: the example's board mesh, with its adhesion and friction.
    (board_item,) = example["boundary"]
    bpy.ops.wm.obj_import(filepath=str(EXAMPLE / board_item["path"]), forward_axis="Y", up_axis="Z")
    board = bpy.context.selected_objects[0]
    board.name = "Board"
    board.capilla.role = "OBSTACLE"
    board.capilla.adhesion = board_item["adhesion"]
    board.capilla.friction = board_item["friction"]

    # Fluid: the example's sphere as a closed mesh.
    (source,) = example["fluid"]["source"]
    bpy.ops.mesh.primitive_ico_sphere_add(
        subdivisions=4, radius=source["radius"], location=source["center"]
    )
    drop = bpy.context.object
    drop.name = "Drop"
    drop.capilla.role = "FLUID"
    drop.hide_render = True

    fluid = example["fluid"]
    scene.capilla.fluid_particle_radius = fluid["particle_radius"]
    scene.capilla.fluid_viscosity = fluid["viscosity"]
    scene.capilla.fluid_surface_tension_cohesion = fluid["surface_tension"]["cohesion"]
    scene.capilla.fluid_surface_tension_curvature = fluid["surface_tension"]["curvature"]
    scene.capilla.time_step_dt_max = example["time_step"]["dt_max"]

    work = args.work or Path(tempfile.mkdtemp(prefix="capilla-demo-"))
    work.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(work / "drop.blend"))
    started = time.monotonic()
    bpy.ops.capilla.bake(blocking=True)
    print(f"baked in {time.monotonic() - started:.1f} s")
    bpy.ops.capilla.load()

    cache = str(work / "capilla_drop")
    loaded = [o for o in bpy.data.objects if o.get("capilla_cache") == cache]
    water = bpy.data.materials.new("water")
    water.use_nodes = True
    bsdf = water.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.35, 0.6, 0.95, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.05
    bsdf.inputs["Transmission Weight"].default_value = 0.6
    bsdf.inputs["IOR"].default_value = 1.33
    for obj in loaded:
        if obj.type == "MESH":
            obj.data.materials.append(water)
            for poly in obj.data.polygons:
                poly.use_smooth = True
        elif obj.type in {"VOLUME", "POINTCLOUD"}:
            obj.hide_render = True
    wood = bpy.data.materials.new("board")
    wood.use_nodes = True
    wood.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (
        0.55,
        0.42,
        0.3,
        1.0,
    )
    board.data.materials.append(wood)

    bpy.ops.object.camera_add(location=(3.4, -3.4, 2.7))
    camera = bpy.context.object
    target = bpy.data.objects.new("target", None)
    target.location = (0.0, 0.0, 1.2)
    scene.collection.objects.link(target)
    track = camera.constraints.new("TRACK_TO")
    track.target = target
    camera.data.lens = 50
    scene.camera = camera
    bpy.ops.object.light_add(type="SUN", rotation=(0.7, 0.2, 0.6))
    bpy.context.object.data.energy = 3.0
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.8, 0.85, 0.9, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
    scene.world = world

    width, height = (int(x) for x in args.size.split("x"))
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(args.output)
    scene.frame_set(args.frame)
    started = time.monotonic()
    bpy.ops.render.render(write_still=True)
    print(f"rendered frame {args.frame} in {time.monotonic() - started:.1f} s: {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
