"""Small Blender scenes for the tests: a fluid cube above an obstacle plane inside a domain box,
coarse enough (r = 2 cm, 125 fluid particles) that a frame bakes in a few tens of milliseconds."""

from __future__ import annotations

from pathlib import Path

import bpy

RADIUS = 0.02
ADHESION = 2.5


def _cube(name: str, size: float, location, role: str):
    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    obj = bpy.context.object
    obj.name = name
    obj.capilla.role = role
    return obj


def drop_on_plane(folder: Path, frames: int = 4, name: str = "drop") -> bpy.types.Scene:
    """Save the blend as folder/NAME.blend, so the cache defaults to //capilla_NAME/."""
    scene = bpy.context.scene
    domain = _cube("Domain", 1.0, (0.0, 0.0, 0.4), "DOMAIN")
    domain.scale = (1.0, 1.0, 1.2)
    _cube("Water", 0.2, (0.0, 0.0, 0.35), "FLUID")
    bpy.ops.mesh.primitive_plane_add(size=0.8, location=(0.0, 0.0, 0.1))
    plane = bpy.context.object
    plane.name = "Board"
    plane.capilla.role = "OBSTACLE"
    plane.capilla.adhesion = ADHESION
    scene.capilla.fluid_particle_radius = RADIUS
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.fps, scene.render.fps_base = 24, 1.001
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"{name}.blend"))
    return scene
