"""A small synthetic cache in the layout of README.md's "What the demo writes", written with the
cache's own writers, for the export / info / free / plot / preview tests without a bake: a drop
of particles falling onto a board, a count that changes per frame, a surface mesh with vertex
velocities and a level-set VDB for the meshed frames, a box and a mesh collider.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from baker.cache import (
    Cache,
    CacheError,
    Manifest,
    baked_frames,
    mesh_path,
    particles_path,
    read_frame,
    surface_path,
    write_bytes_atomic,
    write_manifest,
    write_npz_atomic,
)

RADIUS_M = 0.05
FPS = 24.0
BOARD = {"shape": "box", "name": "board", "min": [-1.0, -1.0, -0.1], "max": [1.0, 1.0, 0.0]}


def drop_center(frame: int) -> np.ndarray:
    t = (frame - 1) / FPS
    return np.array([0.0, 0.0, max(0.35, 1.0 - 0.5 * 9.81 * t * t)])


def drop_particles(frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A lattice ball of radius 0.3 m at spacing 2r, losing a few particles every frame (as if
    they left the domain), so the count changes per frame."""
    g = np.arange(-0.3, 0.3001, 2 * RADIUS_M)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts = pts[np.linalg.norm(pts, axis=1) <= 0.3]
    ids = np.arange(len(pts), dtype=np.uint32)
    keep = len(pts) - 3 * (frame - 1)
    pts, ids = pts[:keep], ids[:keep]
    t = (frame - 1) / FPS
    vel = np.tile([0.1 * frame, 0.0, -9.81 * t], (len(pts), 1))
    vel[:, 0] += pts[:, 0]  # spreading: speeds differ per particle, so colouring by speed shows
    return (pts + drop_center(frame)).astype(np.float32), vel.astype(np.float32), ids


def write_level_set(path: Path, center: np.ndarray, radius: float, voxel: float = 0.05) -> None:
    """A narrow-band sphere level set (FloatGrid "surface") and a constant velocity grid."""
    import pyopenvdb as vdb

    n = int(np.ceil((radius + 3 * voxel) / voxel))
    ijk0 = np.floor(center / voxel).astype(int) - n
    idx = np.arange(2 * n + 1)
    grid_pts = (np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), -1) + ijk0) * voxel
    sdf = np.linalg.norm(grid_pts - center, axis=-1) - radius
    band = 3 * voxel
    sdf = np.clip(sdf, -0.999 * band, 0.999 * band)
    g = vdb.FloatGrid(band)
    g.copyFromArray(np.ascontiguousarray(sdf, dtype=np.float32), ijk=tuple(int(x) for x in ijk0))
    g.transform = vdb.createLinearTransform(voxelSize=voxel)
    g.gridClass = vdb.GridClass.LEVEL_SET
    g.name = "surface"
    g.signedFloodFill()
    v = vdb.Vec3SGrid()
    v.copyFromArray(
        np.ascontiguousarray(np.zeros((4, 4, 4, 3)) + [0.0, 0.0, -1.0], dtype=np.float32),
        ijk=tuple(int(x) for x in ijk0),
    )
    v.transform = vdb.createLinearTransform(voxelSize=voxel)
    v.name = "vel"
    path.parent.mkdir(parents=True, exist_ok=True)
    vdb.write(str(path), grids=[g, v])


def write_surface_mesh(path: Path, center: np.ndarray, radius: float, velocity) -> int:
    m = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    m.apply_translation(center)
    vel = np.tile(np.asarray(velocity, np.float32), (len(m.vertices), 1))
    for k, name in enumerate(("vx", "vy", "vz")):
        m.vertex_attributes[name] = vel[:, k]
    write_bytes_atomic(path, trimesh.exchange.ply.export_ply(m, encoding="binary"))
    return len(m.faces)


