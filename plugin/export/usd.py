"""USD export of a cache (its layout: baker/cache.py).

One stage, default CACHE/fluid.usdc (.usda is accepted):
  /Fluid/Particles  UsdGeom.Points: points, velocities (m/s), widths = particle diameter, ids
                    (the schema's own `ids`, and a primvar `id` that DCCs import as an attribute)
  /Fluid/Surface    UsdGeom.Mesh from mesh/*.ply: points, faceVertexCounts, faceVertexIndices,
                    velocities; every frame has its own topology sample
  /Fluid/Volume     UsdVol.Volume with OpenVDBAsset fields "surface" (fieldClass levelSet) and
                    "vel" (when the VDB holds it) whose filePath is time-sampled to
                    surface/fluid_####.vdb
  /Colliders/*      the scene's boundaries as meshes, for context (define_colliders); keyframed
                    ones in their own space under a transform, time-sampled when they move;
                    deforming ones (boundary[].deform) with time-sampled points, velocities and
                    extent from their vertex animation
all sampled at timeCode = frame number, timeCodesPerSecond = fps, metersPerUnit 1, upAxis Z; with
up_axis="Y" the stage says Y and /Fluid and /Colliders carry a -90 degree rotation about X (the
VDB files cannot be rotated, so the data stays Z-up and the transform turns it), which is how
Houdini, Maya and other Y-up tools see it standing the right way.
Asset paths are relative to the layer that holds them, so a cache folder can move.

`per_frame=True` writes one layer per frame under `<stem>_frames/` and a top stage that stitches
them as value clips (UsdUtils.StitchClips): a DCC then reads only the frames it shows. With a
Dask scheduler the frame layers are written by its workers (write_frame_layer), the same bytes.

Each layer is written under a temporary name, read back and renamed into place; a full disk ends
in DiskFull (exit 3) and leaves the layers written before it as they were.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sys
import time
import uuid
from pathlib import Path

import numpy as np

from baker.cache import USD, USD_SUFFIXES, Cache, Manifest, atomic_path, damaged, frame_key
from baker.errors import CacheError, DiskFull
from baker.motion import collider_transforms
from meshing import openvdb_binding, vdb
from plugin.export.wetness import collider_wetness, object_wetness, wetness_frames
from plugin.tools.cachetools import (
    collider_animations,
    colliders,
    meshed_frames,
    read_surface_mesh,
    select_frames,
    surface_frames,
)
from plugin.tools.guards import stale_temporaries

FLUID_COLOR = (0.25, 0.55, 0.9)
COLLIDER_COLOR = (0.6, 0.6, 0.6)
UP_AXES = ("Z", "Y")
_INT32_MAX = 2**31 - 1
_PARTS = ("topology", "manifest")  # the layers a per-frame stage has beside it
_NO_SPACE = (os.strerror(errno.ENOSPC), os.strerror(errno.EDQUOT))


def _pxr():
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdUtils, UsdVol, Vt
    except ImportError as e:  # usd-core is a dependency; say so instead of a traceback
        raise CacheError(f"USD export needs usd-core (pip install usd-core): {e}") from None
    return Gf, Sdf, Tf, Usd, UsdGeom, UsdUtils, UsdVol, Vt


def _vdb_grid_names(path: Path) -> list[str]:
    """Grid names in a VDB file, from its metadata only; the level set's alone when no OpenVDB
    binding is there to look."""
    try:
        openvdb_binding.binding()
    except openvdb_binding.VdbUnavailable:
        return [vdb.SURFACE]
    try:
        vdb.check_vdb_layout(path)
        return openvdb_binding.grid_names(path)
    except Exception as e:  # noqa: BLE001 - the binding raises plain RuntimeError/KeyError
        raise damaged(path, "VDB file", e) from None


def _relative_asset(target: Path, layer_dir: Path) -> str:
    """`./surface/fluid_0001.vdb` style path of `target` seen from the folder of a layer.
    The `./` (or `../`) prefix makes USD anchor it to the layer, not to a search path."""
    rel = os.path.relpath(target.resolve(), layer_dir.resolve()).replace(os.sep, "/")
    return rel if rel.startswith("../") else "./" + rel


def _extent(Vt, points: np.ndarray, pad: float = 0.0):
    if len(points) == 0:
        return Vt.Vec3fArray([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    lo = points.min(axis=0) - pad
    hi = points.max(axis=0) + pad
    return Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32))


def _set_stage_metadata(stage, first: int, last: int, plan: _Plan) -> None:
    _, _, _, _, UsdGeom, _, _, _ = _pxr()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if plan.up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(first)
    stage.SetEndTimeCode(last)
    stage.SetTimeCodesPerSecond(plan.fps)
    # framesPerSecond is what DCCs use for playback; timeCode = frame, so they are equal.
    stage.SetFramesPerSecond(plan.fps)
    layer = stage.GetRootLayer()
    layer.customLayerData = {
        "capilla": {
            "scene_name": plan.manifest.scene_name,
            "scene_sha256": plan.manifest.scene_sha256,
            "particle_radius_m": float(plan.manifest.particle_radius),
        }
    }


def _orient(xformable, up_axis: str) -> None:
    """Turn Z-up data Y-up: a -90 degree rotation about X takes +Z to +Y (and +Y to -Z)."""
    if up_axis == "Y":
        xformable.AddRotateXOp().Set(-90.0)


class _Plan:
    """What one export writes, shared by the single-file and per-frame paths (and sent to Dask
    workers, so it holds only plain data)."""

    def __init__(self, cache: Cache, frames: list[int], manifest: Manifest, up_axis: str):
        if up_axis not in UP_AXES:
            raise ValueError(f"up axis must be one of {', '.join(UP_AXES)}, not {up_axis!r}")
        self.cache = cache
        self.frames = frames
        self.manifest = manifest
        self.up_axis = up_axis
        self.radius_m = float(manifest.particle_radius)
        self.fps = float(manifest.fps)
        chosen = set(frames)
        self.meshed = [f for f in meshed_frames(cache) if f in chosen]
        self.surfaced = [f for f in surface_frames(cache) if f in chosen]
        self.vdb_grids: dict[int, list[str]] = {
            f: _vdb_grid_names(cache.surface(f)) for f in self.surfaced
        }
        self.has_velocity_grid = any(vdb.VELOCITY in g for g in self.vdb_grids.values())
        # The mesh attributes of the first meshed frame (a frame without a mesh gets them
        # empty, so every clip layer has the same attributes): name -> shape of one value.
        self.mesh_attributes: dict[str, tuple[int, ...]] = {}
        if self.meshed:
            first = read_surface_mesh(cache, self.meshed[0])
            self.mesh_attributes = {
                k: a.shape[1:] for k, a in first.items() if k in ("normal", *_PRIMVARS)
            }


def _define_prims(stage, plan: _Plan):
    """Prims and the attributes whose values never change (so every clip layer has the same
    prims, and a frame without a mesh still has a Surface prim with empty arrays)."""
    _, _, _, _, UsdGeom, _, UsdVol, _ = _pxr()
    fluid = UsdGeom.Xform.Define(stage, "/Fluid")
    _orient(fluid, plan.up_axis)
    stage.SetDefaultPrim(fluid.GetPrim())
    pts = UsdGeom.Points.Define(stage, "/Fluid/Particles")
    pts.CreateDisplayColorAttr([FLUID_COLOR])
    pts.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    out = {"points": pts}
    if plan.meshed:
        mesh = UsdGeom.Mesh.Define(stage, "/Fluid/Surface")
        # Closed marching-cubes surfaces are already fine: no subdivision, outward CCW faces.
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreateDisplayColorAttr([FLUID_COLOR])
        out["mesh"] = mesh
    if plan.surfaced:
        vol = UsdVol.Volume.Define(stage, "/Fluid/Volume")
        fields = {}
        for name, dtype, role, cls in (
            (vdb.SURFACE, "float", None, "levelSet"),
            (vdb.VELOCITY, "float3", "Vector", None),
        ):
            if name == vdb.VELOCITY and not plan.has_velocity_grid:
                continue
            asset = UsdVol.OpenVDBAsset.Define(stage, f"/Fluid/Volume/{name}")
            asset.CreateFieldNameAttr(name)
            asset.CreateFieldDataTypeAttr(dtype)
            if role:
                asset.CreateVectorDataRoleHintAttr(role)
            if cls:
                asset.CreateFieldClassAttr(cls)
            vol.CreateFieldRelationship(name, asset.GetPath())
            fields[name] = asset
        out["volume"] = vol
        out["fields"] = fields
    return out


def _write_frame(prims: dict, plan: _Plan, frame: int, layer_dir: Path) -> dict:
    """Author one frame's samples at timeCode = frame; returns counts for the summary."""
    _, Sdf, _, _, UsdGeom, _, _, Vt = _pxr()
    t = float(frame)
    p = plan.cache.read_frame(frame)
    pos = np.ascontiguousarray(p["position"], dtype=np.float32).reshape(-1, 3)
    vel = np.ascontiguousarray(p["velocity"], dtype=np.float32).reshape(-1, 3)
    ids = np.asarray(p["id"]).astype(np.int64)
    n = len(pos)
    pts = prims["points"]
    pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pos), t)
    pts.CreateVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(vel), t)
    widths = np.full(n, 2.0 * plan.radius_m, dtype=np.float32)
    pts.CreateWidthsAttr().Set(Vt.FloatArray.FromNumpy(widths), t)
    pts.CreateIdsAttr().Set(Vt.Int64Array.FromNumpy(ids), t)
    big = n > 0 and int(ids.max()) > _INT32_MAX
    pv = UsdGeom.PrimvarsAPI(pts).CreatePrimvar(
        "id",
        Sdf.ValueTypeNames.Int64Array if big else Sdf.ValueTypeNames.IntArray,
        UsdGeom.Tokens.vertex,
    )
    pv.Set(Vt.Int64Array.FromNumpy(ids) if big else Vt.IntArray.FromNumpy(ids.astype(np.int32)), t)
    _set_attributes(pts, p, n, t)
    # Points' extent includes the spheres' radius, as UsdGeom.Points.ComputeExtent does.
    pts.CreateExtentAttr().Set(_extent(Vt, pos, plan.radius_m), t)
    counts = {"particles": n, "vertices": 0, "triangles": 0}

    if "mesh" in prims:
        mesh = prims["mesh"]
        if frame in plan.meshed:
            m = read_surface_mesh(plan.cache, frame)
            v, f, mv = m["vertices"], m["faces"], m["velocity"]
        else:  # a frame not meshed shows no surface rather than holding the last one
            v = mv = np.zeros((0, 3), np.float32)
            f = np.zeros((0, 3), np.int32)
            m = {name: np.zeros((0, *shape)) for name, shape in plan.mesh_attributes.items()}
        if "normal" in m:
            mesh.CreateNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(_f32(m["normal"], 3)), t)
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        _set_attributes(mesh, m, len(v), t)
        mesh.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(v), t)
        mesh.CreateFaceVertexCountsAttr().Set(
            Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)), t
        )
        mesh.CreateFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(f.reshape(-1)), t)
        mesh.CreateVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(mv), t)
        mesh.CreateExtentAttr().Set(_extent(Vt, v), t)
        counts["vertices"], counts["triangles"] = len(v), len(f)

    if "volume" in prims:
        vol = prims["volume"]
        if frame in plan.vdb_grids:
            asset = Sdf.AssetPath(_relative_asset(plan.cache.surface(frame), layer_dir))
            grids = plan.vdb_grids[frame]
        else:
            asset, grids = Sdf.AssetPath(""), []
        for name, field in prims["fields"].items():
            field.CreateFilePathAttr().Set(asset if name in grids else Sdf.AssetPath(""), t)
        # The level set's narrow band hugs the surface; the particles bound it well enough.
        box = v if "mesh" in prims and len(v) else pos
        vol.CreateExtentAttr().Set(_extent(Vt, box, 2.0 * plan.radius_m), t)
    return counts


