"""Everyday cache commands as plain functions: `info` (what a cache holds) and `free` (remove what
is asked, keeping the manifest true), plus the readers that export and preview share (frame
selection, surface meshes, collider geometry).

The cache layout is DESIGN.md's "Cache folder"; files are read through baker.cache.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np

from baker.bake import pid_alive
from baker.cache import (
    CacheError,
    baked_frames,
    frame_name,
    mesh_path,
    particles_path,
    read_manifest,
    remove_temporaries,
    surface_path,
    write_bytes_atomic,
    write_manifest,
)

# Folders and files a bake, meshing, export, plot or preview writes into a cache. `free` (no flag)
# removes exactly these and keeps scene.toml, manifest.json and anything it does not know (a user's
# own notes in the folder are not ours to delete).
BAKE_FOLDERS = ("particles", "checkpoint")
MESH_FOLDERS = ("mesh", "surface")
DERIVED_FOLDERS = ("preview",)
BAKE_FILES = ("stats.jsonl", "boundary.npz")
DERIVED_FILES = ("stats.png",)
KEPT_FILES = ("scene.toml", "manifest.json")
# Names the baker may use for its "a bake is running" lock (a file holding the owner's pid).
LOCK_NAMES = ("lock", ".lock", "bake.lock", "capilla.lock")

_FRAME_IN_NAME = re.compile(r"(\d{4,})")
_MESH_RE = re.compile(r"^fluid_(\d{4,})\.ply$")
_VDB_RE = re.compile(r"^fluid_(\d{4,})\.vdb$")


# ---------------------------------------------------------------------------------------------
# Frames


def _frames_in(folder: Path, pattern: re.Pattern) -> list[int]:
    if not folder.is_dir():
        return []
    out = []
    for p in folder.iterdir():
        m = pattern.match(p.name)
        if m:
            out.append(int(m.group(1)))
    return sorted(out)


def meshed_frames(cache: str | Path) -> list[int]:
    """Frames with a surface mesh (mesh/fluid_####.ply), ascending."""
    return _frames_in(Path(cache) / "mesh", _MESH_RE)


def surface_frames(cache: str | Path) -> list[int]:
    """Frames with a level set (surface/fluid_####.vdb), ascending."""
    return _frames_in(Path(cache) / "surface", _VDB_RE)


def select_frames(cache: str | Path, frames: tuple[int, int] | None) -> list[int]:
    """Baked frames within `frames` (inclusive; None: all). Raises CacheError when none are."""
    baked = baked_frames(cache)
    if not baked:
        raise CacheError(f"{cache}: no baked frames (particles/ is empty)")
    if frames is None:
        return baked
    first, last = frames
    chosen = [f for f in baked if first <= f <= last]
    if not chosen:
        raise CacheError(
            f"{cache}: no baked frames in {first}:{last} (baked: {format_ranges(baked)})"
        )
    return chosen


def format_ranges(frames: list[int]) -> str:
    """[1, 2, 3, 7, 9, 10] -> '1-3, 7, 9-10' (how a person reads a frame list)."""
    if not frames:
        return "none"
    parts = []
    start = prev = frames[0]
    for f in frames[1:] + [None]:
        if f is not None and f == prev + 1:
            prev = f
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if f is not None:
            start = prev = f
    return ", ".join(parts)


def frame_time_s(manifest: dict, frame: int) -> float:
    """Simulated time of an output frame, t = (frame - first) / fps, as the scene defines it."""
    stats = manifest.get("frame_stats", {}).get(f"{frame:04d}")
    if isinstance(stats, dict) and "time" in stats:
        return float(stats["time"])
    first = int(manifest.get("frames", [frame])[0])
    return (frame - first) / float(manifest.get("fps", 24.0))


# ---------------------------------------------------------------------------------------------
# Geometry readers


def read_surface_mesh(cache: str | Path, frame: int) -> dict[str, np.ndarray]:
    """mesh/fluid_####.ply: vertices (V,3) float32 m, faces (F,3) int32, velocity (V,3) float32
    m/s (zeros when the file has no vx vy vz)."""
    import trimesh

    path = mesh_path(cache, frame)
    if not path.is_file():
        raise CacheError(f"{path}: frame {frame} is not meshed")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as e:  # noqa: BLE001 - any parser failure is a bad file for the user
        raise CacheError(f"{path}: unreadable mesh: {e}") from None
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32).reshape(-1, 3)
    velocity = np.zeros_like(vertices)
    # trimesh keeps PLY vertex properties it does not know in the raw element table.
    raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
    if raw is not None and raw.dtype.names and {"vx", "vy", "vz"} <= set(raw.dtype.names):
        velocity = np.stack([raw["vx"], raw["vy"], raw["vz"]], axis=1).astype(np.float32)
        velocity = np.ascontiguousarray(velocity.reshape(-1, 3))
    if len(velocity) != len(vertices):
        raise CacheError(f"{path}: {len(velocity)} vertex velocities for {len(vertices)} vertices")
    return {"vertices": vertices, "faces": faces, "velocity": velocity}


