"""The Blender scene as a capilla scene: CACHE/scene.toml (paths relative to it) and the role
objects' evaluated meshes (modifiers applied, world space, Blender's unit scale honoured) in
CACHE/input/. The folder is self-contained: `capilla bake CACHE/scene.toml` bakes it anywhere.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from . import layout, scenefile, schema


class ExportError(ValueError):
    """A scene that cannot become a capilla scene; the message is for the artist."""


@dataclass
class Exported:
    doc: dict
    meshes: dict[str, tuple[np.ndarray, np.ndarray]]  # input/NAME.ply -> (vertices, triangles)
    warnings: list[str] = field(default_factory=list)
    # input/NAME.deform.npz -> (times (F,), points (F, V, 3) float32, triangles (T, 3))
    deforms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)  # "fluid.source[0]" -> object name
    particles: int = 0  # the fluid sources' particles at the start, estimated from their volume


def unit_scale(scene: bpy.types.Scene) -> float:
    """Metres per Blender unit."""
    units = scene.unit_settings
    return 1.0 if units.system == "NONE" else float(units.scale_length)


def fps(scene: bpy.types.Scene) -> float:
    render = scene.render
    return render.fps / scenefile.f32_value(render.fps_base)


def default_cache_dir() -> str:
    stem = bpy.path.display_name_from_filepath(bpy.data.filepath) or "untitled"
    return f"//capilla_{bpy.path.clean_name(stem)}/"


def cache_folder(scene: bpy.types.Scene) -> Path:
    """Scene.capilla.cache_dir, absolute; raises ExportError for an unsaved file whose cache
    would be relative to it."""
    text = scene.capilla.cache_dir or default_cache_dir()
    if text.startswith("//") and not bpy.data.filepath:
        raise ExportError(
            "Save the .blend file first: the cache folder is next to it "
            f"({text}), or set an absolute cache folder"
        )
    return Path(bpy.path.abspath(text)).resolve()


def is_animated(obj: bpy.types.Object) -> bool:
    """Does the object (or a parent) move: keyframes, drivers or constraints."""
    while obj is not None:
        anim = obj.animation_data
        if anim is not None and (anim.action is not None or len(anim.drivers)):
            return True
        if len(obj.constraints):
            return True
        obj = obj.parent
    return False


def role_objects(scene: bpy.types.Scene, role: str) -> list[bpy.types.Object]:
    return sorted((o for o in scene.objects if o.capilla.role == role), key=lambda o: o.name)


STANDARD_GRAVITY = 9.80665  # m/s^2
DEFORM_SUFFIX = ".deform.npz"  # input/NAME.deform.npz beside a deforming obstacle's NAME.ply
_ITEM = re.compile(r"\b(fluid\.source|fluid\.emitter|boundary)\[(\d+)\]")


def item_names(scene: bpy.types.Scene, table: dict) -> dict[str, str]:
    """Which object each scene list item came from, in the order `build` writes them, so that
    capilla's messages (which name `fluid.source[0]`) can name the object instead."""
    names = {f"fluid.source[{i}]": o.name for i, o in enumerate(role_objects(scene, "FLUID"))}
    for i, obj in enumerate(role_objects(scene, "OBSTACLE")):
        names[f"boundary[{i}]"] = obj.name
    if schema.supports(table, "fluid.emitter", "disk"):
        for i, obj in enumerate(role_objects(scene, "EMITTER")):
            names[f"fluid.emitter[{i}]"] = obj.name
    return names


def name_objects(message: str, names: dict[str, str]) -> str:
    """`fluid.source[0].velocity: ...` -> `"Drop" (fluid.source[0]).velocity: ...`."""

    def sub(m: re.Match) -> str:
        name = names.get(m.group(0))
        return f'"{name}" ({m.group(0)})' if name else m.group(0)

    return _ITEM.sub(sub, message)


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def _mesh_arrays(obj: bpy.types.Object, depsgraph) -> tuple[np.ndarray, np.ndarray]:
    """The evaluated mesh (modifiers applied) in object space: vertices (N,3), triangles (M,3)."""
    verts, tris, _ = _evaluated(obj, depsgraph, triangles=True)
    return verts, tris


