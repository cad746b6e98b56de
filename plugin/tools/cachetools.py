"""Everyday cache commands as plain functions: `info` (what a cache holds) and `free` (remove what
is asked, keeping the manifest true), plus the readers that export and preview share (frame
selection, surface meshes, collider geometry).

The cache layout is baker/cache.py's, and files are read through it.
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
    WETNESS,
    WRITERS_LOCK,
    Cache,
    FrameSelection,
    Manifest,
    damaged,
    describe_frames,
    frame_key,
    frames_in,
)
from baker.errors import CacheError
from meshing.ply import vertex_attributes as ply_vertex_attributes
from plugin.tools.guards import PICTURES, holding_lock, live_writer, recorded_pictures

# ---------------------------------------------------------------------------------------------
# Frames


def meshed_frames(cache: Cache | str | Path) -> list[int]:
    """Frames with a surface mesh (mesh/fluid_####.ply), ascending."""
    return Cache.of(cache).frames(MESH)


def surface_frames(cache: Cache | str | Path) -> list[int]:
    """Frames with a level set (surface/fluid_####.vdb), ascending."""
    return Cache.of(cache).frames(SURFACE)


def select_frames(cache: Cache, frames: FrameSelection) -> list[int]:
    """Baked frames that `frames` selects (a (first, last) range inclusive, a set of frames, or
    None: all). Raises CacheError when none are."""
    baked = cache.frames(PARTICLES)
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


def missing_spans(first: int, last: int, present: list[int]) -> list[list[int]]:
    """The frames of first..last (inclusive) not in `present` (ascending), as [a, b] spans:
    from the gaps between present frames, so a range of two billion frames costs no more
    than the frames there are."""
    spans = []
    expected = first
    for f in present:
        if f > last:
            break
        if f > expected:
            spans.append([expected, f - 1])
        expected = max(expected, f + 1)
    if expected <= last:
        spans.append([expected, last])
    return spans


def format_spans(spans: list[list[int]]) -> str:
    """[[2, 3], [5, 5]] -> '2-3, 5'."""
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in spans) or "none"


# ---------------------------------------------------------------------------------------------
# Geometry readers


def read_surface_mesh(cache: Cache, frame: int) -> dict[str, np.ndarray]:
    """mesh/fluid_####.ply: vertices (V,3) float32 m, faces (F,3) int32, velocity (V,3) float32
    m/s (zeros when the file has no vx vy vz), and those of normal (V,3), speed, age, source and
    color (V,3) in [0, 1] that the file holds."""
    import trimesh

    path = cache.mesh(frame)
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
    out = {"vertices": vertices, "faces": faces, "velocity": velocity}
    # normal, speed, age, source, color: those the file has (meshes of earlier versions: none).
    if raw is not None and raw.dtype.names and len(raw) == len(vertices):
        out.update(ply_vertex_attributes(raw))
    return out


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


def colliders(c: Cache, manifest: Manifest | None = None) -> list[dict]:
    """The scene's boundaries as meshes: [{"name", "vertices" (V,3) float32, "faces" (F,3) int32,
    "inside" bool, "shape", "index" (in the scene's boundary list)}]. Boxes become 8-vertex
    boxes; a mesh path is relative to the cache folder (input/..., beside the resolved
    scene.toml), or absolute in caches from before input/. `manifest`: read from the cache when
    None. A boundary whose mesh cannot be read is left out with a warning in "skipped", since
    colliders are context, not the product."""
    import trimesh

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


def collider_animations(c: Cache, manifest: Manifest | None = None) -> tuple[dict, dict]:
    """The vertex animations of the scene's deforming boundaries (boundary[].deform, a path
    relative to the cache folder like a mesh's): ({boundary index: deform_file.VertexAnimation},
    {boundary index: why its file cannot be used}), for the tools that draw colliders at a
    frame's pose. A file that cannot be read leaves its collider out with the reason, as an
    unreadable mesh does (colliders are context)."""
    from baker import deform_file

    scene = (c.manifest() if manifest is None else manifest).scene
    found, unreadable = {}, {}
    for i, b in enumerate(scene.get("boundary") or []):
        if not isinstance(b, dict) or not b.get("deform"):
            continue
        path = Path(b["deform"])
        try:
            found[i] = deform_file.load(path if path.is_absolute() else c.root / path)
        except deform_file.DeformFileError as e:
            unreadable[i] = f"boundary[{i}].deform {e}"
    return found, unreadable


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
    stage = c.export_stage(m)
    return None if stage is None else {**m.export, "exists": stage.is_file()}