def build_cache(
    folder: Path,
    n_frames: int = 4,
    meshed: tuple[int, ...] | None = None,
    with_vdb: bool = True,
    empty: bool = False,
) -> Path:
    """Write a cache at `folder` with frames 1..n_frames; `meshed` lists frames with mesh/ and
    surface/ files (default: all but the last, so one frame is particles-only). `empty`: frames
    with no fluid at all (a scene with nothing to show but the colliders)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    meshed = tuple(range(1, n_frames)) if meshed is None else meshed
    obstacle = trimesh.creation.cylinder(radius=0.15, height=0.4)
    obstacle.apply_translation([0.55, 0.3, 0.2])
    (folder / "input").mkdir(exist_ok=True)  # the cache's copies of the scene's meshes
    obstacle.export(folder / "input" / "obstacle.obj")
    scene = {
        "scene": {"name": "t", "fps": FPS, "frames": [1, n_frames]},
        "fluid": {"particle_radius": RADIUS_M},
        "solver": {"max_density_error": 0.001},
        "boundary": [BOARD, {"shape": "mesh", "name": "post", "path": "input/obstacle.obj"}],
    }
    (folder / "scene.toml").write_text('[scene]\nname = "t"\n')
    frame_stats = {}
    stats_lines = []
    rng = np.random.default_rng(7)
    for f in range(1, n_frames + 1):
        pos, vel, ids = drop_particles(f)
        if empty:
            pos, vel, ids = pos[:0], vel[:0], ids[:0]
        write_npz_atomic(particles_path(folder, f), position=pos, velocity=vel, id=ids)
        t0 = (f - 2) / FPS
        steps = 0 if f == 1 else 3 + f
        dts = [1.0 / FPS / steps] * steps if steps else []
        its = rng.integers(2, 12, steps).tolist()
        errs = (rng.random(steps) * 1e-3).tolist()
        t = t0
        for dt, it, err in zip(dts, its, errs, strict=True):
            t += dt
            stats_lines.append(
                {
                    "frame": f,
                    "t": t,
                    "dt": dt,
                    "iterations": it,
                    "density_error": err,
                    "v_max": 1.0,
                    "a_max": 9.81,
                    "n": len(pos),
                }
            )
        frame_stats[f"{f:04d}"] = {
            "time": (f - 1) / FPS,
            "particles": len(pos),
            "steps": steps,
            "dt_min": min(dts) if dts else None,
            "dt_max": max(dts) if dts else None,
            "mean_iterations": float(np.mean(its)) if steps else None,
            "mean_density_error": float(np.mean(errs)) if steps else None,
            "wall_s": 0.5 * steps,
        }
    meshing_frames = {}
    for f in meshed:
        if empty:
            break
        c = drop_center(f)
        tris = write_surface_mesh(mesh_path(folder, f), c, 0.3 + RADIUS_M, [0.0, 0.0, -1.0])
        if with_vdb:
            write_level_set(surface_path(folder, f), c, 0.3 + RADIUS_M)
        meshing_frames[f"{f:04d}"] = {"triangles": tris, "wall_s": 0.1}
    bpos = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], np.float32)
    write_npz_atomic(
        folder / "boundary.npz",
        position=bpos,
        volume=np.full(2, 1e-3, np.float32),
        object=np.zeros(2, np.int32),
    )
    (folder / "stats.jsonl").write_text("".join(json.dumps(s) + "\n" for s in stats_lines))
    # The baker keeps one checkpoint, checkpoint/state.npz, whose meta names the next frame.
    meta = {"next_frame": n_frames + 1, "t": (n_frames - 1) / FPS}
    write_npz_atomic(folder / "checkpoint" / "state.npz", meta=np.array(json.dumps(meta)))
    manifest = {
        "format": "capilla-cache",
        "version": 1,
        "scene_name": "t",
        "scene": scene,
        "scene_sha256": "0" * 64,
        "fps": FPS,
        "frames": [1, n_frames],
        "particle_radius": RADIUS_M,
        "complete": True,
        "wall_s": 12.3,
        "frame_stats": frame_stats,
    }
    if meshing_frames:
        manifest["meshing"] = {"voxel_size": 0.025, "frames": meshing_frames}
    write_manifest(folder, manifest)
    return folder


def test_synthetic_cache_reads_back(tmp_path):
    cache = build_cache(tmp_path / "c", n_frames=3)
    assert baked_frames(cache) == [1, 2, 3]
    counts = [len(read_frame(cache, f)["id"]) for f in (1, 2, 3)]
    assert counts[0] > counts[1] > counts[2] > 0
    assert mesh_path(cache, 2).is_file() and not mesh_path(cache, 3).is_file()


def test_stats_have_one_torn_line_rule(tmp_path):
    c = Cache(tmp_path)
    c.append_stats([{"frame": 1, "t": 0.1}, {"frame": 2, "t": 0.2}])
    with open(c.stats_path, "a") as f:
        f.write('{"frame": 3, "t": 0.')  # a bake killed while appending
    assert [d["frame"] for d in c.read_stats()] == [1, 2]
    assert c.truncate_stats(2) == 1  # frame 2 goes; the torn line goes too
    assert c.stats_path.read_text() == '{"frame": 1, "t": 0.1}\n'
    c.stats_path.write_text('{"frame": 1}\nnot json\n{"frame": 2}\n')  # damage before the end
    with pytest.raises(CacheError, match=r"stats.jsonl, line 2: unreadable"):
        c.read_stats()


def test_manifest_has_one_set_of_defaults_and_names_bad_keys(tmp_path):
    path = tmp_path / "manifest.json"
    doc = {"format": "capilla-cache", "fps": 24, "frames": [1, 5], "particle_radius": 0.01}
    m = Manifest.from_json({**doc, "poses_v2": [1]}, path)
    assert (m.complete, m.wall_s, m.frame_stats, m.export) == (False, 0.0, {}, None)
    assert m.frame_time(3) == pytest.approx(2 / 24)
    assert m.to_json()["poses_v2"] == [1]  # a key this version does not know is kept
    with pytest.raises(CacheError, match="no particle_radius"):
        Manifest.from_json({k: v for k, v in doc.items() if k != "particle_radius"}, path)
    with pytest.raises(CacheError, match="particle_radius 0 is not positive"):
        Manifest.from_json({**doc, "particle_radius": 0}, path)
    with pytest.raises(CacheError, match="complete: .* wrong type"):
        Manifest.from_json({**doc, "complete": "yes"}, path)
