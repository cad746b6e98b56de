"""`capilla export | info | free | plot | preview`: the cache commands (docs/cache-commands.md).
Each parser's `run` returns the exit status; bad input raises CacheError or UsageError, which
plugin/cli/__init__.py turns into a message and status 2, and an OSError on the way becomes a
CacheError naming the path (plugin/tools/guards.py)."""

from __future__ import annotations

import argparse
import functools
import json
from collections.abc import Callable
from pathlib import Path

from plugin.errors import UsageError


def _os_errors(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    @functools.wraps(run)
    def wrapped(args: argparse.Namespace) -> int:
        from plugin.tools.guards import os_errors  # here: `capilla --help` loads no numpy

        with os_errors(f"capilla {args.command} {args.cache}"):
            return run(args)

    return wrapped


def _frames(text: str | None) -> tuple[int, int] | frozenset[int] | None:
    from plugin.frames import parse_frame_selection

    return None if text is None else parse_frame_selection(text)


def _cache(path: str):
    """The Cache the command works on (baker.cache.Cache): every tool below takes it."""
    from baker.cache import Cache, CacheError

    if not Path(path).is_dir():
        raise CacheError(f"{path}: no such cache folder")
    return Cache(path)


@_os_errors
def _run_export(args: argparse.Namespace) -> int:
    from plugin.export.usd import export_usd
    from plugin.progress import Progress

    if args.scheduler is not None and not args.per_frame:
        raise UsageError("--scheduler spreads the per-frame layers: add --per-frame")
    cache = _cache(args.cache)
    frames = _frames(args.frames)
    from plugin.tools.cachetools import select_frames

    progress = Progress(args.progress, len(select_frames(cache, frames)), "export")
    try:
        summary = export_usd(
            cache,
            args.usd,
            frames,
            per_frame=args.per_frame,
            progress=progress,
            up_axis=args.up_axis,
            scheduler=args.scheduler,
        )
    except BaseException:
        progress.close(ok=False)
        raise
    progress.close(usd=summary["usd"])
    if progress.mode != "json":
        first, last = summary["frames"]
        what = [f"{summary['particles_frames']} particle frames"]
        if summary["surface_frames"]:
            what.append(f"{summary['surface_frames']} surface frames")
        if summary["volume_frames"]:
            what.append(f"{summary['volume_frames']} VDB frames")
        layers = f", {len(summary['layers'])} clip layers" if summary["per_frame"] else ""
        print(
            f"wrote {summary['usd']}: frames {first}-{last}, {', '.join(what)}, "
            f"{summary['colliders']} colliders{layers} in {summary['wall_s']:.1f} s"
        )
    return 0


@_os_errors
def _run_info(args: argparse.Namespace) -> int:
    from plugin.tools.cachetools import format_info, info

    d = info(_cache(args.cache))
    print(json.dumps(d, indent=1) if args.json else format_info(d))
    return 0


@_os_errors
def _run_free(args: argparse.Namespace) -> int:
    from plugin.tools.cachetools import format_free, free

    if not (args.all or args.meshes or args.from_frame is not None):
        raise UsageError(
            f"free {args.cache}: removed nothing; say what to remove: --all (the whole bake), "
            "--from-frame N (frame N and later) or --meshes (mesh/ and surface/ only)"
        )
    if args.from_frame is not None and args.from_frame < 0:
        raise UsageError(f"--from-frame {args.from_frame}: frame numbers are not negative")
    cache = _cache(args.cache)
    result = free(cache, everything=args.all, from_frame=args.from_frame, meshes=args.meshes)
    print(format_free(cache, result))
    return 0


@_os_errors
def _run_plot(args: argparse.Namespace) -> int:
    from plugin.tools.plot import parse_size, plot

    out = plot(_cache(args.cache), args.output, size=parse_size(args.size))
    print(f"wrote {out}")
    return 0


@_os_errors
def _run_preview(args: argparse.Namespace) -> int:
    from plugin.tools.plot import parse_size
    from plugin.tools.preview import preview

    if args.frame is not None and args.frames is not None:
        raise UsageError("preview: give --frame N or --frames A:B, not both")
    frames = _frames(args.frames) if args.frames is not None else None
    written = preview(
        _cache(args.cache),
        args.output,
        frame=args.frame,
        frames=frames,
        size=parse_size(args.size),
        show=args.show,
        wetness=args.wetness,
        progress=args.progress,
    )
    if len(written) == 1:
        print(f"wrote {written[0]}")
    else:
        print(f"wrote {len(written)} images to {Path(written[0]).parent}")
    return 0


def register(subparsers) -> None:
    _register_export(subparsers)
    _register_info_and_free(subparsers)
    _register_pictures(subparsers)


def _register_export(subparsers) -> None:
    from plugin.cli import add_progress_flag

    p = subparsers.add_parser(
        "export", help="write the cache as a USD stage (particles, surface, VDB)"
    )
    p.add_argument("cache", help="cache folder")
    p.add_argument("--usd", help="stage to write, .usdc or .usda (default CACHE/fluid.usdc)")
    p.add_argument(
        "--frames", help="A:B inclusive, or a frame set such as 1-72x2 (default: every baked frame)"
    )
    p.add_argument(
        "--per-frame",
        action="store_true",
        help="one layer per frame under <stem>_frames/, stitched as value clips by the stage",
    )
    p.add_argument(
        "--up-axis",
        choices=("Z", "Y"),
        default="Z",
        help="Z (default, the cache's own) or Y (Houdini, Maya): the stage turns the data Y-up",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="with --per-frame: a Dask scheduler whose workers write the frame layers",
    )
    add_progress_flag(p)
    p.set_defaults(run=_run_export)


def _register_info_and_free(subparsers) -> None:
    p = subparsers.add_parser("info", help="what a cache holds: frames, counts, dt, disk use")
    p.add_argument("cache", help="cache folder")
    p.add_argument("--json", action="store_true", help="one JSON object (for scripts)")
    p.set_defaults(run=_run_info)

    p = subparsers.add_parser(
        "free",
        help="remove bake results: --all, --from-frame N or --meshes",
        description="Removes only what capilla wrote into the cache (a file of yours in the "
        "folder stays, and so does the folder then). One flag says what: --all, --from-frame N "
        "or --meshes; with none, nothing is removed (exit 2). Any free also removes the USD "
        "export inside the cache, which would show frames that are gone.",
    )
    p.add_argument("cache", help="cache folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--all", action="store_true", help="remove the whole cache folder")
    g.add_argument(
        "--from-frame",
        type=int,
        metavar="N",
        help="remove frame N and later (bake --resume then continues from N-1)",
    )
    g.add_argument("--meshes", action="store_true", help="remove mesh/ and surface/ only")
    p.set_defaults(run=_run_free)


def _register_pictures(subparsers) -> None:
    from plugin.cli import add_progress_flag

    p = subparsers.add_parser(
        "plot", help="dt, iterations, density error and particle count over simulated time"
    )
    p.add_argument("cache", help="cache folder")
    p.add_argument("-o", "--output", help="PNG to write (default CACHE/stats.png)")
    p.add_argument("--size", default="1600x1000", help="WIDTHxHEIGHT in pixels (default 1600x1000)")
    p.set_defaults(run=_run_plot)

    p = subparsers.add_parser(
        "preview", help="shaded software render of a frame (surface, or particles by speed)"
    )
    p.add_argument("cache", help="cache folder")
    p.add_argument("--frame", type=int, help="frame to render (default: the last baked frame)")
    p.add_argument("--frames", help="A:B or a frame set such as 1-72x2: render a sequence (see -o)")
    p.add_argument(
        "-o",
        "--output",
        help="PNG for one frame; for --frames a folder, or a name with a frame pattern "
        "($F4, #### or %%04d: shot/f_$F4.png); default CACHE/preview/fluid_####.png",
    )
    p.add_argument("--size", default="960x540", help="WIDTHxHEIGHT in pixels (default 960x540)")
    p.add_argument(
        "--show",
        choices=("auto", "surface", "particles"),
        default="auto",
        help="auto: the surface mesh where the frame is meshed, else particles by speed",
    )
    p.add_argument(
        "--wetness",
        action="store_true",
        help="colour the colliders by their wetness map (dry grey to wet teal)",
    )
    add_progress_flag(p)
    p.set_defaults(run=_run_preview)