def _weighted_mean(records: list[dict], key: str) -> float | None:
    """Mean over steps, not over frames: a frame of 40 small steps weighs more than one of 4."""
    rows = [s for s in records if s.get(key) is not None and s.get("steps")]
    w = sum(int(s["steps"]) for s in rows)
    return sum(float(s[key]) * int(s["steps"]) for s in rows) / w if w else None


# What a step's dt_limit names (baker/timestep.py's LIMITS), as info's sentence says it.
LIMIT_WORDS = {
    "cfl": "the CFL bound",
    "force": "the force bound",
    "capillary": "the capillary bound",
    "viscous": "the viscous bound",
    "dt_max": "time_step.dt_max",
    "fixed": "time_step.dt (fixed mode)",
    "frame": "landing on frame times",
}


def _dt_limits(c: Cache, baked: list[int], problems: list[str]) -> dict | None:
    """How many of the baked frames' steps each limit set (stats.jsonl's dt_limit), the one that
    set most and its share; None without steps that record it (caches baked before it was
    recorded). A damaged stats.jsonl is a problem, not a failure: info reads the manifest."""
    try:
        steps = c.read_stats()
    except CacheError as e:
        problems.append(str(e))
        return None
    frames = set(baked)
    counts: dict[str, int] = {}
    total = 0
    for d in steps:
        if d["frame"] not in frames:
            continue
        total += 1
        limit = d.get("dt_limit")
        if isinstance(limit, str) and limit:
            counts[limit] = counts.get(limit, 0) + 1
    if not counts:
        return None
    counts = dict(sorted(counts.items(), key=lambda kv: -kv[1]))
    main = next(iter(counts))
    # Steps without the field (an older bake resumed by this one) count in `steps`, not in a share.
    return {"counts": counts, "steps": total, "main": main, "share": counts[main] / total}


def info(cache: Cache | str | Path) -> dict:
    """What a cache holds, as a JSON-ready dict: scene, frames baked / missing / meshed /
    exported, particle counts, dt range, mean solver iterations, bake wall time, what is stale
    (frames to mesh, whether the export is current), disk bytes by folder, and `problems`
    (disagreements between the manifest and the files on disk)."""
    c = Cache.of(cache)
    m = c.manifest()
    baked = c.frames(PARTICLES)
    meshed = c.frames(MESH)
    surfaced = c.frames(SURFACE)
    stats = m.frame_stats
    counts, problems = _counts_and_problems(c, m, baked, sorted(set(meshed) & set(surfaced)))

    on_disk = [stats[frame_key(f)] for f in baked if frame_key(f) in stats]
    dt_mins = [float(s["dt_min"]) for s in on_disk if s.get("dt_min") is not None]
    dt_maxs = [float(s["dt_max"]) for s in on_disk if s.get("dt_max") is not None]

    exported = _export_record(c, m)
    if exported is not None and not exported["exists"]:
        problems.append(f"export {exported['usd']}: recorded in the manifest but missing")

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
            "missing": missing_spans(first, last, baked),
            "meshed": meshed,
            "surface": surfaced,
            "exported": frames_in(baked, (ex_frames[0], ex_frames[1]))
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
        # What set the time step, counted over stats.jsonl's steps of the baked frames.
        "dt_limit": _dt_limits(c, baked, problems),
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
        # What `capilla mesh` and `capilla export` would do now (baker/cache.py answers).
        "stale": {
            "unmeshed": c.unmeshed(baked, manifest=m),
            "export_current": c.export_current(m),
        },
        "attributes": _attributes(c, baked, meshed),
        "checkpoints": _checkpoints(c, m, counts),
        "blend_file": m.blend_file,
        "scene_ranges": m.scene_ranges,
        "disk_bytes": _disk_bytes(c),
        "problems": problems,
    }


def _checkpoints(c: Cache, m: Manifest, counts: dict[str, int]) -> dict:
    """The kept checkpoints (frames whose state a re-bake can start after), how often the scene
    keeps one, and their disk cost: bytes in all and per particle of one checkpoint."""
    kept = c.kept_checkpoints()
    every = (m.scene.get("output") or {}).get("checkpoint_every")
    sizes = {f: p.stat().st_size for f, p in kept.items()}
    per_particle = None
    for f, size in sizes.items():
        n = counts.get(frame_key(f))
        if n:
            per_particle = round(size / n, 1)
    return {
        "kept": list(kept),
        "every": every,
        "kept_bytes": sum(sizes.values()),
        "bytes_per_particle": per_particle,
    }