def _evaluated(obj, depsgraph, triangles: bool) -> tuple[np.ndarray, np.ndarray | None, tuple]:
    """The evaluated mesh in object space: vertices (N,3), triangles (M,3) when asked for, and
    its topology (each face's corner count and the corners' vertex indices), which a deforming
    obstacle keeps. The topology, not the triangles, is compared between frames: Blender may
    split a moving n-gon along another diagonal without any change the artist made."""
    evaluated = obj.evaluated_get(depsgraph)
    try:
        mesh = evaluated.to_mesh()
    except RuntimeError:
        mesh = None
    if mesh is None:
        raise ExportError(f"{obj.name}: a {obj.capilla.role.lower()} must be a mesh object")
    try:
        verts = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
        mesh.vertices.foreach_get("co", verts)
        sizes = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("loop_total", sizes)
        corners = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", corners)
        tris = None
        if triangles:
            mesh.calc_loop_triangles()
            tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
            mesh.loop_triangles.foreach_get("vertices", tris)
            tris = tris.reshape(-1, 3)
    finally:
        evaluated.to_mesh_clear()
    if tris is not None and len(tris) == 0:
        raise ExportError(f"{obj.name}: the mesh has no faces")
    return verts.reshape(-1, 3), tris, (sizes, corners)


def _transform(m: np.ndarray, verts: np.ndarray) -> np.ndarray:
    return verts @ m[:3, :3].T + m[:3, 3]


def _world_mesh(obj, depsgraph, scale: float) -> tuple[np.ndarray, np.ndarray]:
    verts, tris = _mesh_arrays(obj, depsgraph)
    world = _transform(_matrix(obj.evaluated_get(depsgraph).matrix_world), verts) * scale
    return world.astype(np.float32), tris


def _file_name(obj: bpy.types.Object, taken: set[str]) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", obj.name) or "object"
    folder = layout.name("input")
    name, n = f"{folder}/{stem}.ply", 1
    while name in taken:
        n += 1
        name = f"{folder}/{stem}_{n}.ply"
    taken.add(name)
    return name


def _value(p: schema.Param, value):
    if p.kind == "float":
        return scenefile.f32_value(value)
    if p.kind == "float_vector":
        return [scenefile.f32_value(x) for x in value]
    if p.kind == "int_vector":
        return [int(x) for x in value]
    if p.kind == "int":
        return int(value)
    if p.kind == "bool":
        return bool(value)
    return str(value)


def _set(doc: dict, key: str, value) -> None:
    *parents, last = key.split(".")
    node = doc
    for part in parents:
        node = node.setdefault(part, {})
    node[last] = value


def _drop_excluded(doc: dict, params: list[schema.Param]) -> None:
    """A key that is set drops the sibling keys it excludes (the panel holds them all)."""
    for p in params:
        *parents, key = p.key.split(".")
        node = doc
        for part in parents:
            node = node.get(part, {})
        if key in node:
            for sibling in p.excludes:
                node.pop(sibling, None)


def _item_settings(obj: bpy.types.Object, params: list[schema.Param]) -> dict:
    out = {}
    for p in params:
        value = getattr(obj.capilla, p.prop)
        if p.required and value == schema.UNSET:
            raise ExportError(f"{obj.name}: set its {p.label} ({p.description})")
        if p.nullable and value == schema.UNSET:
            continue
        out[p.prop] = _value(p, value)
    return out


def _domain(scene, depsgraph, scale: float, warn) -> dict:
    domains = role_objects(scene, "DOMAIN")
    if not domains:
        raise ExportError("No domain: mark one object (a box around the action) as Domain")
    if len(domains) > 1:
        names = ", ".join(o.name for o in domains)
        raise ExportError(f"More than one domain ({names}): mark exactly one object as Domain")
    obj = domains[0].evaluated_get(depsgraph)
    corners = _transform(_matrix(obj.matrix_world), np.array([list(c) for c in obj.bound_box]))
    corners *= scale
    if is_animated(domains[0]):
        warn(
            f"{obj.name} (the Domain) is animated, but capilla's domain does not move: its box "
            f"at frame {scene.frame_start} is used for the whole bake"
        )
    return {
        "min": [scenefile.f32_value(x) for x in corners.min(axis=0)],
        "max": [scenefile.f32_value(x) for x in corners.max(axis=0)],
    }


# Relative tolerances of "does not change" over the frame range. Blender evaluates in float32:
# an unchanged mesh comes back with the same bits, and a rotating matrix keeps M^T M to a few
# float32 epsilons (1.2e-7); a change below these is not one an obstacle made of particles of
# any size could show.
SHAPE_TOLERANCE = 1e-6  # of the mesh's extent, on any vertex coordinate (object space)
SCALE_TOLERANCE = 1e-5  # of the largest entry of M^T M (the matrix's squared scale and shear)


