"""USD export of a cache (DESIGN.md "Cache folder", issue 5).

One stage, default CACHE/fluid.usdc (.usda is accepted):
  /Fluid/Particles  UsdGeom.Points: points, velocities (m/s), widths = particle diameter, ids
                    (the schema's own `ids`, and a primvar `id` that DCCs import as an attribute)
  /Fluid/Surface    UsdGeom.Mesh from mesh/*.ply: points, faceVertexCounts, faceVertexIndices,
                    velocities; every frame has its own topology sample
  /Fluid/Volume     UsdVol.Volume with OpenVDBAsset fields "surface" (and "velocity" when the
                    VDB holds it) whose filePath is time-sampled to surface/fluid_####.vdb
  /Colliders/*      the scene's boundaries as static meshes, for context
all sampled at timeCode = frame number, timeCodesPerSecond = fps, upAxis Z, metersPerUnit 1.
Asset paths are relative to the layer that holds them, so a cache folder can move.

`per_frame=True` writes one layer per frame under `<stem>_frames/` and a top stage that stitches
them as value clips (UsdUtils.StitchClips): a DCC then reads only the frames it shows.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from baker.cache import Cache, CacheError, damaged, read_frame, read_manifest, surface_path
from plugin.cachetools import (
    colliders,
    meshed_frames,
    read_surface_mesh,
    select_frames,
    surface_frames,
)

FLUID_COLOR = (0.25, 0.55, 0.9)
COLLIDER_COLOR = (0.6, 0.6, 0.6)
_INT32_MAX = 2**31 - 1


def _pxr():
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdUtils, UsdVol, Vt
    except ImportError as e:  # usd-core is a dependency; say so instead of a traceback
        raise CacheError(f"USD export needs usd-core (pip install usd-core): {e}") from None
    return Gf, Sdf, Tf, Usd, UsdGeom, UsdUtils, UsdVol, Vt


def _vdb_grid_names(path: Path) -> list[str]:
    """Grid names in a VDB file, from its metadata only; ["surface"] when no binding is there."""
    try:
        import openvdb as vdb
    except ImportError:
        try:
            import pyopenvdb as vdb
        except ImportError:
            return ["surface"]
    try:
        return [g.name for g in vdb.readAllGridMetadata(str(path))]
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


def _set_stage_metadata(stage, first: int, last: int, fps: float, manifest: dict, cache: Path):
    _, _, _, _, UsdGeom, _, _, _ = _pxr()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(first)
    stage.SetEndTimeCode(last)
    stage.SetTimeCodesPerSecond(fps)
    # framesPerSecond is what DCCs use for playback; timeCode = frame, so they are equal.
    stage.SetFramesPerSecond(fps)
    layer = stage.GetRootLayer()
    layer.customLayerData = {
        "capilla": {
            "scene_name": str(manifest.get("scene_name", "")),
            "scene_sha256": str(manifest.get("scene_sha256", "")),
            "particle_radius_m": float(manifest.get("particle_radius", 0.0)),
        }
    }


class _Plan:
    """What one export writes, shared by the single-file and per-frame paths."""

    def __init__(self, cache: Path, frames: list[int], manifest: dict):
        self.cache = cache
        self.frames = frames
        self.manifest = manifest
        self.radius_m = float(manifest.get("particle_radius") or 0.0)
        if self.radius_m <= 0:
            raise CacheError(f"{cache / 'manifest.json'}: particle_radius missing or not positive")
        self.fps = float(manifest.get("fps") or 0.0)
        if self.fps <= 0:
            raise CacheError(f"{cache / 'manifest.json'}: fps missing or not positive")
        chosen = set(frames)
        self.meshed = [f for f in meshed_frames(cache) if f in chosen]
        self.surfaced = [f for f in surface_frames(cache) if f in chosen]
        self.vdb_grids: dict[int, list[str]] = {
            f: _vdb_grid_names(surface_path(cache, f)) for f in self.surfaced
        }
        self.has_velocity_grid = any("velocity" in g for g in self.vdb_grids.values())


def _define_prims(stage, plan: _Plan):
    """Prims and the attributes whose values never change (so every clip layer has the same
    prims, and a frame without a mesh still has a Surface prim with empty arrays)."""
    _, _, _, _, UsdGeom, _, UsdVol, _ = _pxr()
    fluid = UsdGeom.Xform.Define(stage, "/Fluid")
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
        for name, dtype, role in (("surface", "float", None), ("velocity", "float3", "Vector")):
            if name == "velocity" and not plan.has_velocity_grid:
                continue
            asset = UsdVol.OpenVDBAsset.Define(stage, f"/Fluid/Volume/{name}")
            asset.CreateFieldNameAttr(name)
            asset.CreateFieldDataTypeAttr(dtype)
            if role:
                asset.CreateVectorDataRoleHintAttr(role)
            vol.CreateFieldRelationship(name, asset.GetPath())
            fields[name] = asset
        out["volume"] = vol
        out["fields"] = fields
    return out


def _write_frame(prims: dict, plan: _Plan, frame: int, layer_dir: Path) -> dict:
    """Author one frame's samples at timeCode = frame; returns counts for the summary."""
    _, Sdf, _, _, UsdGeom, _, _, Vt = _pxr()
    t = float(frame)
    p = read_frame(plan.cache, frame)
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
            asset = Sdf.AssetPath(_relative_asset(surface_path(plan.cache, frame), layer_dir))
            grids = plan.vdb_grids[frame]
        else:
            asset, grids = Sdf.AssetPath(""), []
        for name, field in prims["fields"].items():
            field.CreateFilePathAttr().Set(asset if name in grids else Sdf.AssetPath(""), t)
        # The level set's narrow band hugs the surface; the particles bound it well enough.
        box = v if "mesh" in prims and len(v) else pos
        vol.CreateExtentAttr().Set(_extent(Vt, box, 2.0 * plan.radius_m), t)
    return counts


