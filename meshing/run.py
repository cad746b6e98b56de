"""Mesh a cache: every baked frame (or a range) to surface/fluid_####.vdb and mesh/fluid_####.ply,
in parallel over frames with local worker processes; settings and per-frame stats go into the
manifest under "meshing".

A run holds the writers' lock (baker/cache.py's Cache.writing) for its whole length, so `free`
is refused while it writes; it runs beside a bake or an export (meshing the frames a bake has
written is what a Blender Load does), not beside another mesher. A frame's record is dropped
before its files are rewritten and written back after both are in place, and the record, the
level set's header and the mesh's header carry one id of the level set's content: a run killed
between the two renames leaves a frame without a record (`info` names it), a level set or mesh
that is not the recorded one makes the frame stale, and the next run re-meshes it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from pathlib import Path

import numpy as np

from baker.cache import (
    Cache,
    FrameSelection,
    atomic_path,
    describe_frames,
    frame_key,
    frames_in,
)
from baker.errors import CacheError, CacheInUse, DiskFull
from baker.process import die_with_parent
from meshing import surface, vdb
from meshing.ply import ply_parts, surface_id

MAX_VOXELS_PER_RADIUS = 16.0  # finer voxels cost (r / dx)^3 and show nothing new


def settings_for(
    cache: str | Path,
    voxel_size: float | None = None,
    smooth: int = 0,
    kernel: str = "isotropic",
    centre_smoothing: float | None = None,
) -> surface.Settings:
    """Meshing settings for a cache: the voxel size defaults to half the particle radius; kernel
    is one of surface.KERNELS, centre_smoothing the anisotropic kernels' lambda in [0, 1]."""
    if kernel not in surface.KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(surface.KERNELS)}, not {kernel!r}")
    if centre_smoothing is not None and not 0.0 <= centre_smoothing <= 1.0:
        raise ValueError(f"centre smoothing must be within [0, 1], not {centre_smoothing}")
    if centre_smoothing is not None and kernel != "anisotropic":
        raise ValueError("centre smoothing needs the anisotropic kernel")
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
    settings = surface.Settings.default(r, voxel_size, smooth, kernel)
    if centre_smoothing is not None:
        settings = dataclasses.replace(settings, centre_smoothing=float(centre_smoothing))
    return settings