# The per-point attributes a frame may carry, as vertex primvars: name -> (USD type, width).
_PRIMVARS = {"speed": ("FloatArray", 1), "age": ("FloatArray", 1), "source": ("IntArray", 1)}
_PRIMVARS["color"] = ("Color3fArray", 3)


def _f32(a: np.ndarray, width: int) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32).reshape(-1, width)


def _set_attributes(prim, values: dict, n: int, t: float) -> None:
    """Vertex primvars speed, age, source and color of a Points or Mesh prim at time t, those
    `values` holds with one value a point (caches baked before them hold none)."""
    _, Sdf, _, _, UsdGeom, _, _, Vt = _pxr()
    api = UsdGeom.PrimvarsAPI(prim)
    for name, (kind, width) in _PRIMVARS.items():
        a = values.get(name)
        if a is None or len(a) != n:
            continue
        if kind == "IntArray":
            value = Vt.IntArray.FromNumpy(np.ascontiguousarray(a, dtype=np.int32).reshape(-1))
        elif width == 3:
            value = Vt.Vec3fArray.FromNumpy(_f32(a, 3))
        else:
            value = Vt.FloatArray.FromNumpy(_f32(a, 1).reshape(-1))
        pv = api.CreatePrimvar(name, getattr(Sdf.ValueTypeNames, kind), UsdGeom.Tokens.vertex)
        pv.Set(value, t)