def may_deform(obj: bpy.types.Object) -> bool:
    """Can anything but the object's transform change its evaluated mesh: a modifier (armature,
    lattice, hooks, geometry nodes, Decimate...), shape keys, animated mesh data, or a parent
    that deforms its children without a modifier (Blender's legacy armature, lattice and curve
    parenting)? Only such objects are evaluated at every frame to look."""
    data = obj.data
    return bool(
        len(obj.modifiers)
        or getattr(data, "shape_keys", None) is not None
        or getattr(data, "animation_data", None) is not None
        or (obj.parent is not None and obj.parent_type in {"ARMATURE", "LATTICE", "CURVE"})
    )


@dataclass
class _Track:
    """One object followed over the frame range: its evaluated world matrix at every frame and,
    for an object that may deform, its object-space mesh (the same array for as long as it does
    not change, so a static one costs one copy of its vertices)."""

    obj: bpy.types.Object
    geometry: bool
    matrices: list = field(default_factory=list)  # mathutils.Matrix per frame
    verts: list[np.ndarray] = field(default_factory=list)
    tris: np.ndarray | None = None
    topology: tuple | None = None
    first: tuple[int, float] = (0, 0.0)  # the first frame sampled, the mesh's extent there
    deforms_at: int | None = None  # the first frame whose mesh differs from the one before

    def sample(self, frame: int, depsgraph) -> None:
        self.matrices.append(self.obj.evaluated_get(depsgraph).matrix_world.copy())
        if not self.geometry:
            return
        verts, tris, topology = _evaluated(self.obj, depsgraph, triangles=not self.verts)
        verts = verts.astype(np.float32)  # Blender's own precision: half the memory, no loss
        if not self.verts:
            self.verts, self.tris, self.topology = [verts], tris, topology
            self.first = (frame, float(np.ptp(verts, axis=0).max()) if len(verts) else 0.0)
            return
        if len(verts) != len(self.verts[0]) or not all(
            np.array_equal(a, b) for a, b in zip(topology, self.topology, strict=True)
        ):
            was = f"{len(self.verts[0])} vertices, {len(self.topology[0])} faces"
            now = f"{len(verts)} vertices, {len(topology[0])} faces"
            raise ExportError(
                f"{self.obj.name}: its mesh changes topology at frame {frame} ({now}; frame "
                f"{self.first[0]}: {was}): a deforming obstacle keeps its vertices and faces, "
                "so apply or remove what adds or removes them (Decimate, Remesh, geometry "
                "nodes, ...)"
            )
        last = self.verts[-1]
        same = np.array_equal(verts, last) or (
            float(np.abs(verts - last).max()) <= SHAPE_TOLERANCE * max(self.first[1], 1e-12)
        )
        if not same and self.deforms_at is None:
            self.deforms_at = frame
        self.verts.append(last if same else verts)

    @property
    def rescales(self) -> bool:
        """Does the world matrix stretch the mesh differently over time (scale or shear)? M^T M
        does not see the rotation, so it stays put exactly when the motion is rigid."""
        grams = [np.array(m.to_3x3().transposed() @ m.to_3x3()) for m in self.matrices]
        ref = np.abs(grams[0]).max()
        return any(np.abs(g - grams[0]).max() > SCALE_TOLERANCE * max(ref, 1e-12) for g in grams)

    @property
    def deforming(self) -> bool:
        return self.deforms_at is not None or self.rescales


def _sweep(scene, depsgraph, tracks: list[_Track], first: int, last: int) -> None:
    """Every frame of the range once, sampling every tracked object (one scene evaluation a
    frame for all of them), then back to the first frame."""
    if tracks:
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            for t in tracks:
                t.sample(frame, depsgraph)
        scene.frame_set(first)


def _keyframes(track: _Track, scale: float, rate: float) -> list[dict]:
    """One keyframe per frame from the evaluated world matrix: the rigid part (translation,
    XYZ Euler rotation); the object's scale at the first frame goes into its shape."""
    keys = []
    for i, m in enumerate(track.matrices):
        loc, rot, _ = m.decompose()
        keys.append(
            {
                "time": i / rate,
                "translation": [scenefile.f32_value(x) * scale for x in loc],
                "rotation_euler": [math.degrees(a) for a in rot.to_euler("XYZ")],
            }
        )
    return keys