def _define_colliders(stage, cache: Path, manifest: dict) -> tuple[int, list[str]]:
    _, _, Tf, _, UsdGeom, _, _, Vt = _pxr()
    UsdGeom.Xform.Define(stage, "/Colliders")
    used: set[str] = set()
    n = 0
    skipped = []
    for c in colliders(cache, manifest):
        if "skipped" in c:
            skipped.append(c["skipped"])
            continue
        name = Tf.MakeValidIdentifier(c["name"]) or "collider"
        base, k = name, 1
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        mesh = UsdGeom.Mesh.Define(stage, f"/Colliders/{name}")
        v, f = c["vertices"], c["faces"]
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.reshape(-1)))
        mesh.CreateExtentAttr(_extent(Vt, v))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        # Containers are seen from inside and scanned meshes may be open: show both sides.
        mesh.CreateDoubleSidedAttr(True)
        mesh.CreateDisplayColorAttr([COLLIDER_COLOR])
        mesh.GetPrim().SetCustomDataByKey("capilla:inside", bool(c["inside"]))
        n += 1
    return n, skipped


def _export_layer(stage, path: Path) -> None:
    """Write an in-memory stage's root layer to `path` (USD writes it to a temporary file and
    renames it), and refresh a copy of that layer this process may already hold open."""
    _, Sdf, _, _, _, _, _, _ = _pxr()
    path.parent.mkdir(parents=True, exist_ok=True)
    if not stage.GetRootLayer().Export(str(path)):
        raise CacheError(f"{path}: USD could not write the layer")
    held = Sdf.Layer.Find(str(path))
    if held is not None:
        held.Reload(True)


def _usd_path(cache: Path, usd: str | Path | None) -> Path:
    path = cache / "fluid.usdc" if usd is None else Path(usd)
    if path.suffix not in (".usdc", ".usda", ".usd"):
        raise CacheError(f"{path}: the USD file must end in .usdc, .usda or .usd")
    return path