def box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box as 8 vertices and 12 outward-facing triangles (counter-clockwise)."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    corners = np.array(
        [[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)], dtype=np.float32
    )
    # Vertex i has bit 0 = x high, bit 1 = y high, bit 2 = z high.
    quads = [
        (0, 2, 3, 1),  # z low, normal -z
        (4, 5, 7, 6),  # z high, +z
        (0, 1, 5, 4),  # y low, -y
        (2, 6, 7, 3),  # y high, +y
        (0, 4, 6, 2),  # x low, -x
        (1, 3, 7, 5),  # x high, +x
    ]
    faces = []
    for a, b, c, d in quads:
        faces += [(a, b, c), (a, c, d)]
    return corners, np.array(faces, dtype=np.int32)


def colliders(cache: str | Path, manifest: dict | None = None) -> list[dict]:
    """The scene's boundaries as meshes: [{"name", "vertices" (V,3) float32, "faces" (F,3) int32,
    "inside" bool, "shape"}]. Boxes become 8-vertex boxes; mesh paths are used as the resolved
    scene gives them (absolute), relative ones are taken relative to the cache folder (where the
    resolved scene.toml lives). A boundary whose mesh cannot be read is left out with a warning in
    "skipped", since colliders are context, not the product."""
    import trimesh

    cache = Path(cache)
    manifest = read_manifest(cache) if manifest is None else manifest
    scene = manifest.get("scene") or {}
    out: list[dict] = []
    for i, b in enumerate(scene.get("boundary") or []):
        name = str(b.get("name") or f"boundary_{i}")
        inside = bool(b.get("inside", False))
        shape = b.get("shape")
        if shape == "box":
            v, f = box_mesh(b["min"], b["max"])
        elif shape == "mesh":
            path = Path(b["path"])
            path = path if path.is_absolute() else cache / path
            try:
                m = trimesh.load(path, process=False, force="mesh")
                v = np.ascontiguousarray(m.vertices, dtype=np.float32).reshape(-1, 3)
                f = np.ascontiguousarray(m.faces, dtype=np.int32).reshape(-1, 3)
            except Exception as e:  # noqa: BLE001 - report and go on without this collider
                out.append({"name": name, "skipped": f"boundary[{i}] {path}: {e}"})
                continue
        else:
            out.append({"name": name, "skipped": f"boundary[{i}]: unknown shape {shape!r}"})
            continue
        out.append({"name": name, "vertices": v, "faces": f, "inside": inside, "shape": shape})
    return out


# ---------------------------------------------------------------------------------------------
# info


def _npz_count(path: Path) -> int:
    """Particle count of a frame from the .npy header inside the zip, without reading the data."""
    try:
        with zipfile.ZipFile(path) as z, z.open("id.npy") as f:
            version = np.lib.format.read_magic(f)
            shape, _, _ = np.lib.format._read_array_header(f, version)
            return int(shape[0])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise CacheError(f"{path}: unreadable particle file: {e}") from None


def _folder_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            try:
                total += os.lstat(os.path.join(root, name)).st_size
            except OSError:
                pass
    return total


def _export_record(cache: Path, manifest: dict) -> dict | None:
    rec = manifest.get("export")
    if not isinstance(rec, dict) or "usd" not in rec:
        return None
    usd = Path(rec["usd"])
    usd = usd if usd.is_absolute() else cache / usd
    return {**rec, "exists": usd.is_file()}


