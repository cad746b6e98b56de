"""Load a cache into Blender: the surface as a VDB volume sequence, the surface mesh and the
particles through the cache's USD export. `capilla mesh` and `capilla export` run first where
`capilla info --json` says the meshes or the USD file are stale, or where the cache's meshing
record names another kernel than the scene's Surface kernel (info's "unmeshed" counts frames
meshed with any settings as meshed: a changed kernel re-meshes the loaded range, and mesh's
own check skips the frames already meshed with the kernel asked for).

What Load makes is ready to render: the surface mesh shaded smooth (the file's normals when it
has them, Blender's smooth shading otherwise) with a water material, its `velocity` attribute
read in m/s for Cycles' motion blur; the point cloud and the level-set volume stay in the viewport
but out of the render; the Domain, Fluid and Emitter objects leave the render once a bake exists.

Loading again (and a bake that ends, and Free) updates those objects in place: their data, frame
range and attributes follow the cache, while materials, modifiers and visibility are the
artist's. Only an object of a kind that is missing (never loaded, or deleted) is made anew."""

from __future__ import annotations

import json
from pathlib import Path

import bpy

from . import export, layout, runner

TAG = "capilla_cache"  # custom property on loaded objects: the cache they show
KIND = "capilla_kind"  # "volume", "mesh", "pointcloud" or "empty" (the USD root)
HIDDEN = "capilla_hid_from_render"  # on role objects this extension took out of the render
MATERIAL = "capilla water"
USD_KINDS = ("mesh", "pointcloud", "empty")
HIDDEN_ROLES = ("DOMAIN", "FLUID", "EMITTER")  # what the liquid replaces in the picture

# The water material: the Principled BSDF's transmission at full weight, water's refractive
# index (1.333 at 20 degrees C for visible light) and a low roughness for a still surface.
WATER = {"Transmission Weight": 1.0, "IOR": 1.333, "Roughness": 0.02}


class LoadError(RuntimeError):
    pass


def _check(result: runner.Result, what: str) -> None:
    if result.returncode != 0:
        raise LoadError(f"{what} failed: {result.message}")


def info(exe: str, cache: Path) -> dict:
    """`capilla info --json`: its "stale" ({"unmeshed": frames, "export_current": bool}) says
    what is stale (the extension never decides it by itself), its "meshing" the last meshing
    run's record."""
    result = runner.run(exe, "info", str(cache), "--json")
    _check(result, "capilla info")
    try:
        found = json.loads(result.stdout)
        said = {"unmeshed", "export_current"} <= set(found["stale"])
    except (ValueError, KeyError, TypeError):
        said = False
    if not said:
        raise LoadError(f"{cache}: `capilla info --json` did not say what is stale")
    return found


DEFAULT_KERNEL = "isotropic"  # what `capilla mesh` uses without --kernel, and a record without one
_mesh_flags: dict[str, bool] = {}  # executable -> does its `mesh` take --kernel


def mesh_takes_kernel(exe: str) -> bool:
    """Does this capilla's `mesh` take --kernel? Asked once per executable, from its --help; an
    older capilla meshes as it always did."""
    if exe == runner.BLENDER_PYTHON:  # the capilla this extension carries was built with it
        return True
    if exe not in _mesh_flags:
        result = runner.run(exe, "mesh", "--help", timeout=60)
        _mesh_flags[exe] = result.returncode == 0 and "--kernel" in result.stdout
    return _mesh_flags[exe]


def scene_kernel(scene: bpy.types.Scene) -> str:
    return scene.capilla.surface_kernel.lower()


def _mesh_args(exe: str, found: dict, frames: list[int], kernel: str) -> list[str]:
    """`capilla mesh` arguments for what Load must mesh, or [] when nothing. The kernel the
    meshing record names (the record of the last run; none: isotropic) against the scene's: a
    change re-meshes the whole baked range."""
    unmeshed = found["stale"]["unmeshed"]
    record = found.get("meshing")
    meshed_with = (
        record.get("kernel", DEFAULT_KERNEL) if isinstance(record, dict) else DEFAULT_KERNEL
    )
    flag = []
    if (kernel != DEFAULT_KERNEL or meshed_with != kernel) and mesh_takes_kernel(exe):
        flag = ["--kernel", kernel]
        if meshed_with != kernel:
            unmeshed = frames
    if not unmeshed:
        return []
    span = f"{unmeshed[0]}:{unmeshed[-1]}"  # mesh skips the frames in it that are current
    return ["--frames", span, *flag]