def _attributes(c: Cache, baked: list[int], meshed: list[int]) -> dict[str, list[str]]:
    """The per-particle arrays of the last baked frame and the per-vertex ones of the last
    meshed frame's mesh (caches of earlier versions have fewer)."""
    from meshing.ply import vertex_attribute_names

    return {
        "particles": c.attributes(baked[-1]) if baked else [],
        "mesh": vertex_attribute_names(c.mesh(meshed[-1])) if meshed else [],
    }


def _counts_and_problems(
    c: Cache, m: Manifest, baked: list[int], meshed: list[int]
) -> tuple[dict[str, int], list[str]]:
    """(particle count per baked frame, disagreements between the manifest and the files):
    a count missing from the manifest is read from the particle file's header."""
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
    if recorded != meshed:
        problems.append(
            f"meshing record ({format_ranges(recorded)}) differs from the meshed files on disk "
            f"({format_ranges(meshed)}); `capilla mesh` re-meshes the difference"
        )
    return counts, problems


def _disk_bytes(c: Cache) -> dict[str, int]:
    disk: dict[str, int] = {}
    for name in (PARTICLES, CHECKPOINT, WETNESS, MESH, SURFACE, PREVIEW, INPUT):
        if (c.root / name).exists():
            disk[name] = _folder_bytes(c.root / name)
    counted = set(disk)
    disk["other"] = sum(_folder_bytes(p) for p in c.root.iterdir() if p.name not in counted)
    disk["total"] = sum(disk.values())
    return disk


def _human_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def _limit_sentence(limits: dict | None) -> str:
    """'set by the capillary bound in 98 % of 6,180 steps (CFL bound 2 %)'."""
    if not limits:
        return "what set it is not recorded (stats.jsonl from an older bake, or no steps)"
    counts, total = limits["counts"], limits["steps"]
    main = limits["main"]
    text = (
        f"set by {LIMIT_WORDS.get(main, main)} in {100 * limits['share']:.0f} % of {total:,} steps"
    )

    def share(n: int) -> str:
        return "under 1 %" if n < 0.01 * total else f"{100 * n / total:.0f} %"

    rest = [f"{LIMIT_WORDS.get(k, k)} {share(n)}" for k, n in counts.items() if k != main]
    return text + (f" ({', '.join(rest)})" if rest else "")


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
        count = sum(b - a + 1 for a, b in fr["missing"])
        lines.append(f"missing    {count} frames: {format_spans(fr['missing'])}")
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
        f"time step  {_limit_sentence(d.get('dt_limit'))}",
        f"walls      the safety net moved {num(d['kept_out'], 'd')} particles back out "
        "(summed over steps; the pressure solve should leave it nothing)",
        f"bake time  {num(d['bake_wall_s'], '.1f')} s",
        f"checkpoints kept after frames {format_ranges(d['checkpoints']['kept']) or '-'}"
        f" (every {d['checkpoints']['every'] or '-'} frames, "
        f"{_human_bytes(d['checkpoints']['kept_bytes'])}, "
        f"{num(d['checkpoints']['bytes_per_particle'], 'g')} bytes a particle each)",
        "attributes particles: "
        + (", ".join(d["attributes"]["particles"]) or "-")
        + "; mesh vertices: "
        + (", ".join(d["attributes"]["mesh"]) or "-"),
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
_KEPT = (MANIFEST, SCENE, INPUT, LOCK, MANIFEST_LOCK, WRITERS_LOCK)
_BAKED = (PARTICLES, CHECKPOINT, BOUNDARY, STATS, WETNESS)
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
    cache: Cache | str | Path,
    *,
    everything: bool = False,
    from_frame: int | None = None,
    meshes: bool = False,
) -> dict:
    """Remove what is asked, only ever files the cache format owns (Cache.owned) and pictures a
    command recorded writing into it, and keep the manifest true. Holds the bake's lock and the
    writers' lock exclusively throughout (no bake, mesh or export beside it). Returns
    {"removed": [relative paths], "kept": [relative paths of files that are not the cache's,
    left in place], "skipped": [what was left alone and why], "folder_removed": bool,
    "everything": bool, "frames_left": [...], "freed_bytes": n}.

    - no flag: every bake product (particles, checkpoint, stats, boundary samples, meshes, level
      sets, export, previews, plot); scene.toml, input/ and manifest.json stay, so the cache can
      be baked again from its own scene copy.
    - `from_frame=N`: frames N and later (particles, meshes, level sets, a checkpoint past N,
      stats lines), so `bake --resume` continues from frame N - 1.
    - `meshes=True`: mesh/, surface/ and the "meshing" record; particles stay.
    - `everything=True`: every file of the cache, then the folder itself if nothing else is in
      it.
    Any of these also removes previews, the plot and the USD export, which show frames. A
    folder of the format that is a link (mesh/ -> elsewhere) is never entered, and a writer's
    temporary whose writer is alive stays.
    """
    c = Cache.of(cache)
    m = c.manifest()  # refuses folders that are not capilla caches
    if sum([everything, from_frame is not None, meshes]) > 1:
        raise CacheError("free: choose one of everything (--all), from_frame, meshes")
    # By its absolute name: `free . --all` cannot rmdir "." (EINVAL), and "." of a removed
    # working folder still exists.
    folder = Path(os.path.abspath(c.root))
    with holding_lock(c, "freeing"), c.freeing():
        m = c.manifest()  # again inside the locks: a writer may have recorded meanwhile
        before = _folder_bytes(c.root)
        result = _free_locked(c, m, everything, from_frame, meshes)
    if everything and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()  # the lock was the last file in it
    folder_removed = not folder.exists()
    result.update(
        folder_removed=folder_removed,
        everything=everything,
        frames_left=[] if folder_removed else _frames_left(c),
        freed_bytes=before - (0 if folder_removed else _folder_bytes(c.root)),
    )
    if folder_removed:
        result["kept"] = []
    return result


