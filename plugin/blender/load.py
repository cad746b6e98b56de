"""Load a cache into Blender: the surface as a VDB volume sequence, the surface mesh and the
particles through the cache's USD export. `capilla mesh` and `capilla export` run first where
`capilla info --json` says the meshes or the USD file are stale. Loading again replaces what an
earlier load brought in, so the objects follow a bake that has gone on."""

from __future__ import annotations

import json
from pathlib import Path

import bpy

from . import export, layout, runner

TAG = "capilla_cache"  # custom property on loaded objects: the cache they show
KIND = "capilla_kind"


class LoadError(RuntimeError):
    pass


def _check(result: runner.Result, what: str) -> None:
    if result.returncode != 0:
        raise LoadError(f"{what} failed: {result.message}")


def stale(exe: str, cache: Path) -> dict:
    """What the cache says is stale ({"unmeshed": frames, "export_current": bool}), from
    `capilla info --json`: the extension never decides it by itself."""
    result = runner.run(exe, "info", str(cache), "--json")
    _check(result, "capilla info")
    try:
        return json.loads(result.stdout)["stale"]
    except (ValueError, KeyError, TypeError):
        raise LoadError(f"{cache}: `capilla info --json` did not say what is stale") from None


def prepare(exe: str, cache: Path) -> dict[int, Path]:
    """Mesh and export what the cache says is stale; returns the baked frames' particle files."""
    particles = layout.frame_files(cache, "particles")
    if not particles:
        raise LoadError(f"{cache}: no baked frames to load")
    todo = stale(exe, cache)
    unmeshed = todo["unmeshed"]
    if unmeshed:
        frames = f"{unmeshed[0]}:{unmeshed[-1]}"  # mesh skips the frames in it that are current
        _check(
            runner.run(exe, "mesh", str(cache), "--frames", frames, "--progress", "none"),
            "capilla mesh",
        )
    if unmeshed or not todo["export_current"]:
        _check(runner.run(exe, "export", str(cache), "--progress", "none"), "capilla export")
    return particles


def loaded_objects(cache: Path) -> list[bpy.types.Object]:
    key = str(cache)
    return [o for o in bpy.data.objects if o.get(TAG) == key]


def _remove(objects: list[bpy.types.Object]) -> None:
    for obj in objects:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0:
            if isinstance(data, bpy.types.Volume):
                bpy.data.volumes.remove(data)
            elif isinstance(data, bpy.types.Mesh):
                bpy.data.meshes.remove(data)


def _path_for_blend(path: Path) -> str:
    """Relative to the .blend when it is saved, so blend and cache can move together."""
    return bpy.path.relpath(str(path)) if bpy.data.filepath else str(path)


def _collection(scene: bpy.types.Scene, cache: Path) -> bpy.types.Collection:
    name = f"capilla {cache.name}"
    coll = bpy.data.collections.get(name)
    if coll is None:
        coll = bpy.data.collections.new(name)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def load_volume(scene, cache: Path, frames: list[int], coll) -> bpy.types.Object:
    """The level set as a VDB sequence: cache frame N shows at scene frame N."""
    first, last = frames[0], frames[-1]
    volume = bpy.data.volumes.new(f"capilla_surface_{cache.name}")
    volume.filepath = _path_for_blend(layout.frame_file(cache, "surface", first))
    volume.is_sequence = True
    volume.frame_start = first
    volume.frame_duration = last - first + 1
    # Blender reads file frame = scene frame - frame_start + 1 + frame_offset.
    volume.frame_offset = first - 1
    volume.sequence_mode = "CLIP"
    # Blender finds the velocity grid by its name ("vel") when it loads a frame's grids; naming it
    # before then is refused. Its values are m/s, not per frame.
    volume.velocity_unit = "SECOND"
    obj = bpy.data.objects.new(f"capilla_surface_{cache.name}", volume)
    scale = 1.0 / export.unit_scale(scene)
    obj.scale = (scale, scale, scale)
    obj[TAG] = str(cache)
    obj[KIND] = "volume"
    coll.objects.link(obj)
    return obj


def load_usd(scene, cache: Path, coll) -> list[bpy.types.Object]:
    """The surface mesh sequence and the point cloud from CACHE/fluid.usdc (the volume comes in
    as VDB above; the colliders are the blend's own objects)."""
    before = set(bpy.data.objects)
    result = bpy.ops.wm.usd_import(
        filepath=str(cache / layout.name("usd")),
        scale=1.0 / export.unit_scale(scene),
        set_frame_range=False,
        import_volumes=False,
        import_cameras=False,
        import_lights=False,
        prim_path_mask="/Fluid/Particles,/Fluid/Surface",
        relative_path=bool(bpy.data.filepath),
    )
    if "FINISHED" not in result:
        raise LoadError(f"{cache / layout.name('usd')}: Blender could not import the USD file")
    new = [o for o in bpy.data.objects if o not in before]
    for obj in new:
        obj[TAG] = str(cache)
        obj[KIND] = obj.type.lower()
        for c in list(obj.users_collection):
            c.objects.unlink(obj)
        coll.objects.link(obj)
    return new


def load(scene: bpy.types.Scene, exe: str, cache: Path) -> list[bpy.types.Object]:
    particles = prepare(exe, cache)
    frames = sorted(particles)
    if frames != list(range(frames[0], frames[-1] + 1)):
        raise LoadError(f"{cache}: the baked frames have gaps; resume the bake first")
    _remove(loaded_objects(cache))
    coll = _collection(scene, cache)
    return [load_volume(scene, cache, frames, coll), *load_usd(scene, cache, coll)]