def prepare(exe: str, cache: Path, kernel: str = DEFAULT_KERNEL) -> dict[int, Path]:
    """Mesh (with `kernel`, where this capilla has a choice) and export what the cache says is
    stale; returns the baked frames' particle files."""
    particles = layout.frame_files(cache, "particles")
    if not particles:
        raise LoadError(f"{cache}: no baked frames to load")
    found = info(exe, cache)
    mesh = _mesh_args(exe, found, sorted(particles), kernel)
    if mesh:
        _check(
            runner.run(exe, "mesh", str(cache), *mesh, "--progress", "none"),
            "capilla mesh",
        )
    if mesh or not found["stale"]["export_current"]:
        _check(runner.run(exe, "export", str(cache), "--progress", "none"), "capilla export")
    return particles


def loaded_objects(cache: Path) -> list[bpy.types.Object]:
    key = str(cache)
    return [o for o in bpy.data.objects if o.get(TAG) == key]


def _by_kind(cache: Path) -> dict[str, bpy.types.Object]:
    found: dict[str, bpy.types.Object] = {}
    for obj in sorted(loaded_objects(cache), key=lambda o: o.name):
        found.setdefault(obj.get(KIND, ""), obj)
    return found


def _remove(obj: bpy.types.Object) -> None:
    data = obj.data
    bpy.data.objects.remove(obj)
    if data is not None and data.users == 0:
        owner = {
            "Volume": bpy.data.volumes,
            "Mesh": bpy.data.meshes,
            "PointCloud": bpy.data.pointclouds,
        }.get(type(data).__name__)
        if owner is not None:
            owner.remove(data)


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


def _set_volume_frames(volume: bpy.types.Volume, cache: Path, frames: list[int]) -> None:
    """Cache frame N shows at scene frame N; the files are read again (a bake may have
    rewritten them under the same names)."""
    first, last = frames[0], frames[-1]
    volume.filepath = _path_for_blend(layout.frame_file(cache, "surface", first))
    volume.is_sequence = True
    volume.frame_start = first
    volume.frame_duration = last - first + 1
    # Blender reads file frame = scene frame - frame_start + 1 + frame_offset.
    volume.frame_offset = first - 1
    volume.sequence_mode = "CLIP"
    volume.grids.unload()


def load_volume(scene, cache: Path, frames: list[int], coll) -> bpy.types.Object:
    """The level set as a VDB sequence, shown in the viewport and left out of the render (it has
    no density grid: a volume shader renders nothing from it)."""
    volume = bpy.data.volumes.new(f"capilla_surface_{cache.name}")
    _set_volume_frames(volume, cache, frames)
    # Blender finds the velocity grid by its name ("vel") when it loads a frame's grids; naming it
    # before then is refused. Its values are m/s, not per frame.
    volume.velocity_unit = "SECOND"
    obj = bpy.data.objects.new(f"capilla_surface_{cache.name}", volume)
    scale = 1.0 / export.unit_scale(scene)
    obj.scale = (scale, scale, scale)
    obj[TAG] = str(cache)
    obj[KIND] = "volume"
    obj.hide_render = True
    coll.objects.link(obj)
    return obj


def import_usd(scene, cache: Path) -> list[bpy.types.Object]:
    """The surface mesh sequence and the point cloud from CACHE/fluid.usdc, under their root
    Xform (an empty); the volume comes in as VDB above, the colliders are the blend's own."""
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
    return new


def _cache_modifiers(obj: bpy.types.Object) -> list:
    return [m for m in obj.modifiers if m.type == "MESH_SEQUENCE_CACHE"]


def _reload_usd(objects: list[bpy.types.Object]) -> None:
    """Make the mesh sequence caches read CACHE/fluid.usdc again: export rewrites it in place,
    and Blender keeps an open file's stage until the cache file is reloaded."""
    seen = set()
    for obj in objects:
        for mod in _cache_modifiers(obj):
            cache_file = mod.cache_file
            if cache_file is None or cache_file.name in seen:
                continue
            seen.add(cache_file.name)
            # Setting the path to itself is not enough: Blender keeps the handle of an unchanged
            # path. The reload operator drops it and reads the file afresh.
            with bpy.context.temp_override(edit_cachefile=cache_file):
                bpy.ops.cachefile.reload()


