"""`capilla mesh CACHE`: particles to OpenVDB level sets (surface/) and closed meshes (mesh/)."""

from __future__ import annotations

import argparse
import contextlib
import math

from plugin.cli import add_progress_flag
from plugin.errors import UsageError
from plugin.frames import parse_frame_selection
from plugin.progress import Progress


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "mesh",
        help="mesh baked frames: surface/fluid_####.vdb and mesh/fluid_####.ply",
        description="Turn each baked frame's particles into an OpenVDB level set (grids "
        "'surface' and 'vel') and a closed triangle mesh (binary PLY with vertex velocity).",
    )
    p.add_argument("cache", help="cache folder (with manifest.json)")
    p.add_argument(
        "--frames",
        metavar="A:B",
        help="inclusive range, or a frame set such as 1-72x2 (default: all baked)",
    )
    p.add_argument(
        "--voxel-size",
        type=float,
        metavar="V",
        help="voxel size in metres (default: half the particle radius)",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, metavar="N", help="local processes")
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (e.g. tcp://host:8786) whose workers see the cache",
    )
    p.add_argument(
        "--smooth",
        type=int,
        default=0,
        metavar="N",
        help="light Taubin smoothing of the mesh, N iterations (default 0: none)",
    )
    p.add_argument(
        "--kernel",
        choices=("isotropic", "anisotropic"),
        default="isotropic",
        help="the particles' kernel: isotropic (Zhu & Bridson 2005, the default) or anisotropic "
        "(Yu & Turk 2013: stretched along the surface, flatter sheets, about 1.5x the time)",
    )
    p.add_argument(
        "--centre-smoothing",
        type=float,
        metavar="LAMBDA",
        help="anisotropic kernel only: Laplacian smoothing of the kernels' centres, 0 to 1 "
        "(default 0; the paper's 0.9-1.0 smooths and shrinks the surface by about a spacing)",
    )
    p.add_argument("--force", action="store_true", help="re-mesh frames already meshed")
    add_progress_flag(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from plugin.tools.guards import os_errors

    with os_errors(f"capilla mesh {args.cache}"):  # a read-only cache: a message, no traceback
        return _mesh(args)


def _mesh(args: argparse.Namespace) -> int:
    from meshing.run import frames_to_mesh, settings_for

    frames = parse_frame_selection(args.frames) if args.frames else None
    if args.voxel_size is not None and not (args.voxel_size > 0 and math.isfinite(args.voxel_size)):
        raise UsageError(f"--voxel-size {args.voxel_size}: must be a positive length in metres")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    if args.smooth < 0:
        raise UsageError(f"--smooth {args.smooth}: must be 0 or more")
    lam = args.centre_smoothing
    if lam is not None and not (0.0 <= lam <= 1.0):
        raise UsageError(f"--centre-smoothing {lam}: must be within [0, 1]")
    if lam is not None and args.kernel != "anisotropic":
        raise UsageError("--centre-smoothing: needs --kernel anisotropic")
    try:
        settings = settings_for(args.cache, args.voxel_size, args.smooth, args.kernel, lam)
    except ValueError as err:
        raise UsageError(f"--voxel-size: {err}") from None
    todo, _ = frames_to_mesh(args.cache, settings, frames, args.force)
    with contextlib.ExitStack() as stack:
        client = None
        if args.scheduler is not None and todo:
            from plugin.farm.cluster import dask_client

            client = stack.enter_context(dask_client(args.scheduler))  # unreachable: exit 2
        return _mesh_frames(args, frames, len(todo), client)


def _mesh_frames(args: argparse.Namespace, frames, todo: int, client) -> int:
    from meshing.run import mesh_cache
    from meshing.vdb import VdbUnavailable

    progress = Progress(args.progress, todo, "mesh")

    def on_frame(frame: int, stats: dict) -> None:
        progress.advance(
            "frame",
            status=f"frame {frame}: {stats['triangles']} triangles",
            frame=frame,
            triangles=stats["triangles"],
            volume=stats["volume"],
        )

    try:
        result = mesh_cache(
            args.cache,
            frames=frames,
            voxel_size=args.voxel_size,
            workers=args.workers,
            force=args.force,
            on_frame=on_frame,
            smooth=args.smooth,
            client=client,
            kernel=args.kernel,
            centre_smoothing=args.centre_smoothing,
        )
    except VdbUnavailable as err:
        progress.close(ok=False)
        raise UsageError(str(err)) from None
    except BaseException:
        progress.close(ok=False)
        raise
    progress.close(meshed=len(result["meshed"]), skipped=len(result["skipped"]))
    if progress.mode != "json":
        print(
            f"meshed {len(result['meshed'])} frame(s), skipped {len(result['skipped'])} "
            f"already meshed; voxel size {result['settings']['voxel_size']:g} m"
        )
    return 0
