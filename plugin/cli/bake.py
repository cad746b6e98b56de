"""`capilla bake`, `capilla scene-docs` and `capilla scene-schema`.

The baker (numba, trimesh) and the scene model (pydantic) are imported inside the run functions,
so that `capilla --help` and the cache commands start without them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from baker.limits import NAME_BYTES, long_name
from baker.threads import ONE_THREAD_BELOW
from plugin.cli import add_progress_flag
from plugin.errors import UsageError
from plugin.frames import parse_frames
from plugin.progress import Progress


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bake", help="simulate a scene into a particle cache")
    p.add_argument("scene", type=Path, help="scene file (.toml or .json)")
    p.add_argument(
        "--cache", type=_cache_folder, help="cache folder (default: output.cache of the scene)"
    )
    p.add_argument("--frames", help="frames to write, A:B within the scene's frames")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument(
        "--from-frame",
        type=_frame_number,
        metavar="N",
        help="bake frames N onward again with the scene as it is now, from the kept checkpoint "
        "nearest at or before N (output.checkpoint_every); frames before N stay as they are",
    )
    p.add_argument(
        "--blend-file",
        metavar="PATH",
        help="the .blend file that made this scene, recorded in the manifest (blend_file)",
    )
    p.add_argument(
        "--estimate",
        action="store_true",
        help="print the fluid and boundary particle counts and the memory estimate (a bake's "
        "first line), then stop: nothing is baked or written",
    )
    p.add_argument(
        "--threads",
        type=_thread_count,
        help="threads for every step, at least 1; more than the cores (or NUMBA_NUM_THREADS) "
        "runs on all of them, with a warning (default: all cores, one while under "
        f"{ONE_THREAD_BELOW:,} fluid particles)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key, e.g. fluid.viscosity=0.02 (see docs/scene.md)",
    )
    add_progress_flag(p)
    p.set_defaults(run=run_bake)

    d = sub.add_parser("scene-docs", help="print docs/scene.md, generated from the scene model")
    d.set_defaults(run=run_scene_docs)

    s = sub.add_parser(
        "scene-schema",
        help="print the scene model as JSON schema (defaults, units, limits, docs)",
        description="The JSON schema (draft 2020-12) of a scene file, from the scene model: every "
        "key with its type, default, limits, `description` (one line) and `unit` (SI). The "
        "Blender extension generates its properties from it. Keys are sorted, so the output "
        "changes only when the model does.",
    )
    s.set_defaults(run=run_scene_schema)


def _integer_of_at_least(least: int, noun: str, too_small: str):
    """An argparse type: an integer `noun` of at least `least` (its messages: exit 2)."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {noun}") from None
        if n < least:
            raise argparse.ArgumentTypeError(f"{n}: {too_small}")
        return n

    return parse


_thread_count = _integer_of_at_least(1, "whole number", "a bake needs at least 1 thread")
_frame_number = _integer_of_at_least(0, "frame number", "frame numbers are 0 or more")


def _cache_folder(text: str) -> Path:
    """argparse's type for --cache: Path("") would be the working folder, which nobody means."""
    if not text.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r}: an empty path; name the cache folder, or leave --cache out for the "
            "scene's output.cache"
        )
    return Path(text)


def _check_cache_path(cache: Path | None) -> None:
    if cache is not None and (part := long_name(cache)) is not None:
        raise UsageError(
            f"--cache {cache}: the name {part[:40]!r}... is longer than the {NAME_BYTES} bytes a "
            "folder name may have"
        )


def run_scene_docs(_args: argparse.Namespace) -> int:
    from baker import scene_io

    print(scene_io.docs_markdown(), end="")
    return 0


def run_scene_schema(_args: argparse.Namespace) -> int:
    from baker import scene_io

    print(scene_io.schema_json())
    return 0


def _estimate_line(scene, args: argparse.Namespace, progress: Progress | None):
    """The bake's first line: particle counts and memory (baker/memory.py), on stdout, as an
    `estimate` event with --progress json. Returns a function that prints it, once, when the
    bake has started (its first frame or step: a scene the bake refuses prints nothing on
    stdout). A scene whose meshes cannot be read yet (a resume that reads the cache's copies)
    gets no line: the bake reads them and says what is wrong."""
    from baker import memory
    from baker.errors import SceneError

    try:
        est = memory.estimate(scene, args.scene.parent)
    except SceneError as e:  # mesh errors know the key, not the file
        if args.estimate:
            raise SceneError(args.scene, e.key, e.problem) from None
        return lambda: None
    pending = [est]

    def show() -> None:
        if not pending:
            return
        pending.clear()
        if args.progress == "json":
            Progress("json", total=0, desc="").emit("estimate", **est.fields())
        elif progress is not None and progress.mode == "bar":
            from tqdm import tqdm

            tqdm.write(est.line(), file=sys.stdout)  # above the bar, which it redraws
        else:
            print(est.line(), flush=True)

    return show


def run_bake(args: argparse.Namespace) -> int:
    from baker import scene_io
    from baker.bake import BakeRequest, bake

    frames = parse_frames(args.frames) if args.frames else None
    if frames is not None and args.from_frame is not None:
        raise UsageError("--frames and --from-frame exclude each other: --from-frame N bakes N on")
    _check_cache_path(args.cache)
    scene, _ = scene_io.load(args.scene, args.overrides)  # early, clear errors
    if args.threads is not None:
        import numba

        cores = numba.config.NUMBA_NUM_THREADS  # all cores, or NUMBA_NUM_THREADS
        if args.threads > cores:
            print(
                f"capilla: warning: --threads {args.threads}: only {cores} available (the "
                f"machine's cores, or NUMBA_NUM_THREADS); using {cores}",
                file=sys.stderr,
            )
    first, last = frames or scene.scene.frames
    if args.from_frame is not None:
        first = args.from_frame
    if args.estimate:
        _estimate_line(scene, args, None)()
        return 0
    progress = Progress(args.progress, total=last - first + 1, desc=scene.scene.name)
    progress.watch_compiles()
    estimate_line = _estimate_line(scene, args, progress)

    started = []

    def on_step(frame: int, st) -> None:
        estimate_line()
        if not started:  # the Blender extension times a bake's start by this event
            started.append(True)
            progress.emit("start", frame=frame, particles=st.n)
        progress.status(
            f"f{frame} t={st.t:.3f}s dt={st.dt * 1e3:.2f}ms n={st.n} it={st.iterations}"
        )

    def on_frame(frame: int, sim_time: float, **stats) -> None:
        estimate_line()
        if frame < first:
            return
        progress.advance(
            "frame",
            frame=frame,
            sim_time=round(sim_time, 6),
            particles=stats["particles"],
            steps=stats["steps"],
            dt_min=stats["dt_min"],
            dt_max=stats["dt_max"],
            status=f"f{frame} t={sim_time:.3f}s n={stats['particles']}",
        )

    def warn(msg: str) -> None:
        print(f"capilla: warning: {msg}", file=sys.stderr)

    req = BakeRequest(
        scene_path=args.scene,
        cache=args.cache,
        frames=frames,
        overrides=args.overrides,
        resume=args.resume,
        from_frame=args.from_frame,
        blend_file=str(Path(args.blend_file).absolute()) if args.blend_file else None,
        threads=args.threads,
        on_frame=on_frame,
        on_step=on_step,
    )
    try:
        manifest = bake(req, warn=warn)
    except BaseException:
        progress.close(ok=False)
        raise
    progress.close(frames=len(manifest["frame_stats"]), wall_s_total=manifest["wall_s"])
    return 0