def _frames_left(c: Cache) -> list[int]:
    """The frames with a particle file left (a folder named like one is no frame)."""
    return [f for f in c.frames(PARTICLES) if c.particles(f).is_file()]


def _free_locked(
    c: Cache, m: Manifest, everything: bool, from_frame: int | None, meshes: bool
) -> dict:
    owned = [p for p in c.owned(m) if p != c.root / LOCK]  # held by this free
    notes: list[str] = []
    skipped = [f"{name}/ (a link: free never deletes outside the cache)" for name in _linked(c)]
    busy = {p: pid for p in owned if (pid := live_writer(p.name)) is not None}
    skipped += [f"{p.relative_to(c.root)} (process {pid} is writing it)" for p, pid in busy.items()]
    owned = [p for p in owned if p not in busy]
    pictures, refused = recorded_pictures(c, m.extra)
    skipped += refused

    if everything:
        targets = owned + pictures
    else:
        parts = {"derived"} | ({"meshed"} if meshes else set())
        if from_frame is None and not meshes:
            parts |= {"baked", "meshed"}
        targets = [p for p in owned if _part(c, p) in parts] + pictures
        if from_frame is not None:
            targets += _past_frame(c, set(owned), int(from_frame), skipped)
    _check_writable(c, targets)
    if not everything:
        _check_manifest_lock(c)
    if from_frame is not None:
        _truncate_stats(c, int(from_frame), notes, skipped)
    removed = c.remove(targets) + notes
    if not everything:
        with c.update_manifest() as m:
            m.export = None
            m.extra.pop(PICTURES, None)
            if meshes:
                m.meshing = {}
            elif from_frame is not None:
                _forget_from(m, int(from_frame))
            else:
                m.frame_stats, m.meshing = {}, {}
                m.complete, m.wall_s, m.removed_particles = False, 0.0, 0
    kept = c.foreign(None if everything else m) if c.root.exists() else []
    return {"removed": removed, "kept": kept, "skipped": skipped}


def _linked(c: Cache) -> list[str]:
    """The format's folders in the cache that are links (to a folder of the user's, or a
    decoy): free neither enters nor removes them."""
    names = (PARTICLES, MESH, SURFACE, PREVIEW, CHECKPOINT, INPUT, WETNESS)
    return [n for n in names if (c.root / n).is_symlink()]