def settings_id(settings: surface.Settings) -> str:
    text = json.dumps(settings.record(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def grid_metadata(settings: surface.Settings) -> dict:
    """The metadata each grid of a frame's .vdb file carries."""
    return {
        "voxel_size": settings.voxel_size,
        "particle_radius": settings.particle_radius,
        "capilla_method": settings.method,
    }


def write_frame(surface_file: Path, mesh_file: Path, fs: surface.FrameSurface, settings) -> str:
    """Write a frame's level set (with its settings as grid metadata) and mesh; returns the level
    set's id, which the mesh's header carries. The VDB's bytes are the ones surface_from_particles
    encoded (fs.encoded) where their metadata is this grid_metadata, else encoded here; they go
    to disk in a thread (its write and fsync wait on the disk without Python's lock) while the
    PLY is laid out and written beside it; the VDB is renamed first, then the PLY, as when they
    were written one after the other, and a failure of either renames neither."""
    metadata = grid_metadata(settings)
    if fs.encoded is not None and fs.encoded[0] == metadata:
        data = fs.encoded[1]
    else:
        data = surface.encode_grids([fs.surface, fs.velocity], metadata)
    level_set = vdb.id_of(data)
    parts = ply_parts(
        fs.vertices, fs.faces, fs.vertex_velocity, level_set, fs.normals, fs.attributes
    )
    # Exits run right to left: the thread is joined, the VDB renamed, then the PLY.
    with (
        atomic_path(mesh_file) as ply_tmp,
        atomic_path(surface_file) as vdb_tmp,
        ThreadPoolExecutor(1) as pool,
    ):
        job = pool.submit(vdb.write_checked, vdb_tmp, data)
        try:
            with open(ply_tmp, "wb") as f:
                for part in parts:
                    f.write(part)
                f.flush()
                os.fsync(f.fileno())
        except OSError as e:
            # Named here: the VDB's context, which it passes through, would name the VDB.
            if e.errno in (errno.ENOSPC, errno.EDQUOT):
                raise DiskFull(f"the disk is full: could not write {mesh_file}") from None
            raise
        job.result()
    return level_set


_KERNELS = threading.Lock()  # Numba's default threading layer takes one caller at a time


def mesh_frame(cache: str | Path, frame: int, settings: surface.Settings) -> dict:
    """Mesh one frame and write its two files; returns its stats (times in seconds)."""
    t0 = time.perf_counter()
    c = Cache(cache)
    data = c.read_frame(frame)
    if not np.isfinite(data["position"]).all():
        raise CacheError(f"{c.particles(frame)}: frame {frame} has non-finite particle positions")
    with _KERNELS:  # one frame at a time per process: each uses every core
        attributes = {k: data[k] for k in ("age", "source", "color") if k in data}
        fs = surface.surface_from_particles(
            data["position"], data["velocity"], settings, attributes, grid_metadata(settings)
        )
    t1 = time.perf_counter()
    level_set = write_frame(c.surface(frame), c.mesh(frame), fs, settings)
    st = fs.stats
    stats = {
        "particles": st["particles"],
        "vertices": st["vertices"],
        "triangles": st["triangles"],
        "volume": round(st["volume"], 9),
        "active_voxels": st["active_voxels"],
        "bricks": st.get("bricks", 0),
        "eikonal_failures": st.get("eikonal_failures", 0),
        "seconds": {
            "read": round(t1 - t0 - st["distance_field_s"] - st["grid_s"] - st["mesh_s"], 4),
            "distance_field": round(st["distance_field_s"], 4),
            "band": round(st.get("band_s", 0.0), 4),
            "grid": round(st["grid_s"], 4),
            "mesh": round(st["mesh_s"], 4),
            "write": round(time.perf_counter() - t1, 4),
        },
        "settings": settings_id(settings),
        "surface_id": level_set,
    }
    return stats


def _init_worker(threads: int, parent: int) -> None:
    die_with_parent(parent)
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _record(cache: str | Path, settings: surface.Settings, frame: int, stats: dict) -> None:
    """Add one frame to the manifest's "meshing" record (a locked read-modify-write: a bake or
    an export writing the manifest meanwhile keeps its own records)."""
    with Cache(cache).update_manifest() as m:
        frames = m.meshed()
        frames[frame_key(frame)] = stats
        record = settings.record()
        for key in surface.KERNEL_RECORD_KEYS:  # an earlier run's kernel, not this one's
            if key not in record:
                m.meshing.pop(key, None)
        m.meshing.update(record)
        m.meshing["frames"] = dict(sorted(frames.items()))


def _unrecord(cache: Path, frames: list[int]) -> None:
    """Drop the records of frames about to be rewritten: until both new files are in place the
    frame is not meshed, whatever files it has."""
    keys = {frame_key(f) for f in frames}
    with Cache(cache).update_manifest() as m:
        if keys & set(m.meshed()):
            m.meshing["frames"] = {k: v for k, v in m.meshed().items() if k not in keys}


@contextlib.contextmanager
def _writing(cache: Path) -> Iterator[None]:
    """The writers' lock for the run; CacheInUse while a free holds it or another mesher runs
    (two meshers would interleave two settings' files in one frame)."""
    c = Cache(cache)
    with c.writing("meshed"):
        others = [pid for pid, doing in c.writers() if doing == "meshed" and pid != os.getpid()]
        if others:
            raise CacheInUse(
                f"{c.root}: the cache is being meshed by process {others[0]}; wait for it to "
                "finish or stop it first"
            )
        yield


def files_recorded(cache: Cache, frame: int, record: object) -> bool:
    """Whether a frame's two files are the ones its meshing record made: the level set's id in
    the record, in the level set's header and in the mesh's header agree."""
    made = record.get("surface_id") if isinstance(record, dict) else None
    return made is not None and vdb.file_id(cache.surface(frame)) == made == surface_id(
        cache.mesh(frame)
    )


def frames_to_mesh(
    cache: str | Path,
    settings: surface.Settings,
    frames: FrameSelection = None,
    force: bool = False,
) -> tuple[list[int], list[int]]:
    """(to do, already meshed with the same settings) among the baked frames selected: what the
    cache calls unmeshed (Cache.unmeshed), and the frames whose files are not the recorded ones."""
    c = Cache(cache)
    baked = frames_in(c.frames(), frames)
    if not baked:
        raise CacheError(f"{cache}: no baked frames in {describe_frames(frames)}")
    m = c.manifest()
    unmeshed = set(c.unmeshed(baked, settings_id(settings), m))
    records = m.meshed()
    todo, skip = [], []
    for f in baked:
        done = f not in unmeshed and files_recorded(c, f, records.get(frame_key(f)))
        (skip if done and not force else todo).append(f)
    return todo, skip


# wide: one keyword for each option of `capilla mesh`, which plugin/commands.py passes through
def mesh_cache(
    cache: str | Path,
    frames: FrameSelection = None,
    voxel_size: float | None = None,
    workers: int = 1,
    force: bool = False,
    on_frame: Callable[[int, dict], None] | None = None,
    smooth: int = 0,
    client=None,
    kernel: str = "isotropic",
    centre_smoothing: float | None = None,
) -> dict:
    """Mesh the baked frames of `cache` (all, the inclusive range `frames` or a set of frames).

    voxel_size: metres (default: half the particle radius). workers: local processes, one frame
    each at a time (1: in this process). smooth: Taubin smoothing iterations on the mesh.
    client: a dask.distributed Client (plugin/farm/cluster.py makes them); frames then run on
    its workers, which must see the cache at the same path (workers is ignored). kernel:
    "isotropic" (Zhu & Bridson 2005) or "anisotropic" (Yu & Turk 2013, meshing/anisotropic.py),
    centre_smoothing its lambda (default anisotropic.SMOOTHING). Frames meshed
    before with the same settings are skipped unless `force`. `on_frame(frame, stats)` is
    called as each frame finishes; only this process writes the manifest. Raises CacheError
    (not a cache, no such frames, a damaged particle file), CacheInUse (a free or another
    mesher runs), ValueError (bad voxel size, workers, smooth, kernel or centre smoothing),
    VdbUnavailable (no OpenVDB
    binding). Returns {"meshed": [...], "skipped": [...], "settings": {...}, "frames":
    {frame: stats}}.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    cache = Path(cache)
    settings = settings_for(cache, voxel_size, smooth, kernel, centre_smoothing)
    vdb.openvdb()  # fail before any work when the binding is missing
    done: dict[int, dict] = {}
    with _writing(cache):
        todo, skip = frames_to_mesh(cache, settings, frames, force)
        _unrecord(cache, todo)

        def finish(frame: int, stats: dict) -> None:
            _record(cache, settings, frame, stats)
            done[frame] = stats
            if on_frame is not None:
                on_frame(frame, stats)

        if client is not None and todo:
            _mesh_on_dask(client, cache, settings, todo, finish)
        elif workers == 1 or len(todo) <= 1:
            for f in todo:
                finish(f, mesh_frame(cache, f, settings))
        else:
            _mesh_in_processes(min(workers, len(todo)), cache, settings, todo, finish)
    return {
        "meshed": sorted(done),
        "skipped": skip,
        "settings": settings.record(),
        "frames": {f: done[f] for f in sorted(done)},
    }


def _mesh_on_dask(client, cache: Path, settings, todo: list[int], finish) -> None:
    from dask.distributed import as_completed

    sid = settings_id(settings)
    futures = {
        client.submit(mesh_frame, str(cache), f, settings, key=f"capilla-mesh-{sid}-{f}"): f
        for f in todo
    }
    for fut in as_completed(list(futures)):
        finish(futures[fut], fut.result())


def _quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker with its leak warning off. When this process is
    killed, the tracker removes the pool's named semaphores, which is its job; its warning
    about them would be the only words a killed `capilla mesh` leaves on the terminal."""
    from multiprocessing import resource_tracker

    flag = "ignore::UserWarning:multiprocessing.resource_tracker"
    sys.warnoptions.append(flag)  # the tracker's command line carries this process's -W options
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(flag)


def _mesh_in_processes(n: int, cache: Path, settings, todo: list[int], finish) -> None:
    """`n` spawned workers, each with its share of the cores; they die with this process."""
    threads = max(1, (os.cpu_count() or 1) // n)
    _quiet_resource_tracker()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        n, mp_context=ctx, initializer=_init_worker, initargs=(threads, os.getpid())
    ) as ex:
        pending = {ex.submit(mesh_frame, cache, f, settings): f for f in todo}
        try:
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(ready, key=lambda x: pending[x]):
                    finish(pending.pop(fut), fut.result())
        except Exception:
            # A frame failed: the frames still meshing finish and are recorded, the rest wait.
            for fut in pending:
                fut.cancel()
            for fut in sorted(pending, key=lambda x: pending[x]):
                if not fut.cancelled() and fut.exception() is None:
                    finish(pending[fut], fut.result())
            raise
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