def define_colliders(
    stage, cache: Cache, manifest: Manifest, up_axis: str = "Z", frames: list[int] = ()
) -> tuple[int, list[str]]:
    """/Colliders/<name>: each boundary of the scene as a mesh, under one /Colliders Xform that
    carries the up-axis rotation. A static boundary's mesh is in world space; a keyframed one's
    is in its own space with a transform op, time-sampled at each of `frames` for a moving one
    (the poses the bake stored); a deforming one's points are time-sampled at each of `frames`
    from its vertex-animation file. Returns (how many, the skipped ones' reasons)."""
    Gf, _, Tf, _, UsdGeom, _, _, Vt = _pxr()
    _orient(UsdGeom.Xform.Define(stage, "/Colliders"), up_axis)
    placed = collider_transforms(manifest.scene, manifest.frame_stats, frames)
    wet_frames = wetness_frames(cache, list(frames))
    deforming, unreadable = collider_animations(cache, manifest)
    skipped = list(unreadable.values())
    used: set[str] = set()
    n = 0
    for c in colliders(cache, manifest):
        if "skipped" in c:
            skipped.append(c["skipped"])
            continue
        if c["index"] in unreadable:
            continue
        name = Tf.MakeValidIdentifier(c["name"]) or "collider"
        base, k = name, 1
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        anim = deforming.get(c["index"])
        if anim is not None:  # its own triangles, the first pose as the mesh at rest
            c = {**c, "vertices": anim.points[0].astype(np.float32), "faces": anim.faces}
        mesh = UsdGeom.Mesh.Define(stage, f"/Colliders/{name}")
        v, f = c["vertices"], c["faces"]
        still = placed.get(c["index"], {}).get("static")
        wet = (
            collider_wetness(cache, c["index"], v, f, manifest.particle_radius, still)
            if wet_frames
            else None
        )
        if wet is not None:
            v, f = wet.vertices, wet.faces
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.reshape(-1)))
        mesh.CreateExtentAttr(_extent(Vt, v))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        # Containers are seen from inside and scanned meshes may be open: show both sides.
        mesh.CreateDoubleSidedAttr(True)
        mesh.CreateDisplayColorAttr([COLLIDER_COLOR])
        mesh.GetPrim().SetCustomDataByKey("capilla:inside", bool(c["inside"]))
        if wet is not None:
            _wetness_primvar(mesh, cache, wet, c["index"], wet_frames)
        if anim is not None:
            _deforming_points(mesh, anim, wet, manifest, frames)
        if c["index"] in placed:
            # USD multiplies row vectors: its matrix is the transpose of world = M @ [x, 1].
            op = mesh.AddTransformOp()
            where = placed[c["index"]]
            if "static" in where:
                op.Set(Gf.Matrix4d(where["static"].T.tolist()))
            for frame, m in where.get("frames", {}).items():
                op.Set(Gf.Matrix4d(m.T.tolist()), frame)
        n += 1
    return n, skipped