def export_usd(
    cache: str | Path,
    usd: str | Path | None = None,
    frames: tuple[int, int] | None = None,
    per_frame: bool = False,
    progress=None,
) -> dict:
    """Export the baked frames of `cache` (within `frames`, inclusive; None: all) to a USD stage
    at `usd` (default CACHE/fluid.usdc). `progress`: an object with advance(**fields), e.g.
    plugin.progress.Progress. Returns a summary: {"usd", "frames", "particles_frames",
    "surface_frames", "volume_frames", "colliders", "layers", "wall_s", "skipped"}; records it
    under the manifest's "export" key."""
    Gf, Sdf, Tf, Usd, UsdGeom, UsdUtils, UsdVol, Vt = _pxr()
    started = time.monotonic()
    cache = Path(cache)
    manifest = read_manifest(cache)
    chosen = select_frames(cache, frames)
    plan = _Plan(cache, chosen, manifest)
    path = _usd_path(cache, usd)
    path.parent.mkdir(parents=True, exist_ok=True)
    first, last = chosen[0], chosen[-1]
    layers: list[str] = []
    totals = {"particles": 0, "triangles": 0}

    def advance(frame: int, counts: dict) -> None:
        totals["particles"] += counts["particles"]
        totals["triangles"] += counts["triangles"]
        if progress is not None:
            progress.advance(frame=frame, status=f"frame {frame}")

    if not per_frame:
        stage = Usd.Stage.CreateInMemory()
        _set_stage_metadata(stage, first, last, plan.fps, manifest, cache)
        prims = _define_prims(stage, plan)
        for f in chosen:
            advance(f, _write_frame(prims, plan, f, path.parent))
        n_colliders, skipped = _define_colliders(stage, cache, manifest)
        _export_layer(stage, path)
        clip_folder = None
    else:
        clip_folder = path.parent / f"{path.stem}_frames"
        clip_files = []
        for f in chosen:
            stage = Usd.Stage.CreateInMemory()
            _set_stage_metadata(stage, f, f, plan.fps, manifest, cache)
            prims = _define_prims(stage, plan)
            counts = _write_frame(prims, plan, f, clip_folder)
            clip = clip_folder / f"{path.stem}_{f:04d}{path.suffix}"
            _export_layer(stage, clip)
            clip_files.append(str(clip))
            layers.append(_relative_asset(clip, path.parent))
            advance(f, counts)
        # Clip layers from an earlier, longer export would sit there unused: remove them.
        keep = {Path(c).name for c in clip_files}
        for old in clip_folder.glob(f"{path.stem}_[0-9][0-9][0-9][0-9]*{path.suffix}"):
            if old.name not in keep:
                old.unlink()
        top = Sdf.Layer.Find(str(path))
        if top is not None:
            top.Clear()
        else:
            path.unlink(missing_ok=True)
            top = Sdf.Layer.CreateNew(str(path))
            if top is None:
                raise CacheError(f"{path}: USD could not create the layer")
        UsdUtils.StitchClips(top, clip_files, Sdf.Path("/Fluid"), first, last)
        stage = Usd.Stage.Open(top)
        _set_stage_metadata(stage, first, last, plan.fps, manifest, cache)
        stage.SetDefaultPrim(stage.GetPrimAtPath("/Fluid"))
        n_colliders, skipped = _define_colliders(stage, cache, manifest)
        top.Save()

    for s in skipped:
        print(f"capilla: warning: collider left out of the USD: {s}", file=sys.stderr)
    rel = os.path.relpath(path.resolve(), cache.resolve())
    summary = {
        "usd": str(path),
        "frames": [first, last],
        "particles_frames": len(chosen),
        "surface_frames": len(plan.meshed),
        "volume_frames": len(plan.surfaced),
        "colliders": n_colliders,
        "per_frame": bool(per_frame),
        "layers": layers,
        "particle_samples": totals["particles"],
        "triangle_samples": totals["triangles"],
        "skipped": skipped,
        "wall_s": round(time.monotonic() - started, 3),
    }
    # Record the export in the manifest (free removes it with the frames it shows). Paths inside
    # the cache are kept relative so the record survives moving the folder.
    inside = not rel.startswith("..")
    record = {
        "usd": rel if inside else str(path.resolve()),
        "frames": [first, last],
        "per_frame": bool(per_frame),
        "surface_frames": len(plan.meshed),
        "volume_frames": len(plan.surfaced),
        "wall_s": summary["wall_s"],
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if per_frame and clip_folder is not None:
        for key, p in (
            ("layers_folder", clip_folder),
            ("topology", path.with_name(f"{path.stem}.topology{path.suffix}")),
            ("clip_manifest", path.with_name(f"{path.stem}.manifest{path.suffix}")),
        ):
            r = os.path.relpath(p.resolve(), cache.resolve())
            record[key] = r if inside else str(p.resolve())
    with Cache(cache).update_manifest() as m:  # locked: a bake or a mesher may be recording
        m.export = record
    return summary
