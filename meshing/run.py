"""Mesh a cache: every baked frame (or a range) to surface/fluid_####.vdb and mesh/fluid_####.ply,
in parallel over frames with local worker processes; settings and per-frame stats go into the
manifest under "meshing"."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np

from baker.cache import (
    Cache,
    FrameSelection,
    atomic_write,
    describe_frames,
    frame_key,
    frames_in,
)
from baker.errors import CacheError
from meshing import surface, vdb
from meshing.ply import ply_bytes

MAX_VOXELS_PER_RADIUS = 16.0  # finer voxels cost (r / dx)^3 and show nothing new


def settings_for(
    cache: str | Path, voxel_size: float | None = None, smooth: int = 0
) -> surface.Settings:
    """Meshing settings for a cache: the voxel size defaults to half the particle radius."""
    if voxel_size is not None and not (voxel_size > 0 and voxel_size < float("inf")):
        raise ValueError(f"voxel size must be a positive length in metres, not {voxel_size}")
    if smooth < 0:
        raise ValueError(f"smoothing iterations must be 0 or more, not {smooth}")
    r = Cache(cache).manifest().particle_radius
    if voxel_size is not None and not (r / MAX_VOXELS_PER_RADIUS <= voxel_size <= 2 * r):
        raise ValueError(
            f"voxel size {voxel_size:g} m is outside [{r / MAX_VOXELS_PER_RADIUS:g}, {2 * r:g}] m "
            f"(1/{MAX_VOXELS_PER_RADIUS:g} to 2 particle radii; the particle radius is {r:g} m)"
        )
    return surface.Settings.default(r, voxel_size, smooth)


def settings_id(settings: surface.Settings) -> str:
    text = json.dumps(settings.record(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_KERNELS = threading.Lock()  # Numba's default threading layer takes one caller at a time


def mesh_frame(cache: str | Path, frame: int, settings: surface.Settings) -> dict:
    """Mesh one frame and write its two files; returns its stats (times in seconds)."""
    t0 = time.perf_counter()
    c = Cache(cache)
    data = c.read_frame(frame)
    if not np.isfinite(data["position"]).all():
        raise CacheError(f"{c.particles(frame)}: frame {frame} has non-finite particle positions")
    with _KERNELS:  # one frame at a time per process: each uses every core
        fs = surface.surface_from_particles(data["position"], data["velocity"], settings)
    t1 = time.perf_counter()
    for grid in (fs.surface, fs.velocity):
        grid["voxel_size"] = settings.voxel_size
        grid["particle_radius"] = settings.particle_radius
        grid["capilla_method"] = surface.METHOD
    vdb.write_vdb(c.surface(frame), [fs.surface, fs.velocity])
    atomic_write(c.mesh(frame), ply_bytes(fs.vertices, fs.faces, fs.vertex_velocity))
    st = fs.stats
    stats = {
        "particles": st["particles"],
        "vertices": st["vertices"],
        "triangles": st["triangles"],
        "volume": round(st["volume"], 9),
        "active_voxels": st["active_voxels"],
        "bricks": st.get("bricks", 0),
        "seconds": {
            "read": round(t1 - t0 - st["distance_field_s"] - st["grid_s"] - st["mesh_s"], 4),
            "distance_field": round(st["distance_field_s"], 4),
            "grid": round(st["grid_s"], 4),
            "mesh": round(st["mesh_s"], 4),
            "write": round(time.perf_counter() - t1, 4),
        },
        "settings": settings_id(settings),
    }
    return stats


def _init_worker(threads: int) -> None:
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _record(cache: str | Path, settings: surface.Settings, frame: int, stats: dict) -> None:
    """Add one frame to the manifest's "meshing" record (a locked read-modify-write: a bake or
    an export writing the manifest meanwhile keeps its own records)."""
    with Cache(cache).update_manifest() as m:
        frames = m.meshed()
        frames[frame_key(frame)] = stats
        m.meshing.update(settings.record())
        m.meshing["frames"] = dict(sorted(frames.items()))


def frames_to_mesh(
    cache: str | Path,
    settings: surface.Settings,
    frames: FrameSelection = None,
    force: bool = False,
) -> tuple[list[int], list[int]]:
    """(to do, already meshed with the same settings) among the baked frames selected."""
    c = Cache(cache)
    baked = frames_in(c.frames(), frames)
    if not baked:
        raise CacheError(f"{cache}: no baked frames in {describe_frames(frames)}")
    meshed = c.manifest().meshed()
    sid = settings_id(settings)
    todo, skip = [], []
    for f in baked:
        rec = meshed.get(frame_key(f))
        done = (
            isinstance(rec, dict)
            and rec.get("settings") == sid
            and c.surface(f).is_file()
            and c.mesh(f).is_file()
        )
        (skip if done and not force else todo).append(f)
    return todo, skip


def mesh_cache(
    cache: str | Path,
    frames: FrameSelection = None,
    voxel_size: float | None = None,
    workers: int = 1,
    force: bool = False,
    on_frame: Callable[[int, dict], None] | None = None,
    smooth: int = 0,
    scheduler: str | None = None,
) -> dict:
    """Mesh the baked frames of `cache` (all, the inclusive range `frames` or a set of frames).

    voxel_size: metres (default: half the particle radius). workers: local processes, one frame
    each at a time (1: in this process). smooth: Taubin smoothing iterations on the mesh.
    scheduler: a Dask scheduler address; frames then run on its workers, which must see the
    cache at the same path (workers is ignored). Frames meshed before with the same settings are
    skipped unless `force`. `on_frame(frame, stats)` is called as each frame finishes; only this
    process writes the manifest. Raises CacheError (not a cache, no such frames), ValueError
    (bad voxel size, workers or smooth), VdbUnavailable (no OpenVDB binding).
    Returns {"meshed": [...], "skipped": [...], "settings": {...}, "frames": {frame: stats}}.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    cache = Path(cache)
    settings = settings_for(cache, voxel_size, smooth)
    vdb.openvdb()  # fail before any work when the binding is missing
    todo, skip = frames_to_mesh(cache, settings, frames, force)
    done: dict[int, dict] = {}

    def finish(frame: int, stats: dict) -> None:
        _record(cache, settings, frame, stats)
        done[frame] = stats
        if on_frame is not None:
            on_frame(frame, stats)

    if scheduler is not None and todo:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            sid = settings_id(settings)
            futures = {
                client.submit(mesh_frame, str(cache), f, settings, key=f"capilla-mesh-{sid}-{f}"): f
                for f in todo
            }
            for fut in as_completed(list(futures)):
                finish(futures[fut], fut.result())
    elif workers == 1 or len(todo) <= 1:
        for f in todo:
            finish(f, mesh_frame(cache, f, settings))
    else:
        n = min(workers, len(todo))
        threads = max(1, (os.cpu_count() or 1) // n)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_init_worker, initargs=(threads,)
        ) as ex:
            pending = {ex.submit(mesh_frame, cache, f, settings): f for f in todo}
            try:
                while pending:
                    ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in sorted(ready, key=lambda x: pending[x]):
                        finish(pending.pop(fut), fut.result())
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
    return {
        "meshed": sorted(done),
        "skipped": skip,
        "settings": settings.record(),
        "frames": {f: done[f] for f in sorted(done)},
    }