def _deforming_points(mesh, anim, wet, manifest: Manifest, frames) -> None:
    """A deforming collider's points, velocities and extent sampled at each frame, from its
    vertex animation at the frame's time (the bake's own clock, manifest.frame_time), so a DCC
    plays it with the liquid; through the wetness map's subdivision where it has one."""
    _, _, _, _, _, _, _, Vt = _pxr()
    for frame in frames:
        t = manifest.frame_time(frame)
        points, velocity = anim.pose(t), anim.velocity(t)
        if wet is not None:
            points, velocity = wet.posed(points), wet.posed(velocity)
        points = np.ascontiguousarray(points, dtype=np.float32)
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points), float(frame))
        velocity = np.ascontiguousarray(velocity, dtype=np.float32)
        mesh.CreateVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(velocity), float(frame))
        mesh.GetExtentAttr().Set(_extent(Vt, points), float(frame))


def _wetness_primvar(mesh, cache: Cache, wet, index: int, frames: list[int]) -> None:
    """The collider's vertex primvar `wetness` (0 dry to 1 wet), sampled at every frame that
    has a wetness file (plugin/export/wetness.py)."""
    _, Sdf, _, _, UsdGeom, _, _, Vt = _pxr()
    pv = UsdGeom.PrimvarsAPI(mesh.GetPrim()).CreatePrimvar(
        "wetness", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex
    )
    for frame in frames:
        values = object_wetness(cache, frame, index)
        if values is not None:
            pv.Set(Vt.FloatArray.FromNumpy(wet.at(values)), float(frame))