def _check_writable(c: Cache, targets: list[Path]) -> None:
    """Refuse before the first deletion when a folder to delete from is read-only, so a free
    never stops half done."""
    for folder in sorted({p.parent for p in targets}):
        if not os.access(folder, os.W_OK | os.X_OK):
            raise CacheError(
                f"{folder}: cannot remove files from it (read-only?); nothing was removed"
            )


def _check_manifest_lock(c: Cache) -> None:
    """Refuse before the first deletion when the manifest's update after it could not take its
    lock file (a folder or a link there): the files would go and their records stay."""
    path = c.root / MANIFEST_LOCK
    if path.is_symlink() or (path.exists() and not path.is_file()):
        kind = "a link" if path.is_symlink() else "a folder" if path.is_dir() else "not a file"
        raise CacheError(
            f"{path}: {kind} where the manifest's lock file belongs (capilla never makes one); "
            "remove it and run free again; nothing was removed"
        )


def format_free(cache: Cache | str | Path, result: dict) -> str:
    """free()'s result as what a person reads: what went, what stayed and why."""
    mib = result["freed_bytes"] / 2**20
    if result["folder_removed"]:
        return f"removed {cache} ({mib:.1f} MiB)"
    kept = result["kept"]
    shown = ", ".join(kept[:10]) + (f" and {len(kept) - 10} more" if len(kept) > 10 else "")
    if result["everything"]:
        text = f"removed the cache's files from {cache} ({mib:.1f} MiB); the folder stays"
        if kept:
            text += f", holding {len(kept)} file(s) that capilla did not write: {shown}"
    else:
        text = (
            f"freed {mib:.1f} MiB in {cache}: {len(result['removed'])} items; "
            f"baked frames left: {format_ranges(result['frames_left'])}"
        )
        if kept:
            text += f"\nkept {len(kept)} file(s) that capilla did not write: {shown}"
    for note in result.get("skipped", []):
        text += f"\nleft alone: {note}"
    return text


def _past_frame(c: Cache, owned: set[Path], first_removed: int, skipped: list[str]) -> list[Path]:
    """Frame files of frames >= first_removed and the checkpoint if it resumes past them (or
    cannot be read): only files `owned` lists, so a frame folder that is a link is left alone."""
    out = []
    for folder in (PARTICLES, MESH, SURFACE, WETNESS):
        if folder in _linked(c):
            continue  # named in `skipped` already
        frames = [c.frame_path(folder, f) for f in c.frames(folder) if f >= first_removed]
        out += [p for p in frames if p in owned]
        skipped += [
            f"{p.relative_to(c.root)} (not a file capilla wrote)" for p in frames if p not in owned
        ]
    # Kept checkpoints of states after the frames removed: a re-bake can no longer reach them.
    out += [p for f, p in c.kept_checkpoints().items() if f >= first_removed and p in owned]
    if c.checkpoint_path not in owned:
        return out
    try:
        next_frame = c.checkpoint_next_frame()
    except CacheError:
        next_frame = first_removed + 1  # a damaged checkpoint resumes nothing
    # A checkpoint past frame N would let a resume skip the frames just removed.
    if next_frame is not None and next_frame > first_removed:
        out.append(c.checkpoint_path)
    return out


def _truncate_stats(c: Cache, first_removed: int, notes: list[str], skipped: list[str]) -> None:
    """Drop the step lines of frames >= first_removed (listed in `notes`); a stats.jsonl that is
    a link or not a file is left alone (listed in `skipped`)."""
    path = c.stats_path
    if path.is_symlink() or (path.exists() and not path.is_file()):
        skipped.append(f"{STATS} (not a file capilla wrote: its lines stay)")
        return
    dropped = c.truncate_stats(first_removed)
    if dropped:
        notes.append(f"{STATS} ({dropped} lines)")


def _forget_from(m: Manifest, first_removed: int) -> None:
    m.frame_stats = {k: v for k, v in m.frame_stats.items() if int(k) < first_removed}
    if "frames" in m.meshing:
        m.meshing["frames"] = {k: v for k, v in m.meshed().items() if int(k) < first_removed}
    if first_removed <= m.frames[1]:
        m.complete = False
    # Which scene made which frames: only of the frames left.
    m.scene_ranges = [
        {**r, "frames": [r["frames"][0], min(r["frames"][1], first_removed - 1)]}
        for r in m.scene_ranges
        if isinstance(r, dict)
        and isinstance(r.get("frames"), list)
        and r["frames"][0] < first_removed
    ]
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