def _deform_animation(track: _Track, scale: float, rate: float):
    """(times, points, triangles) of a deforming obstacle: its evaluated world mesh at every
    frame, in metres, times from the first frame."""
    points = np.empty((len(track.matrices), len(track.verts[0]), 3), dtype=np.float32)
    for i, (m, verts) in enumerate(zip(track.matrices, track.verts, strict=True)):
        points[i] = _transform(_matrix(m), verts) * scale
    times = np.arange(len(track.matrices), dtype=np.float64) / rate
    return times, points, track.tris


def build(scene: bpy.types.Scene, table: dict) -> Exported:
    """The capilla scene of a Blender scene (evaluated at its first frame)."""
    first, last = scene.frame_start, scene.frame_end
    if first < 0:
        raise ExportError(f"The frame range starts at {first}: capilla frames are >= 0")
    current = scene.frame_current
    scene.frame_set(first)
    try:
        return _build(scene, table, first, last)
    finally:
        scene.frame_set(current)


@dataclass
class _Context:
    """What the object exporters share: the evaluated scene, the unit scale, fps, the objects
    followed over the frame range, and what this capilla's scene model can take."""

    scene: bpy.types.Scene
    depsgraph: object
    scale: float
    rate: float  # frames per second
    first: int
    moving: bool  # keyframed obstacles
    deforming: bool  # boundary[].deform
    emitter_keys: bool  # fluid.emitter[].keyframe
    tracks: dict[str, _Track] = field(default_factory=dict)


def _tracks(ctx: _Context, obstacles: list, emitters: list, last: int) -> None:
    """Follow, over the frame range, every animated obstacle and emitter and, where this capilla
    takes deforming obstacles, every obstacle that may deform (may_deform: the only ones whose
    mesh is evaluated at every frame)."""
    for obj in obstacles:
        geometry = ctx.deforming and may_deform(obj)
        if geometry or is_animated(obj):
            ctx.tracks[obj.name] = _Track(obj, geometry)
    for obj in emitters:
        if is_animated(obj):
            ctx.tracks[obj.name] = _Track(obj, False)
    _sweep(ctx.scene, ctx.depsgraph, list(ctx.tracks.values()), ctx.first, last)


def _build(scene, table: dict, first: int, last: int) -> Exported:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    scale = unit_scale(scene)
    out = Exported({}, {}, names=item_names(scene, table))
    out.doc = _scene_settings(scene, table, depsgraph, first, last, out.warnings.append)
    roles = schema.role_params(table)
    taken: set[str] = set()
    emitting = role_objects(scene, "EMITTER") and schema.supports(table, "fluid.emitter", "disk")
    fluids = role_objects(scene, "FLUID")
    if not fluids and not emitting:
        raise ExportError(
            "No fluid: mark a closed mesh as Fluid, or add an Emitter (Physics > capilla > Role)"
        )
    sources = []
    for obj in fluids:
        path = _file_name(obj, taken)
        out.meshes[path] = _world_mesh(obj, depsgraph, scale)
        _warn_clipped(obj, out.meshes[path][0], out.doc["scene"]["domain"], out.warnings)
        out.particles += _lattice_count(*out.meshes[path], out.doc)
        sources.append({"shape": "mesh", "path": path, **_item_settings(obj, roles["FLUID"])})
    _set(out.doc, "fluid.source", sources)
    ctx = _Context(
        scene,
        depsgraph,
        scale,
        fps(scene),
        first,
        moving=schema.supports(table, "boundary", "mesh", "keyframe"),
        deforming=schema.supports(table, "boundary", "mesh", "deform"),
        emitter_keys=bool(emitting) and schema.supports(table, "fluid.emitter", "disk", "keyframe"),
    )
    obstacles, emitters = role_objects(scene, "OBSTACLE"), role_objects(scene, "EMITTER")
    _tracks(ctx, obstacles, emitters if emitting else [], last)
    boundaries = [
        _boundary(obj, ctx, out, _file_name(obj, taken), roles["OBSTACLE"]) for obj in obstacles
    ]
    if boundaries:
        out.doc["boundary"] = boundaries
    if emitters and not emitting:
        out.warnings.append(
            f"{', '.join(o.name for o in emitters)}: this capilla has no emitters; ignored"
        )
    elif emitters:
        domain = out.doc["scene"]["domain"]
        items = [_emitter(obj, ctx, roles["EMITTER"], domain, out.warnings) for obj in emitters]
        _set(out.doc, "fluid.emitter", items)
    return out