def info(cache: str | Path) -> dict:
    """What a cache holds, as a JSON-ready dict: scene, frames baked / meshed / exported, particle
    counts, dt range, mean solver iterations, bake wall time, disk bytes by folder, and
    `problems` (disagreements between the manifest and the files on disk)."""
    cache = Path(cache)
    manifest = read_manifest(cache)
    baked = baked_frames(cache)
    meshed = meshed_frames(cache)
    surfaced = surface_frames(cache)
    stats = manifest.get("frame_stats") or {}
    problems: list[str] = []

    counts: dict[str, int] = {}
    for f in baked:
        s = stats.get(f"{f:04d}")
        if isinstance(s, dict) and "particles" in s:
            counts[f"{f:04d}"] = int(s["particles"])
        else:
            problems.append(f"frame {f}: particle file without a manifest entry")
            counts[f"{f:04d}"] = _npz_count(particles_path(cache, f))
    for key in stats:
        if key.isdigit() and int(key) not in set(baked):
            problems.append(f"frame {int(key)}: manifest entry without a particle file")

    on_disk = [stats[f"{f:04d}"] for f in baked if isinstance(stats.get(f"{f:04d}"), dict)]
    steps = sum(int(s.get("steps", 0)) for s in on_disk)
    dt_mins = [float(s["dt_min"]) for s in on_disk if s.get("dt_min") is not None]
    dt_maxs = [float(s["dt_max"]) for s in on_disk if s.get("dt_max") is not None]
    # Means over steps, not over frames: a frame of 40 small steps weighs more than one of 4.
    weighted = [s for s in on_disk if s.get("mean_iterations") is not None and s.get("steps")]
    w = sum(int(s["steps"]) for s in weighted)
    mean_iter = (
        sum(float(s["mean_iterations"]) * int(s["steps"]) for s in weighted) / w if w else None
    )
    weighted = [s for s in on_disk if s.get("mean_density_error") is not None and s.get("steps")]
    w = sum(int(s["steps"]) for s in weighted)
    mean_err = (
        sum(float(s["mean_density_error"]) * int(s["steps"]) for s in weighted) / w if w else None
    )
    frame_wall = sum(float(s.get("wall_s", 0.0)) for s in on_disk)

    meshing = manifest.get("meshing") if isinstance(manifest.get("meshing"), dict) else {}
    exported = _export_record(cache, manifest)
    if exported is not None and not exported["exists"]:
        problems.append(f"export {exported['usd']}: recorded in the manifest but missing")

    disk: dict[str, int] = {}
    for name in BAKE_FOLDERS + MESH_FOLDERS + DERIVED_FOLDERS:
        if (cache / name).exists():
            disk[name] = _folder_bytes(cache / name)
    counted = set(disk)
    disk["other"] = sum(_folder_bytes(p) for p in cache.iterdir() if p.name not in counted)
    disk["total"] = sum(disk.values())

    first_last = manifest.get("frames") or [None, None]
    values = list(counts.values())
    return {
        "cache": str(cache),
        "scene_name": manifest.get("scene_name")
        or (manifest.get("scene") or {}).get("scene", {}).get("name"),
        "scene_sha256": manifest.get("scene_sha256"),
        "fps": manifest.get("fps"),
        "frame_range": list(first_last),
        "particle_radius_m": manifest.get("particle_radius"),
        "complete": bool(manifest.get("complete", False)),
        "frames": {
            "baked": baked,
            "meshed": meshed,
            "surface": surfaced,
            "exported": list(range(exported["frames"][0], exported["frames"][1] + 1))
            if exported and exported.get("frames")
            else [],
        },
        "particles": {
            "per_frame": counts,
            "min": min(values) if values else None,
            "max": max(values) if values else None,
            "last": values[-1] if values else None,
        },
        "steps": steps,
        "dt_s": {
            "min": min(dt_mins) if dt_mins else None,
            "max": max(dt_maxs) if dt_maxs else None,
        },
        "mean_iterations": mean_iter,
        "mean_density_error": mean_err,
        "bake_wall_s": manifest.get("wall_s", frame_wall),
        "meshing": {k: v for k, v in meshing.items() if k != "frames"},
        "export": exported,
        "disk_bytes": disk,
        "problems": problems,
    }