def _write_error(path: Path, reason: str) -> Exception:
    if any(text in reason for text in _NO_SPACE):
        return DiskFull(f"the disk is full: could not write {path}")
    return damaged(path, "USD layer (USD could not write it)", reason)


@contextlib.contextmanager
def _staged(path: Path):
    """Yield a temporary file name next to `path`, with its extension (USD picks the format by
    it), for USD to write a layer to; the file is then opened back (a crate file cut short does
    not open) and renamed into place through baker.cache.atomic_path. A copy of that layer this
    process already holds open is refreshed."""
    _, Sdf, Tf, _, _, _, _, _ = _pxr()
    with atomic_path(path) as tmp:
        staged = tmp.with_name(tmp.name + path.suffix)
        try:
            try:
                yield staged
                back = Sdf.Layer.OpenAsAnonymous(str(staged))
            except Tf.ErrorException as e:
                raise _write_error(path, str(e)) from None
            if back is None:
                raise _write_error(path, "the written layer does not open")
            os.replace(staged, tmp)
        finally:
            staged.unlink(missing_ok=True)
    held = Sdf.Layer.Find(str(path))
    if held is not None:
        held.Reload(True)


def _export_layer(stage, path: Path) -> None:
    """Write an in-memory stage's root layer to `path` (see _staged)."""
    with _staged(path) as staged:
        if not stage.GetRootLayer().Export(str(staged)):
            raise _write_error(path, "Export returned false")


def write_frame_layer(plan: _Plan, frame: int, layer: Path) -> dict:
    """One frame's clip layer at `layer` (per-frame export; runs on a Dask worker too). Returns
    the frame's counts."""
    _, _, _, Usd, _, _, _, _ = _pxr()
    stage = Usd.Stage.CreateInMemory()
    _set_stage_metadata(stage, frame, frame, plan)
    prims = _define_prims(stage, plan)
    counts = _write_frame(prims, plan, frame, layer.parent)
    _export_layer(stage, layer)
    return counts


def _usd_path(cache: Cache, usd: str | Path | None) -> Path:
    path = cache.usd_path if usd is None else Path(usd)
    if path.suffix not in USD_SUFFIXES:
        raise CacheError(f"{path}: the USD file must end in {', '.join(USD_SUFFIXES)}")
    if path.is_dir():
        raise CacheError(f"{path}: a folder; name the USD file to write, e.g. {path / USD}")
    return path


def _stage_files(path: Path) -> tuple[set[str], re.Pattern]:
    """(the names an export to `path` writes beside it, the pattern of its clip layers' names
    in <stem>_frames/)."""
    beside = {path.name} | {path.with_name(f"{path.stem}.{k}{path.suffix}").name for k in _PARTS}
    return beside, re.compile(rf"{re.escape(path.stem)}_\d{{4,}}{re.escape(path.suffix)}")


def _remove_stale_temporaries(path: Path) -> list[Path]:
    """Temporaries a killed export to `path` left (NAME.tmp-PID.usdc, as big as the layer),
    beside the stage and among its clip layers: only the names this export writes, only those
    whose writer is dead."""
    beside, clip = _stage_files(path)
    stale = stale_temporaries(path.parent, beside.__contains__)
    stale += stale_temporaries(path.parent / f"{path.stem}_frames", clip.fullmatch)
    for p in stale:
        p.unlink()
    return stale