def _lattice_count(verts: np.ndarray, tris: np.ndarray, doc: dict) -> int:
    """About how many particles capilla fills a closed mesh with: its volume (the divergence
    theorem over its triangles) over the lattice cell, (2r)^3."""
    radius = doc.get("fluid", {}).get("particle_radius")
    if not radius:
        return 0
    a, b, c = (verts[tris[:, k]].astype(np.float64) for k in range(3))
    volume = abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum())) / 6.0
    return round(volume / (2.0 * radius) ** 3)


def _outside(lo: np.ndarray, hi: np.ndarray, domain: dict) -> float:
    """The fraction of the box lo..hi outside the domain box (0 inside, 1 wholly outside)."""
    size = np.maximum(hi - lo, 1e-12)
    inside = np.clip(np.minimum(hi, domain["max"]) - np.maximum(lo, domain["min"]), 0.0, None)
    return float(1.0 - np.prod(inside / size))


def _warn_clipped(obj, verts: np.ndarray, domain: dict, warnings: list[str]) -> None:
    """capilla fills only the part of a fluid inside the domain, silently: say so here."""
    share = _outside(verts.min(axis=0), verts.max(axis=0), domain)
    if share > 1e-3:
        warnings.append(
            f"{obj.name}: about {share:.0%} of its bounding box lies outside the Domain; "
            "only the fluid inside the Domain is baked (enlarge the Domain to keep it all)"
        )


def _gravity(scene, warn) -> list[float]:
    """Blender's gravity is in scene units per s^2: with a unit scale it is scaled like every
    length, which turns Earth's -9.81 in a centimetre scene into -0.0981 m/s^2. Say so."""
    scale = unit_scale(scene)
    if not scene.use_gravity:
        return [0.0, 0.0, 0.0]
    gravity = [float(g) * scale for g in scene.gravity]
    g = math.sqrt(sum(x * x for x in gravity))
    if scale != 1.0 and abs(g - STANDARD_GRAVITY) > 0.05 * STANDARD_GRAVITY:
        blender_g = g / scale
        warn(
            f"gravity is {g:.4g} m/s^2: Scene > Gravity ({blender_g:.4g} units/s^2) times the "
            f"unit scale {scale:g}; for Earth's gravity set it to "
            f"{STANDARD_GRAVITY / scale:.4g} units/s^2"
        )
    return gravity


def _scene_settings(scene, table: dict, depsgraph, first: int, last: int, warn) -> dict:
    """The scene document's own keys: Blender's fps, frames, gravity and domain, then every
    scene key the artist set in the panel."""
    scale = unit_scale(scene)
    gravity = _gravity(scene, warn)
    name = bpy.path.display_name_from_filepath(bpy.data.filepath) or scene.name
    doc: dict = {
        "scene": {
            "name": name,
            "fps": fps(scene),
            "frames": [first, last],
            "gravity": [scenefile.f32_value(g) for g in gravity],
            "domain": _domain(scene, depsgraph, scale, warn),
        }
    }
    params = schema.scene_params(table)
    for p in params:
        value = getattr(scene.capilla, p.prop)
        if p.nullable and value == schema.UNSET:
            continue
        _set(doc, p.key, _value(p, value))
    _drop_excluded(doc, params)
    _set(doc, "output.cache", ".")  # the scene file lies in its cache folder
    return doc