def _human_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def format_info(d: dict) -> str:
    """info()'s dict as the few lines a person reads on a terminal."""

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    fr = d["frames"]
    rng = d["frame_range"]
    n_frames = rng[1] - rng[0] + 1 if None not in rng else None
    p = d["particles"]
    err = d["mean_density_error"]
    err_pct = None if err is None else 100 * err
    lines = [
        f"cache      {d['cache']}",
        f"scene      {d['scene_name']}   ({num(d['fps'], 'g')} fps, frames {rng[0]}-{rng[1]}, "
        f"r = {num(d['particle_radius_m'], 'g')} m)",
        f"baked      {len(fr['baked'])}/{n_frames} frames: {format_ranges(fr['baked'])}"
        + ("   complete" if d["complete"] else ""),
        f"meshed     {len(fr['meshed'])} frames: {format_ranges(fr['meshed'])}"
        + (f"   (voxel {d['meshing']['voxel_size']:g} m)" if "voxel_size" in d["meshing"] else ""),
        f"exported   {format_ranges(fr['exported'])}"
        + (f"   -> {d['export']['usd']}" if d["export"] else ""),
        f"particles  {num(p['min'], 'd')} to {num(p['max'], 'd')} "
        f"(last frame {num(p['last'], 'd')})",
        f"steps      {d['steps']}, dt {num(d['dt_s']['min'], '.3g')} to "
        f"{num(d['dt_s']['max'], '.3g')} s, mean iterations {num(d['mean_iterations'], '.1f')}, "
        f"mean density error {num(err_pct, '.3f')} %",
        f"bake time  {num(d['bake_wall_s'], '.1f')} s",
        "disk       "
        + ", ".join(f"{k} {_human_bytes(v)}" for k, v in d["disk_bytes"].items() if k != "total")
        + f"; total {_human_bytes(d['disk_bytes']['total'])}",
    ]
    for problem in d["problems"]:
        lines.append(f"warning    {problem}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# free


def _check_not_baking(cache: Path) -> None:
    for name in LOCK_NAMES:
        lock = cache / name
        if not lock.is_file():
            continue
        text = lock.read_text(errors="replace").strip()
        m = re.search(r"\d+", text)
        if m and int(m.group(0)) != os.getpid() and pid_alive(int(m.group(0))):
            raise CacheError(
                f"{lock}: the cache is being baked by process {m.group(0)}; stop it before freeing"
            )


def _remove(path: Path, removed: list[str], cache: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
    else:
        return
    removed.append(str(path.relative_to(cache)))


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def _remove_export(cache: Path, manifest: dict, removed: list[str]) -> None:
    """An export is derived from the frames: when any of them goes, the stage would show frames
    that are gone (or point at VDBs that are), so it goes too. Files outside the cache are the
    user's and stay; the record goes either way."""
    rec = manifest.pop("export", None)
    paths = []
    if isinstance(rec, dict):
        for key in ("usd", "layers_folder", "topology", "clip_manifest"):
            if rec.get(key):
                p = Path(rec[key])
                paths.append(p if p.is_absolute() else cache / p)
    # The manifest records the latest export only; the default stage of an earlier one is ours
    # too (export's default name, with its clip layers, topology and clip manifest).
    for ext in (".usdc", ".usda", ".usd"):
        paths += [
            cache / f"fluid{ext}",
            cache / f"fluid.topology{ext}",
            cache / f"fluid.manifest{ext}",
        ]
    paths.append(cache / "fluid_frames")
    for p in paths:
        if _inside(p, cache) and p.resolve() != cache.resolve():
            _remove(p, removed, cache)


def free(
    cache: str | Path,
    *,
    everything: bool = False,
    from_frame: int | None = None,
    meshes: bool = False,
) -> dict:
    """Remove what is asked and keep the manifest true. Returns {"removed": [relative paths],
    "frames_left": [...], "freed_bytes": n}.

    - no flag: every bake product (particles, checkpoints, stats, boundary samples, meshes, level
      sets, export, previews, plot); scene.toml and manifest.json stay, so the cache can be baked
      again from its own scene copy.
    - `from_frame=N`: frames N and later (particles, meshes, level sets, checkpoints, stats
      lines), so `bake --resume` continues from frame N - 1.
    - `meshes=True`: mesh/, surface/ and the "meshing" record; particles stay.
    - `everything=True`: the whole cache folder, scene copy and manifest included.
    Any of these also removes the USD export, which would show frames that are gone.
    """
    cache = Path(cache)
    manifest = read_manifest(cache)  # refuses folders that are not capilla caches
    if sum([everything, from_frame is not None, meshes]) > 1:
        raise CacheError("free: choose one of everything (--all), from_frame, meshes")
    _check_not_baking(cache)
    before = _folder_bytes(cache)
    removed: list[str] = []

    if everything:
        shutil.rmtree(cache)
        return {"removed": ["."], "frames_left": [], "freed_bytes": before}

    remove_temporaries(cache)
    _remove_export(cache, manifest, removed)
    for name in DERIVED_FOLDERS + DERIVED_FILES:
        _remove(cache / name, removed, cache)

    if meshes:
        for name in MESH_FOLDERS:
            _remove(cache / name, removed, cache)
        manifest.pop("meshing", None)
    elif from_frame is not None:
        _free_from_frame(cache, manifest, int(from_frame), removed)
    else:
        for name in BAKE_FOLDERS + MESH_FOLDERS + BAKE_FILES:
            _remove(cache / name, removed, cache)
        manifest["frame_stats"] = {}
        manifest.pop("meshing", None)
        manifest["complete"] = False
        manifest["wall_s"] = 0.0

    write_manifest(cache, manifest)
    return {
        "removed": removed,
        "frames_left": baked_frames(cache),
        "freed_bytes": before - _folder_bytes(cache),
    }


def _checkpoint_next_frame(path: Path) -> int | None:
    """The frame a checkpoint resumes with (its meta's next_frame), None if it has none."""
    if path.suffix != ".npz":
        return None
    try:
        with np.load(path) as data:
            if "meta" not in data.files:
                return None
            return int(json.loads(str(data["meta"]))["next_frame"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _free_from_frame(cache: Path, manifest: dict, first_removed: int, removed: list[str]) -> None:
    for f in baked_frames(cache):
        if f >= first_removed:
            _remove(particles_path(cache, f), removed, cache)
    for f in meshed_frames(cache):
        if f >= first_removed:
            _remove(mesh_path(cache, f), removed, cache)
    for f in surface_frames(cache):
        if f >= first_removed:
            _remove(surface_path(cache, f), removed, cache)
    # A checkpoint past frame N would let a resume skip the frames just removed: the baker's
    # checkpoint/state.npz says in its meta which frame it continues with; other files are
    # judged by a frame number (4+ digits) in their name.
    ckpt = cache / "checkpoint"
    if ckpt.is_dir():
        for p in sorted(ckpt.rglob("*")):
            if not p.is_file():
                continue
            next_frame = _checkpoint_next_frame(p)
            if next_frame is None:
                m = _FRAME_IN_NAME.search(p.name)
                next_frame = int(m.group(1)) + 1 if m else None
            if next_frame is not None and next_frame > first_removed:
                _remove(p, removed, cache)
    stats_file = cache / "stats.jsonl"
    if stats_file.is_file():
        kept = []
        dropped = 0
        for line in stats_file.read_text(encoding="utf-8").splitlines():
            try:
                frame = int(json.loads(line).get("frame", -1))
            except (ValueError, AttributeError):
                continue  # a torn last line from a killed bake: not a step to keep
            if frame >= first_removed:
                dropped += 1
            else:
                kept.append(line)
        if dropped:
            write_bytes_atomic(stats_file, ("\n".join(kept) + ("\n" if kept else "")).encode())
            removed.append(f"stats.jsonl ({dropped} lines)")
    stats = manifest.get("frame_stats") or {}
    manifest["frame_stats"] = {
        k: v for k, v in stats.items() if not (k.isdigit() and int(k) >= first_removed)
    }
    meshing = manifest.get("meshing")
    if isinstance(meshing, dict) and isinstance(meshing.get("frames"), dict):
        meshing["frames"] = {
            k: v
            for k, v in meshing["frames"].items()
            if not (k.isdigit() and int(k) >= first_removed)
        }
    last = (manifest.get("frames") or [None, None])[1]
    if last is None or first_removed <= int(last):
        manifest["complete"] = False
    # The bake's wall time now counts only the frames that are left.
    manifest["wall_s"] = sum(float(v.get("wall_s", 0.0)) for v in manifest["frame_stats"].values())


__all__ = [
    "box_mesh",
    "colliders",
    "format_info",
    "format_ranges",
    "frame_name",
    "free",
    "info",
    "meshed_frames",
    "read_surface_mesh",
    "select_frames",
    "surface_frames",
]