def _frame_layers(plan: _Plan, clips: dict[int, Path], scheduler: str | None, advance) -> None:
    """Write every frame's clip layer, here or on the workers of a Dask scheduler (which must
    see the cache at the same path); `advance(frame, counts)` as each one is done."""
    if scheduler is None:
        for f, clip in clips.items():
            advance(f, write_frame_layer(plan, f, clip))
        return
    from plugin.farm.cluster import dask_client, finished

    run = uuid.uuid4().hex[:8]  # keys of this export only: a scheduler keeps finished keys
    with dask_client(scheduler) as client:
        futures = {
            client.submit(write_frame_layer, plan, f, clip, key=f"capilla-usd-{run}-{f}"): f
            for f, clip in clips.items()
        }
        for fut, counts in finished(futures):
            advance(futures[fut], counts)


def _stitch(path: Path, clips: dict[int, Path], plan: _Plan) -> tuple[int, list[str]]:
    """The top stage of a per-frame export, as UsdUtils.StitchClips lays it out (a topology
    layer as its sublayer, a clip manifest, value-clip metadata on /Fluid), but each of the
    three layers written under a temporary name and renamed into place (_staged), so a full
    disk leaves an earlier export's layers whole."""
    _, Sdf, _, Usd, _, UsdUtils, _, Vt = _pxr()
    frames = sorted(clips)
    files = [str(clips[f]) for f in frames]
    topology_path = path.with_name(f"{path.stem}.topology{path.suffix}")
    manifest_path = path.with_name(f"{path.stem}.manifest{path.suffix}")
    with _staged(topology_path) as staged:
        topology = Sdf.Layer.CreateNew(str(staged))
        UsdUtils.StitchClipsTopology(topology, files)  # saves it
    with _staged(manifest_path) as staged:
        manifest = Sdf.Layer.CreateNew(str(staged))
        UsdUtils.StitchClipsManifest(manifest, topology, files, Sdf.Path("/Fluid"))
    layer = Sdf.Layer.CreateAnonymous(path.suffix)  # held here: it outlives the stage
    fluid = Sdf.CreatePrimInLayer(layer, "/Fluid")  # first in the file, as StitchClips has it
    stage = Usd.Stage.Open(layer)
    _set_stage_metadata(stage, frames[0], frames[-1], plan)
    colliders = define_colliders(stage, plan.cache, plan.manifest, plan.up_axis, frames)
    # The sublayer and the clips go in on the layer alone: a stage on an anonymous layer
    # would try to open their relative paths.
    del stage
    layer.subLayerPaths.append(_relative_asset(topology_path, path.parent))
    layer.defaultPrim = "Fluid"
    fluid.SetInfo(
        "clips",
        {
            "default": {
                "active": Vt.Vec2dArray([(f, i) for i, f in enumerate(frames)]),
                "assetPaths": Sdf.AssetPathArray(
                    [Sdf.AssetPath(_relative_asset(clips[f], path.parent)) for f in frames]
                ),
                "manifestAssetPath": Sdf.AssetPath(_relative_asset(manifest_path, path.parent)),
                "primPath": "/Fluid",
                "times": Vt.Vec2dArray([(f, f) for f in frames]),
            }
        },
    )
    with _staged(path) as staged:
        if not layer.Export(str(staged)):
            raise _write_error(path, "Export returned false")
    return colliders