def _boundary(obj, ctx: _Context, out: Exported, path: str, params) -> dict:
    """One obstacle: its mesh into `out.meshes[path]` and its scene item. A deforming one (its
    evaluated mesh, or its scale, changes over the frame range) gets its first-frame world mesh
    and a vertex-animation file (`deform`); a rigidly animated one its mesh in its own space and
    one keyframe a frame; any other its world mesh."""
    item = {"name": obj.name, "shape": "mesh", "path": path}
    item.update(_item_settings(obj, params))
    track = ctx.tracks.get(obj.name)
    if track is not None and track.deforming and ctx.deforming:
        if not track.geometry:  # its shape holds, but its scale changes
            verts, track.tris = _mesh_arrays(obj, ctx.depsgraph)
            track.verts = [verts] * len(track.matrices)
        times, points, tris = _deform_animation(track, ctx.scale, ctx.rate)
        deform = path.removesuffix(".ply") + DEFORM_SUFFIX
        out.meshes[path] = (points[0], tris)
        out.deforms[deform] = (times, points, tris)
        item["deform"] = deform
        return item
    if is_animated(obj) and ctx.moving:
        verts, tris = _mesh_arrays(obj, ctx.depsgraph)
        _, _, size = track.matrices[0].decompose()
        out.meshes[path] = ((verts * np.array(size) * ctx.scale).astype(np.float32), tris)
        item["keyframe"] = _keyframes(track, ctx.scale, ctx.rate)
        if track.rescales:
            out.warnings.append(
                f"{obj.name}'s scale changes during the frame range; capilla moves obstacles as "
                f"rigid bodies, at their frame {ctx.first} size"
            )
        return item
    if is_animated(obj):
        out.warnings.append(
            f"{obj.name} is animated, but this capilla bakes static obstacles only: "
            f"it stays where it is at frame {ctx.first}"
        )
    out.meshes[path] = _world_mesh(obj, ctx.depsgraph, ctx.scale)
    return item


def _emitter(obj, ctx: _Context, params, domain: dict, warnings: list[str]) -> dict:
    """A disk emitter from an object: centred at its origin, facing its local +Z, with half its
    larger x/y dimension (at the first frame) as the radius. An animated one, where this capilla
    moves emitters, is that disk in its own space (centre 0, normal +Z) with one keyframe a
    frame, as a keyframed obstacle's mesh is."""
    ev = obj.evaluated_get(ctx.depsgraph)
    m = ev.matrix_world
    axis = (m.to_3x3() @ Vector((0.0, 0.0, 1.0))).normalized()
    radius = 0.5 * max(ev.dimensions.x, ev.dimensions.y) * ctx.scale
    if radius <= 0:
        raise ExportError(f"{obj.name}: an emitter needs a size (its radius is half of it)")
    centre = [float(x) * ctx.scale for x in m.translation]
    item = {"shape": "disk", "center": centre, "normal": [float(x) for x in axis]}
    item["radius"] = radius
    item.update(_item_settings(obj, params))
    track = ctx.tracks.get(obj.name)
    if track is not None and ctx.emitter_keys:
        item["center"], item["normal"] = [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]
        item["keyframe"] = _keyframes(track, ctx.scale, ctx.rate)
        if track.rescales:
            warnings.append(
                f"{obj.name}'s scale changes during the frame range; the emitter keeps its "
                f"frame {ctx.first} radius"
            )
    elif track is not None:
        warnings.append(
            f"{obj.name} is animated, but capilla's emitters do not move: it emits where "
            f"it is at frame {ctx.first} for the whole bake"
        )
    if _outside(np.array(centre), np.array(centre), domain) > 0:
        warnings.append(f"{obj.name}: the emitter lies outside the Domain; its fluid is removed")
    return item


def _npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def write(cache: Path, exported: Exported) -> Path:
    """CACHE/input/*.ply, the deforming obstacles' CACHE/input/*.deform.npz and
    CACHE/scene.toml; returns the scene file. Called only for a folder that holds no bake yet:
    files an earlier export wrote for objects that are gone or renamed are removed (capilla
    refuses to bake into a folder with files its scene does not use)."""
    if (cache / layout.name("manifest")).exists():
        raise ExportError(f"{cache} already holds a bake: Free it before exporting again")
    cache.mkdir(parents=True, exist_ok=True)
    folder = layout.name("input")
    for pattern, ours in (("*.ply", exported.meshes), (f"*{DEFORM_SUFFIX}", exported.deforms)):
        for old in (cache / folder).glob(pattern):
            if f"{folder}/{old.name}" not in ours:
                old.unlink()
    for rel, (verts, tris) in exported.meshes.items():
        scenefile.write_atomic(cache / rel, scenefile.ply_bytes(verts, tris))
    for rel, (times, points, tris) in exported.deforms.items():
        # The arrays of baker/deform_file.py's format (which checks them when the bake loads
        # them): Blender's process never imports capilla, so they are written here.
        data = _npz_bytes(times=times, points=points, faces=tris.astype(np.int32))
        scenefile.write_atomic(cache / rel, data)
    scene_file = cache / layout.name("scene")
    header = "# Written by the capilla Blender extension; bake it with `capilla bake scene.toml`.\n"
    scenefile.write_atomic(scene_file, (header + scenefile.to_toml(exported.doc)).encode("utf-8"))
    return scene_file