def water_material() -> bpy.types.Material:
    """The extension's water material, made once per .blend and shared by its caches."""
    mat = bpy.data.materials.get(MATERIAL)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL)
    if mat.node_tree is None:  # Blender before 5.0 makes node trees on request
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for name, value in WATER.items():
        bsdf.inputs[name].default_value = value
    mat.diffuse_color = (0.6, 0.8, 1.0, 0.3)  # the viewport's solid shading
    return mat


def _dress(obj: bpy.types.Object) -> None:
    """A newly made object, as the artist first gets it: only here does the extension choose a
    material or visibility; an update never touches them."""
    kind = obj.get(KIND)
    if kind == "mesh":
        if not any(slot.material for slot in obj.material_slots):
            obj.data.materials.clear()
            obj.data.materials.append(water_material())
        _wire_motion_blur(obj)
    elif kind in ("pointcloud", "volume"):
        obj.hide_render = True  # a viewport aid: spheres and a level set render as clutter


def _wire_motion_blur(obj: bpy.types.Object) -> None:
    """Cycles blurs a mesh by its point-domain `velocity` attribute (units per second) when the
    scene's motion blur is on; the USD reader names the mesh's velocities so. Frames have their
    own topology: vertex interpolation between them would be wrong."""
    for mod in _cache_modifiers(obj):
        mod.use_vertex_interpolation = False
        mod.velocity_scale = 1.0
        if mod.cache_file is not None:
            mod.cache_file.velocity_unit = "SECOND"
    cycles = getattr(obj, "cycles", None)
    if cycles is not None:
        cycles.use_motion_blur = True
        cycles.use_deform_motion = True


def _link(obj: bpy.types.Object, coll) -> None:
    for c in list(obj.users_collection):
        c.objects.unlink(obj)
    coll.objects.link(obj)


def _adopt_usd(new: list[bpy.types.Object], have: dict, coll) -> list[bpy.types.Object]:
    """Keep the new objects of the kinds that are missing (dressed, under the root the artist
    already has, if any) and remove the rest of a fresh import."""
    kept = []
    shared = next((m.cache_file for o in have.values() for m in _cache_modifiers(o)), None)
    fresh = {m.cache_file for o in new for m in _cache_modifiers(o)}
    for obj in new:
        if obj.get(KIND) == "empty" or obj.get(KIND) in have:
            continue
        if shared is not None:  # one cache file per cache: the one the artist's objects read
            for mod in _cache_modifiers(obj):
                mod.cache_file = shared
        if obj.parent is not None and "empty" in have:
            world = obj.matrix_world.copy()
            obj.parent = have["empty"]
            obj.matrix_world = world
        _link(obj, coll)
        _dress(obj)
        kept.append(obj)
    for obj in new:
        if obj.get(KIND) == "empty" and "empty" not in have:
            _link(obj, coll)
            kept.append(obj)
        elif obj not in kept:
            _remove(obj)
    # bpy.data.cache_files has no remove(); batch_remove takes any data-block.
    unused = [c for c in fresh if c is not None and c.users == 0]
    if unused:
        bpy.data.batch_remove(unused)
    return kept


def hide_roles(scene: bpy.types.Scene) -> None:
    """Once a bake exists the liquid stands for the Domain box, the Fluid's start shape and the
    Emitter's nozzle: take them out of the render, once, so an artist who puts one back keeps it."""
    for role in HIDDEN_ROLES:
        for obj in export.role_objects(scene, role):
            if not obj.get(HIDDEN):
                obj[HIDDEN] = True
                obj.hide_render = True


def show_roles(scene: bpy.types.Scene) -> None:
    """After Free: the role objects this extension hid render again (there is no liquid)."""
    for role in HIDDEN_ROLES:
        for obj in export.role_objects(scene, role):
            if obj.get(HIDDEN):
                del obj[HIDDEN]
                obj.hide_render = False


def load(scene: bpy.types.Scene, exe: str, cache: Path) -> list[bpy.types.Object]:
    particles = prepare(exe, cache, scene_kernel(scene))
    frames = sorted(particles)
    if frames != list(range(frames[0], frames[-1] + 1)):
        raise LoadError(f"{cache}: the baked frames have gaps; resume the bake first")
    coll = _collection(scene, cache)
    have = _by_kind(cache)
    if "volume" in have:
        _set_volume_frames(have["volume"].data, cache, frames)
    else:
        have["volume"] = load_volume(scene, cache, frames, coll)
    if any(kind not in have for kind in USD_KINDS[:2]):
        _adopt_usd(import_usd(scene, cache), have, coll)
        have = _by_kind(cache)
    _reload_usd(list(have.values()))
    hide_roles(scene)
    return list(have.values())
