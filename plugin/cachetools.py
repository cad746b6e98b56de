"""Everyday cache commands as plain functions: `info` (what a cache holds) and `free` (remove what
is asked, keeping the manifest true), plus the readers that export and preview share (frame
selection, surface meshes, collider geometry).

The cache layout is DESIGN.md's "Cache folder"; files are read through baker.cache.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from baker.cache import (
    BOUNDARY,
    CHECKPOINT,
    INPUT,
    LOCK,
    MANIFEST,
    MANIFEST_LOCK,
    MESH,
    PARTICLES,
    PREVIEW,
    SCENE,
    STATS,
    SURFACE,
    TMP_MARK,
    Cache,
    FrameSelection,
    Manifest,
    damaged,
    describe_frames,
    frame_key,
    frames_in,
)
from baker.errors import CacheError

# ---------------------------------------------------------------------------------------------
# Frames


def meshed_frames(cache: str | Path) -> list[int]:
    """Frames with a surface mesh (mesh/fluid_####.ply), ascending."""
    return Cache(cache).frames(MESH)


def surface_frames(cache: str | Path) -> list[int]:
    """Frames with a level set (surface/fluid_####.vdb), ascending."""
    return Cache(cache).frames(SURFACE)


def select_frames(cache: str | Path, frames: FrameSelection) -> list[int]:
    """Baked frames that `frames` selects (a (first, last) range inclusive, a set of frames, or
    None: all). Raises CacheError when none are."""
    baked = Cache(cache).frames(PARTICLES)
    if not baked:
        raise CacheError(f"{cache}: no baked frames (particles/ is empty)")
    chosen = frames_in(baked, frames)
    if not chosen:
        raise CacheError(
            f"{cache}: no baked frames in {describe_frames(frames)} (baked: {format_ranges(baked)})"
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


# ---------------------------------------------------------------------------------------------
# Geometry readers


def read_surface_mesh(cache: str | Path, frame: int) -> dict[str, np.ndarray]:
    """mesh/fluid_####.ply: vertices (V,3) float32 m, faces (F,3) int32, velocity (V,3) float32
    m/s (zeros when the file has no vx vy vz)."""
    import trimesh

    path = Cache(cache).mesh(frame)
    if not path.is_file():
        raise CacheError(f"{path}: frame {frame} is not meshed")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as e:  # noqa: BLE001 - any parser failure is a bad file for the user
        raise damaged(path, "mesh", e) from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise damaged(path, "mesh", "no triangle mesh in it")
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


def colliders(cache: str | Path, manifest: Manifest | None = None) -> list[dict]:
    """The scene's boundaries as meshes: [{"name", "vertices" (V,3) float32, "faces" (F,3) int32,
    "inside" bool, "shape", "index" (in the scene's boundary list)}]. Boxes become 8-vertex
    boxes; a mesh path is relative to the cache folder (input/..., beside the resolved
    scene.toml), or absolute in caches from before input/. `manifest`: read from the cache when
    None. A boundary whose mesh cannot be read is left out with a warning in "skipped", since
    colliders are context, not the product."""
    import trimesh

    c = Cache(cache)
    scene = (c.manifest() if manifest is None else manifest).scene
    out: list[dict] = []
    for i, b in enumerate(scene.get("boundary") or []):
        name = str(b.get("name") or f"boundary_{i}")
        inside = bool(b.get("inside", False))
        shape = b.get("shape")
        if shape == "box":
            v, f = box_mesh(b["min"], b["max"])
        elif shape == "mesh":
            path = Path(b["path"])
            path = path if path.is_absolute() else c.root / path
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
        out.append(
            {"name": name, "vertices": v, "faces": f, "inside": inside, "shape": shape, "index": i}
        )
    return out


# ---------------------------------------------------------------------------------------------
# info


def _folder_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            with contextlib.suppress(FileNotFoundError):  # a writer's temporary, renamed away
                total += os.lstat(os.path.join(root, name)).st_size
    return total


def _export_record(c: Cache, m: Manifest) -> dict | None:
    rec = m.export
    if not isinstance(rec, dict) or not isinstance(rec.get("usd"), str):
        return None
    usd = Path(rec["usd"])
    usd = usd if usd.is_absolute() else c.root / usd
    return {**rec, "exists": usd.is_file()}


def _weighted_mean(records: list[dict], key: str) -> float | None:
    """Mean over steps, not over frames: a frame of 40 small steps weighs more than one of 4."""
    rows = [s for s in records if s.get(key) is not None and s.get("steps")]
    w = sum(int(s["steps"]) for s in rows)
    return sum(float(s[key]) * int(s["steps"]) for s in rows) / w if w else None


def info(cache: str | Path) -> dict:
    """What a cache holds, as a JSON-ready dict: scene, frames baked / missing / meshed /
    exported, particle counts, dt range, mean solver iterations, bake wall time, disk bytes by
    folder, and `problems` (disagreements between the manifest and the files on disk)."""
    c = Cache(cache)
    m = c.manifest()
    baked = c.frames(PARTICLES)
    meshed = c.frames(MESH)
    surfaced = c.frames(SURFACE)
    stats = m.frame_stats
    problems: list[str] = []

    counts: dict[str, int] = {}
    for f in baked:
        s = stats.get(frame_key(f))
        if s is not None and isinstance(s.get("particles"), int):
            counts[frame_key(f)] = s["particles"]
        else:
            problems.append(f"frame {f}: particle file without a manifest entry")
            counts[frame_key(f)] = c.frame_count(f)
    baked_set = set(baked)
    for key in stats:
        if int(key) not in baked_set:
            problems.append(f"frame {int(key)}: manifest entry without a particle file")
    recorded = sorted(int(k) for k in m.meshed())
    both = sorted(set(meshed) & set(surfaced))
    if recorded != both:
        problems.append(
            f"meshing record ({format_ranges(recorded)}) differs from the meshed files on disk "
            f"({format_ranges(both)}); `capilla mesh` re-meshes the difference"
        )

    on_disk = [stats[frame_key(f)] for f in baked if frame_key(f) in stats]
    dt_mins = [float(s["dt_min"]) for s in on_disk if s.get("dt_min") is not None]
    dt_maxs = [float(s["dt_max"]) for s in on_disk if s.get("dt_max") is not None]

    exported = _export_record(c, m)
    if exported is not None and not exported["exists"]:
        problems.append(f"export {exported['usd']}: recorded in the manifest but missing")

    disk: dict[str, int] = {}
    for name in (PARTICLES, CHECKPOINT, MESH, SURFACE, PREVIEW, INPUT):
        if (c.root / name).exists():
            disk[name] = _folder_bytes(c.root / name)
    counted = set(disk)
    disk["other"] = sum(_folder_bytes(p) for p in c.root.iterdir() if p.name not in counted)
    disk["total"] = sum(disk.values())

    first, last = m.frames
    values = list(counts.values())
    ex_frames = exported.get("frames") if exported else None
    return {
        "cache": str(c.root),
        "scene_name": m.scene_name or (m.scene.get("scene") or {}).get("name"),
        "scene_sha256": m.scene_sha256,
        "fps": m.fps,
        "frame_range": [first, last],
        "particle_radius_m": m.particle_radius,
        "complete": m.complete,
        "frames": {
            "baked": baked,
            "missing": [f for f in range(first, last + 1) if f not in baked_set],
            "meshed": meshed,
            "surface": surfaced,
            "exported": list(range(ex_frames[0], ex_frames[1] + 1))
            if isinstance(ex_frames, list) and len(ex_frames) == 2
            else [],
        },
        "particles": {
            "per_frame": counts,
            "min": min(values) if values else None,
            "max": max(values) if values else None,
            "last": values[-1] if values else None,
        },
        "steps": sum(int(s.get("steps", 0)) for s in on_disk),
        "dt_s": {
            "min": min(dt_mins) if dt_mins else None,
            "max": max(dt_maxs) if dt_maxs else None,
        },
        "mean_iterations": _weighted_mean(on_disk, "mean_iterations"),
        "mean_density_error": _weighted_mean(on_disk, "mean_density_error"),
        # Particles the collision safety net moved back out of a boundary (baker/solver.py),
        # summed over steps; None for caches baked before it was counted.
        "kept_out": sum(int(s["kept_out"]) for s in on_disk if s.get("kept_out") is not None)
        if any(s.get("kept_out") is not None for s in on_disk)
        else None,
        "bake_wall_s": m.wall_s,
        "meshing": {k: v for k, v in m.meshing.items() if k != "frames"},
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
    n_frames = rng[1] - rng[0] + 1
    p = d["particles"]
    err = d["mean_density_error"]
    err_pct = None if err is None else 100 * err
    lines = [
        f"cache      {d['cache']}",
        f"scene      {d['scene_name']}   ({num(d['fps'], 'g')} fps, frames {rng[0]}-{rng[1]}, "
        f"r = {num(d['particle_radius_m'], 'g')} m)",
        f"baked      {len(fr['baked'])}/{n_frames} frames: {format_ranges(fr['baked'])}"
        + ("   complete" if d["complete"] else ""),
    ]
    if fr["missing"]:
        lines.append(f"missing    {len(fr['missing'])} frames: {format_ranges(fr['missing'])}")
    lines += [
        f"meshed     {len(fr['meshed'])} frames: {format_ranges(fr['meshed'])}"
        + (f"   (voxel {d['meshing']['voxel_size']:g} m)" if "voxel_size" in d["meshing"] else ""),
        f"exported   {format_ranges(fr['exported'])}"
        + (f"   -> {d['export']['usd']}" if d["export"] else ""),
        f"particles  {num(p['min'], 'd')} to {num(p['max'], 'd')} "
        f"(last frame {num(p['last'], 'd')})",
        f"steps      {d['steps']}, dt {num(d['dt_s']['min'], '.3g')} to "
        f"{num(d['dt_s']['max'], '.3g')} s, mean iterations {num(d['mean_iterations'], '.1f')}, "
        f"mean density error {num(err_pct, '.3f')} %",
        f"walls      the safety net moved {num(d['kept_out'], 'd')} particles back out "
        "(summed over steps; the pressure solve should leave it nothing)",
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

# What each part of the format is, for free: kept by every free but --all, the bake's products,
# the meshing stage's, and what is derived from frames (previews, the plot, USD exports, and
# writers' temporaries), which goes whenever frames go.
_KEPT = (MANIFEST, SCENE, INPUT, LOCK, MANIFEST_LOCK)
_BAKED = (PARTICLES, CHECKPOINT, BOUNDARY, STATS)
_MESHED = (MESH, SURFACE)


def _part(c: Cache, p: Path) -> str:
    top = p.relative_to(c.root).parts[0]
    if TMP_MARK in p.name:
        return "derived"
    if top in _KEPT:
        return "kept"
    if top in _BAKED:
        return "baked"
    if top in _MESHED:
        return "meshed"
    return "derived"


def free(
    cache: str | Path,
    *,
    everything: bool = False,
    from_frame: int | None = None,
    meshes: bool = False,
) -> dict:
    """Remove what is asked, only ever files the cache format owns (Cache.owned), and keep the
    manifest true. Returns {"removed": [relative paths], "kept": [relative paths of files that
    are not the cache's, left in place], "folder_removed": bool, "everything": bool,
    "frames_left": [...],
    "freed_bytes": n}.

    - no flag: every bake product (particles, checkpoint, stats, boundary samples, meshes, level
      sets, export, previews, plot); scene.toml, input/ and manifest.json stay, so the cache can
      be baked again from its own scene copy.
    - `from_frame=N`: frames N and later (particles, meshes, level sets, a checkpoint past N,
      stats lines), so `bake --resume` continues from frame N - 1.
    - `meshes=True`: mesh/, surface/ and the "meshing" record; particles stay.
    - `everything=True`: every file of the cache, then the folder itself if nothing else is in
      it.
    Any of these also removes previews, the plot and the USD export, which show frames.
    """
    c = Cache(cache)
    m = c.manifest()  # refuses folders that are not capilla caches
    if sum([everything, from_frame is not None, meshes]) > 1:
        raise CacheError("free: choose one of everything (--all), from_frame, meshes")
    c.check_not_baking("freeing")
    before = _folder_bytes(c.root)
    owned = c.owned(m)
    notes: list[str] = []

    if everything:
        targets = owned
    else:
        parts = {"derived"} | ({"meshed"} if meshes else set())
        if from_frame is None and not meshes:
            parts |= {"baked", "meshed"}
        targets = [p for p in owned if _part(c, p) in parts]
        if from_frame is not None:
            targets += _past_frame(c, owned, int(from_frame), notes)

    removed = c.remove(targets) + notes
    folder_removed = not c.root.exists()
    if not everything:
        with c.update_manifest() as m:
            m.export = None
            if meshes:
                m.meshing = {}
            elif from_frame is not None:
                _forget_from(m, int(from_frame))
            else:
                m.frame_stats, m.meshing = {}, {}
                m.complete, m.wall_s, m.removed_particles = False, 0.0, 0
    return {
        "removed": removed,
        "kept": [] if folder_removed else c.foreign(None if everything else m),
        "folder_removed": folder_removed,
        "everything": everything,
        "frames_left": c.frames(PARTICLES),
        "freed_bytes": before - (0 if folder_removed else _folder_bytes(c.root)),
    }


def format_free(cache: str | Path, result: dict) -> str:
    """free()'s result as what a person reads: what went, what stayed and why."""
    mib = result["freed_bytes"] / 2**20
    if result["folder_removed"]:
        return f"removed {cache} ({mib:.1f} MiB)"
    kept = result["kept"]
    shown = ", ".join(kept[:10]) + (f" and {len(kept) - 10} more" if len(kept) > 10 else "")
    if result["everything"]:
        return (
            f"removed the cache's files from {cache} ({mib:.1f} MiB); the folder stays, holding "
            f"{len(kept)} file(s) that capilla did not write: {shown}"
        )
    text = (
        f"freed {mib:.1f} MiB in {cache}: {len(result['removed'])} items; "
        f"baked frames left: {format_ranges(result['frames_left'])}"
    )
    if kept:
        text += f"\nkept {len(kept)} file(s) that capilla did not write: {shown}"
    return text


def _past_frame(c: Cache, owned: list[Path], first_removed: int, notes: list[str]) -> list[Path]:
    """Frame files of frames >= first_removed, the checkpoint if it resumes past them (or cannot
    be read), and the stats lines of those frames (truncated here, listed in `notes`)."""
    out = []
    for folder in (PARTICLES, MESH, SURFACE):
        out += [c.frame_path(folder, f) for f in c.frames(folder) if f >= first_removed]
    try:
        next_frame = c.checkpoint_next_frame()
    except CacheError:
        next_frame = first_removed + 1  # a damaged checkpoint resumes nothing
    # A checkpoint past frame N would let a resume skip the frames just removed.
    if next_frame is not None and next_frame > first_removed and c.checkpoint_path in owned:
        out.append(c.checkpoint_path)
    dropped = c.truncate_stats(first_removed)
    if dropped:
        notes.append(f"{STATS} ({dropped} lines)")
    return out


def _forget_from(m: Manifest, first_removed: int) -> None:
    m.frame_stats = {k: v for k, v in m.frame_stats.items() if int(k) < first_removed}
    if "frames" in m.meshing:
        m.meshing["frames"] = {k: v for k, v in m.meshed().items() if int(k) < first_removed}
    if first_removed <= m.frames[1]:
        m.complete = False
    # The bake's wall time now counts only the frames that are left.
    m.wall_s = sum(float(v.get("wall_s", 0.0)) for v in m.frame_stats.values())


__all__ = [
    "box_mesh",
    "colliders",
    "format_free",
    "format_info",
    "format_ranges",
    "free",
    "info",
    "meshed_frames",
    "read_surface_mesh",
    "select_frames",
    "surface_frames",
]