def export_usd(
    cache: Cache | str | Path,
    usd: str | Path | None = None,
    frames: tuple[int, int] | None = None,
    per_frame: bool = False,
    progress=None,
    up_axis: str = "Z",
    scheduler: str | None = None,
) -> dict:
    """Export the baked frames of `cache` (within `frames`, inclusive; None: all) to a USD stage
    at `usd` (default CACHE/fluid.usdc). `progress`: an object with advance(**fields), e.g.
    plugin.progress.Progress. up_axis: "Z" (the cache's own) or "Y". scheduler: a Dask
    scheduler address whose workers write the per-frame layers (per_frame only). Returns a
    summary: {"usd", "frames", "particles_frames", "surface_frames", "volume_frames",
    "colliders", "layers", "wall_s", "skipped", "up_axis", "stale_removed"}; records it under
    the manifest's "export" key. Holds the writers' lock (baker/cache.py) from before the first
    write to the record, so a cache it cannot record in gets nothing written, and first removes
    the temporaries a killed export to the same stage left. Raises CacheError (not a cache, no
    such frames, a damaged file), CacheInUse, DiskFull, ValueError (a bad up axis, a scheduler
    without per_frame)."""
    _pxr()
    if scheduler is not None and not per_frame:
        raise ValueError("a scheduler spreads the per-frame layers: it needs per_frame")
    started = time.monotonic()
    c = Cache.of(cache)
    manifest = c.manifest()
    chosen = select_frames(c, frames)
    plan = _Plan(c, chosen, manifest, up_axis)
    path = _usd_path(c, usd)
    with c.writing("exported"), c.exporting():
        stale = _remove_stale_temporaries(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if per_frame:
            written = _write_per_frame(plan, path, scheduler, progress)
        else:
            written = _write_single(plan, path, progress)
        for s in written["skipped"]:
            print(f"capilla: warning: collider left out of the USD: {s}", file=sys.stderr)
        summary = {
            "usd": str(path),
            "frames": [chosen[0], chosen[-1]],
            "particles_frames": len(chosen),
            "surface_frames": len(plan.meshed),
            "volume_frames": len(plan.surfaced),
            "per_frame": bool(per_frame),
            "up_axis": up_axis,
            **written,
            "stale_removed": [str(p) for p in stale],
            "wall_s": round(time.monotonic() - started, 3),
        }
        _record(c, path, summary)
    return summary


def _progress(progress, totals: dict):
    """The `advance(frame, counts)` the layer writers call: sums the counts, moves the bar."""

    def advance(frame: int, counts: dict) -> None:
        totals["particle_samples"] += counts["particles"]
        totals["triangle_samples"] += counts["triangles"]
        if progress is not None:
            progress.advance(frame=frame, status=f"frame {frame}")

    return advance


def _write_single(plan: _Plan, path: Path, progress) -> dict:
    """One stage holding every frame's samples; returns its part of the summary."""
    _, _, _, Usd, _, _, _, _ = _pxr()
    totals = {"particle_samples": 0, "triangle_samples": 0}
    advance = _progress(progress, totals)
    stage = Usd.Stage.CreateInMemory()
    _set_stage_metadata(stage, plan.frames[0], plan.frames[-1], plan)
    prims = _define_prims(stage, plan)
    for f in plan.frames:
        advance(f, _write_frame(prims, plan, f, path.parent))
    n_colliders, skipped = define_colliders(
        stage, plan.cache, plan.manifest, plan.up_axis, plan.frames
    )
    _export_layer(stage, path)
    return {"colliders": n_colliders, "skipped": skipped, "layers": [], **totals}


def _write_per_frame(plan: _Plan, path: Path, scheduler: str | None, progress) -> dict:
    """One layer per frame under <stem>_frames/ and the stage that stitches them."""
    totals = {"particle_samples": 0, "triangle_samples": 0}
    clip_folder = path.parent / f"{path.stem}_frames"
    clips = {f: clip_folder / f"{path.stem}_{frame_key(f)}{path.suffix}" for f in plan.frames}
    _frame_layers(plan, clips, scheduler, _progress(progress, totals))
    # Clip layers from an earlier, longer export would sit there unused: remove them.
    keep = {p.name for p in clips.values()}
    _, clip_name = _stage_files(path)
    for old in clip_folder.iterdir():
        if clip_name.fullmatch(old.name) and old.name not in keep:
            old.unlink()
    n_colliders, skipped = _stitch(path, clips, plan)
    layers = [_relative_asset(clips[f], path.parent) for f in plan.frames]
    return {"colliders": n_colliders, "skipped": skipped, "layers": layers, **totals}


def _record(c: Cache, path: Path, summary: dict) -> None:
    """Record the export in the manifest (free removes it with the frames it shows). Paths
    inside the cache are kept relative so the record survives moving the folder."""
    root = c.root.resolve()
    rel = os.path.relpath(path.resolve(), root)
    inside = not rel.startswith("..")
    record = {
        "usd": rel if inside else str(path.resolve()),
        **{k: summary[k] for k in ("frames", "per_frame", "up_axis", "surface_frames")},
        "volume_frames": summary["volume_frames"],
        "wall_s": summary["wall_s"],
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if summary["per_frame"]:
        for key, p in (
            ("layers_folder", path.parent / f"{path.stem}_frames"),
            ("topology", path.with_name(f"{path.stem}.topology{path.suffix}")),
            ("clip_manifest", path.with_name(f"{path.stem}.manifest{path.suffix}")),
        ):
            r = os.path.relpath(p.resolve(), root)
            record[key] = r if inside else str(p.resolve())
    with c.update_manifest() as m:  # locked: a preview may be recording its picture
        m.export = record
