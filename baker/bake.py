"""The bake: frames, cache files, checkpoints, lock and failure checks around `Simulation.step`.

Plain Python orchestration; the physics is in solver.py. Per frame: step until the frame time,
write particles/fluid_####.npz, append the frame's steps to stats.jsonl, update manifest.json,
and every `output.checkpoint_every` frames write checkpoint/state.npz (full precision). A signal
(SIGINT / SIGTERM) stops at the next step boundary with a checkpoint, so the cache resumes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import math
import os
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from baker import memory, rebake, scene_io
from baker.cache import (
    TMP_MARK,
    WRITERS_LOCK,
    Cache,
    Manifest,
    atomic_write,
    damaged,
    frame_key,
    scene_files,
)
from baker.errors import BakeError, DiskFull, Interrupted, SceneError
from baker.limits import MESH_BYTES, read_regular
from baker.scene import Scene
from baker.solver import PARTICLE_FIELDS, FluidState, Simulation, StepStats
from baker.stop import requested as stop_requested
from baker.threads import StepThreads
from baker.wetness import Wetness

# Per-particle fields a checkpoint written before them lacks (read_checkpoint fills them in).
LATER_FIELDS = ("age", "source")
STUCK_SOLVER_STEPS = 50  # consecutive steps at max_iterations that count as a failed bake
SANE_SPEED = 1000.0  # m/s; faster than this is a blown-up state, not a splash
# Weakly compressible SPH holds a liquid's density within 1 % (Monaghan 1994: a speed of sound
# ten times the flow's); a frame whose steps leave ten times that on average, either way, is
# no longer a liquid held incompressible. The examples' bakes and the test scenes stay within
# 0.5 % a frame (tests/test_bake_cli.py's falling block: -0.45 %, a step -2.1 %); a fixed dt of
# 10 s averages -28 % (the pressure solve stops at any error under its tolerance, negative too).
DENSITY_ERROR_BOUND = 0.1


@dataclass
class FrameAccumulator:
    """Statistics of the steps of the frame being baked."""

    steps: int = 0
    dt_min: float = math.inf
    dt_max: float = 0.0
    iterations: int = 0
    density_error: float = 0.0
    stuck: int = 0  # consecutive steps at max_iterations (carried across frames)
    kept_out: int = 0  # particles the collision safety net moved, summed over the frame's steps
    lines: list[dict] = field(default_factory=list)

    def add(self, frame: int, st: StepStats, max_iterations: int) -> None:
        self.steps += 1
        self.dt_min = min(self.dt_min, st.dt)
        self.dt_max = max(self.dt_max, st.dt)
        self.iterations += st.iterations
        self.density_error += st.density_error
        self.kept_out += st.kept_out
        self.stuck = self.stuck + 1 if st.iterations >= max_iterations else 0
        self.lines.append({"frame": frame, **st.as_json()})

    def summary(self) -> dict:
        n = max(self.steps, 1)
        return {
            "steps": self.steps,
            "dt_min": self.dt_min if self.steps else None,
            "dt_max": self.dt_max if self.steps else None,
            "mean_iterations": self.iterations / n,
            "mean_density_error": self.density_error / n,
            "kept_out": self.kept_out,
        }

    def to_meta(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_meta(cls, meta: dict) -> FrameAccumulator:
        return cls(**meta)


Callback = Callable[..., None]
T = TypeVar("T")


@dataclass
class BakeRequest:
    scene_path: Path
    cache: Path | None = None
    frames: tuple[int, int] | None = (
        None  # frames to write; simulation starts at the first scene frame
    )
    overrides: list[str] = field(default_factory=list)
    resume: bool = False
    from_frame: int | None = None  # bake again from this frame with the scene as it is now
    blend_file: str | None = None  # the .blend that made the scene, recorded in the manifest
    threads: int | None = None
    on_frame: Callback | None = None  # on_frame(frame=, of=, sim_time=, particles=, ...)
    on_step: Callback | None = None  # on_step(frame, StepStats)


def resolve_cache(scene: Scene, scene_path: Path, cache: Path | None) -> Path:
    return Path(cache) if cache is not None else (scene_path.parent / scene.output.cache)


# -- checkpoints ---------------------------------------------------------------------------------


def write_checkpoint(
    cache: Cache, state: FluidState, next_frame: int, acc: FrameAccumulator, sha: str
) -> None:
    meta = {
        "next_frame": next_frame,
        "t": state.t,
        "steps": state.steps,
        "removed": state.removed,
        "next_id": state.next_id,
        "emitted": list(state.emitted),
        "scene_sha256": sha,
        "frame_accumulator": acc.to_meta(),
    }
    cache.write_checkpoint(state.arrays(), meta)


def read_checkpoint(
    cache: Cache, emitters: int | None = None, path: Path | None = None
) -> tuple[FluidState, int, FrameAccumulator, str]:
    """The state a resume continues (`path`: a kept checkpoint instead of the latest);
    `emitters`: the scene's count, which the meta's layer counts must match (None: not
    checked)."""
    names = tuple(f.name for f in PARTICLE_FIELDS if f.name not in LATER_FIELDS)
    arrays, meta = cache.read_checkpoint(names, LATER_FIELDS, path)
    _check_state_meta(cache.checkpoint_path, meta, emitters)
    n = len(arrays["x"]) if arrays["x"].ndim else 0
    # A checkpoint written before the attributes existed: its fluid counts as the first
    # source's, there since t = 0.
    arrays.setdefault("age", np.full(n, float(meta.get("t", 0.0))))
    arrays.setdefault("source", np.zeros(n, np.int32))
    _check_state_arrays(cache.checkpoint_path, arrays)
    try:
        state = FluidState(
            **arrays,
            t=meta["t"],
            steps=meta["steps"],
            removed=meta["removed"],
            next_id=meta["next_id"],
            emitted=tuple(meta["emitted"]),
        )
        acc = FrameAccumulator.from_meta(meta["frame_accumulator"])
        return state, meta["next_frame"], acc, meta["scene_sha256"]
    except (KeyError, TypeError) as e:
        raise damaged(cache.checkpoint_path, "checkpoint", f"its meta lacks {e}") from None


def _check_state_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Refuse a checkpoint whose arrays the kernels cannot step: each must have its field's
    dtype and the shape (N, *field shape) with one N, and every number be finite. The kernels
    index without bounds checks, so an array that does not fit would read past another's end."""
    n = arrays["x"].shape[0] if arrays["x"].ndim else 0
    for f in PARTICLE_FIELDS:
        a = arrays[f.name]
        want = (n, *f.shape)
        if a.dtype != np.dtype(f.dtype) or a.shape != want:
            raise damaged(
                path,
                "checkpoint",
                f"its array {f.name} is {a.dtype} of shape {a.shape}; the state needs "
                f"{np.dtype(f.dtype)} of shape {want}",
            )
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise damaged(path, "checkpoint", f"its array {f.name} holds NaN or infinite values")


def _check_state_meta(path: Path, meta: dict, emitters: int | None) -> None:
    """The meta's numbers are the kinds the bake computes with, one layer count an emitter (a
    missing key: read_checkpoint's own message)."""
    t = meta.get("t", 0.0)
    counts = [meta.get(k, 0) for k in ("steps", "removed", "next_id")]
    emitted = meta.get("emitted", [])
    if not (
        isinstance(t, int | float)
        and not isinstance(t, bool)
        and math.isfinite(t)
        and all(type(c) is int and c >= 0 for c in counts)
        and isinstance(emitted, list)
        and all(type(e) is int and e >= 0 for e in emitted)
    ):
        raise damaged(
            path,
            "checkpoint",
            "its meta's t, steps, removed, next_id or emitted is not the number(s) a bake writes",
        )
    if emitters is not None and len(emitted) != emitters:
        raise damaged(
            path,
            "checkpoint",
            f"its meta's emitted counts layers of {len(emitted)} emitter(s); the scene has "
            f"{emitters}",
        )


# -- the bake ------------------------------------------------------------------------------------


def _stop_handler(flag: dict) -> Callable:
    def handler(signum: int, _frame: object) -> None:
        flag["signal"] = signum

    return handler


def _check_state(sim: Simulation, st: StepStats, acc: FrameAccumulator, frame: int) -> None:
    """Stop a bake that has blown up, before it writes garbage."""
    x, v = sim.state.x, sim.state.v
    # The bounds, not st.dt: landing on a frame may shorten a step below them, harmlessly.
    bound = min(
        st.cfl_bound,
        st.force_bound,
        st.capillary_bound,
        st.viscous_bound,
        sim.scene.time_step.dt_max,
    )
    cause = None
    if not (np.isfinite(x).all() and np.isfinite(v).all()) or not math.isfinite(st.dt):
        cause = "positions or velocities became NaN or infinite"
    elif (speed := max(st.v_max, st.speed_after)) > SANE_SPEED:
        cause = f"a particle moves at {speed:.3g} m/s (more than {SANE_SPEED:g} m/s)"
    elif sim.scene.time_step.mode == "adaptive" and bound < sim.scene.time_step.dt_min:
        cause = f"the time step fell to {bound:.3g} s, below time_step.dt_min"
    elif acc.stuck >= STUCK_SOLVER_STEPS:
        cause = (
            f"the pressure solver hit solver.max_iterations for {acc.stuck} steps in a row "
            "and no longer converges"
        )
    if cause:
        raise _unstable(frame, sim.state.t, cause)


def _check_density(sim: Simulation, acc: FrameAccumulator, frame: int) -> None:
    """Stop a bake whose frame just stepped held the fluid's density off by DENSITY_ERROR_BOUND
    on average, before it is written."""
    mean = acc.summary()["mean_density_error"]
    if acc.steps and abs(mean) > DENSITY_ERROR_BOUND:
        fixed = sim.scene.time_step.mode == "fixed"
        raise _unstable(
            frame,
            sim.state.t,
            f"the pressure solve left the frame's steps a mean density error of {mean:.1%} "
            f"(more than {DENSITY_ERROR_BOUND:.0%} either way): the time step "
            f"({acc.dt_max:.3g} s) is too long for it"
            + (" (time_step.dt with time_step.mode = fixed)" if fixed else ""),
        )


def _unstable(frame: int, t: float, cause: str) -> BakeError:
    return BakeError(
        f"the bake became unstable at frame {frame} (t = {t:.6g} s): {cause}. "
        "Frames before it are intact. Try a smaller time_step.dt_max, lower surface tension or "
        "adhesion coefficients, or finer particles (smaller fluid.particle_radius)."
    )


def _write_or_fail(write: Callable[[], T], what: str) -> T:
    try:
        return write()
    except DiskFull as e:
        raise DiskFull(
            f"{e} ({what}). Every frame before it is intact; free space and run the bake again "
            "with --resume."
        ) from None


def new_manifest(scene: Scene, sha: str) -> Manifest:
    return Manifest(
        fps=scene.scene.fps,
        frames=list(scene.scene.frames),
        particle_radius=scene.fluid.particle_radius,
        scene_name=scene.scene.name,
        scene=scene.model_dump(mode="json"),
        scene_sha256=sha,
        rest_density=scene.fluid.rest_density,
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    )


@dataclass(frozen=True)
class _Input:
    key: str  # e.g. boundary[0].path
    source: Path  # the scene's file (absolute); it may be gone when the cache has travelled
    name: str  # its copy: CACHE/input/NAME


def _inputs(scene: Scene, scene_path: Path) -> list[_Input]:
    """The files a scene (read from `scene_path`) uses (cache.scene_files), each with a unique
    copy name (the file's own name, numbered when two differ only in their folder), in the order
    of cache.scene_files so a resume finds the same names."""
    out: list[_Input] = []
    names: dict[str, Path] = {}
    for key, item, field_name in scene_files(scene.model_dump(mode="json")):
        try:
            src = (scene_path.parent / item[field_name]).resolve()
        except (RuntimeError, OSError):  # a loop of links (RuntimeError before Python 3.13)
            raise SceneError(
                scene_path,
                f"{key}.{field_name}",
                f"{item[field_name]}: a loop of symbolic links, not an input file",
            ) from None
        name = src.name
        n = 1
        while name in names and names[name] != src:
            name = f"{src.stem}_{n}{src.suffix}"
            n += 1
        names[name] = src
        out.append(_Input(f"{key}.{field_name}", src, name))
    return out


def _with_paths(scene: Scene, paths: list[str], **changes: str) -> Scene:
    """The scene with its input files' paths replaced in cache.scene_files order, and output
    keys changed."""
    doc = scene.model_dump(mode="json")
    for (_, item, field_name), path in zip(scene_files(doc), paths, strict=True):
        item[field_name] = path
    doc["output"].update(changes)
    return scene_io.validate(doc)


def _check_inputs(
    cache: Cache, inputs: list[_Input], scene_path: Path, resume: bool, rebaking: bool = False
) -> list[str]:
    """Where each input mesh is read from: the scene's file, or the cache's copy when the
    scene's is gone (a cache that travelled). A resume refuses a mesh that changed; a re-bake
    from a frame takes it (its copy is replaced)."""
    where = []
    for inp in inputs:
        copy, _ = cache.input_file(inp.name)
        if resume and not inp.source.exists() and copy.is_file():
            where.append(str(copy.resolve()))
            continue
        if rebaking:
            pass
        elif resume and inp.source.is_file() and copy.is_file() and copy.resolve() != inp.source:
            if _mesh_bytes(copy, inp.key, scene_path) != _mesh_bytes(
                inp.source, inp.key, scene_path
            ):
                raise SceneError(
                    scene_path,
                    inp.key,
                    f"{inp.source} changed since this cache was baked (its copy is {copy}); "
                    "bake into a new cache, or run `capilla free CACHE --all` first",
                )
        where.append(str(inp.source))  # a missing or unreadable mesh: load_mesh says why
    return where


def _mesh_bytes(path: Path, key: str, scene_path: Path) -> bytes:
    try:
        return read_regular(path, MESH_BYTES)
    except (OSError, ValueError) as e:  # NotReadable included
        raise SceneError(scene_path, key, f"cannot read {path}: {e}") from None


def _check_folder(cache: Cache, scene_path: Path, inputs: list[_Input]) -> None:
    """A fresh bake goes only into a new or empty folder, or one holding only what the format
    owns (a scene and its input meshes written by the Blender extension, a dead bake's lock):
    never into a folder of the user's."""
    if not cache.root.exists():
        return
    if not cache.root.is_dir():
        raise SceneError(scene_path, "output.cache", f"{cache.root} is a file, not a folder")
    foreign = cache.foreign(None, {cache.input_file(i.name)[1] for i in inputs})
    if foreign:
        more = f" and {len(foreign) - 8} more" if len(foreign) > 8 else ""
        shown = ", ".join(foreign[:8]) + more
        raise SceneError(
            scene_path,
            "output.cache",
            f"{cache.root} is not empty and is not a capilla cache (it holds {shown}); bake into "
            "a new or empty folder",
        )


def bake(req: BakeRequest, warn: Callable[[str], None] = print) -> dict:
    """Run (or resume, or re-bake from a frame) a bake; returns the final manifest (its JSON
    document). Raises SceneError, CacheError, CacheInUse, BakeError (DiskFull) or Interrupted.

    The cache gets a copy of every mesh the scene uses (CACHE/input/) and a scene.toml that
    refers to those copies, so it meshes, exports, previews and resumes wherever it is moved;
    a resume reads the copies when the scene's own meshes are gone."""
    scene_path = Path(req.scene_path)
    scene, _ = scene_io.load(scene_path, req.overrides)
    first, last = scene.scene.frames
    write_from, write_to = req.frames or (first, last)
    if write_from < first or write_to > last:
        raise SceneError(
            scene_path,
            "scene.frames",
            f"--frames {write_from}:{write_to} lies outside the scene's frames {first}:{last}",
        )
    cache = Cache(resolve_cache(scene, scene_path, req.cache))
    inputs = _inputs(scene, scene_path)
    if cache.is_cache():
        cache.manifest()  # another tool's manifest.json, or a damaged one: CacheError naming it
    if req.from_frame is not None:
        rebake.check_from_frame(scene, scene_path, cache, req.from_frame)
        write_from = req.from_frame
    elif cache.is_cache() and not req.resume:
        raise SceneError(
            scene_path,
            None,
            f"the cache {cache.root} already exists: pass --resume to continue it, --from-frame "
            f"N to bake it again from frame N, or run `capilla free {cache.root} --all` to start "
            "over",
        )
    resume = (req.resume or req.from_frame is not None) and cache.is_cache()
    if not resume:
        _check_folder(cache, scene_path, inputs)
    sources = _check_inputs(cache, inputs, scene_path, resume, req.from_frame is not None)
    readable = _with_paths(scene, sources)  # meshes read from where they are now
    memory.check_fits(readable, scene_path)
    # The cache's own scene: meshes in input/, the cache where the scene file is.
    scene = _with_paths(scene, [cache.input_file(i.name)[1] for i in inputs], cache=".")
    sha = scene_io.scene_sha256(scene)
    created = _make_writable(cache, scene_path)
    ctx = _Start(req, cache, scene, readable, sha, scene_path, inputs, sources)
    with _holding(cache, created, warn):
        cache.remove_temporaries()
        if req.from_frame is not None:
            sim, next_frame, acc, wall_before = _start_from_frame(ctx)
        else:
            started = _start(ctx, resume, warn)
            if isinstance(started, Manifest):  # already complete
                return started.to_json()
            sim, next_frame, acc, wall_before = started
        threads = StepThreads(req.threads)
        run = _Run(sim, req, cache, sha, threads, write_from, write_to, wall_before)
        run.record_from = write_from if req.from_frame is not None else first
        run.wetness = _wetness(sim, cache, next_frame)
        return _run_frames(run, next_frame, acc).to_json()


def _wetness(sim: Simulation, cache: Cache, next_frame: int) -> Wetness | None:
    """The wetness map a bake continues: dry at the scene's first frame, else the saved map of
    the frame before `next_frame` (dry when it has none)."""
    if not sim.boundary.count:
        return None
    scene = sim.scene
    w = Wetness(sim.boundary.object_index, [b.drying_time for b in scene.boundary], sim.h)
    if next_frame > scene.scene.frames[0]:
        w.restore(cache.read_wetness(next_frame - 1), scene.frame_time(next_frame - 1))
    return w


@dataclass
class _Start:
    """What starting a bake needs: the request, its cache, the cache's own scene and the one
    whose meshes are read from where they are now, its hash, the scene file and the inputs."""

    req: BakeRequest
    cache: Cache
    scene: Scene
    readable: Scene
    sha: str
    scene_path: Path
    inputs: list[_Input]
    sources: list[str]


def _simulation(ctx: _Start, state: FluidState | None) -> Simulation:
    try:
        return Simulation(ctx.readable, ctx.scene_path.parent, state)
    except SceneError as e:  # geometry errors know the key, not the file
        raise SceneError(ctx.scene_path, e.key, e.problem) from None


def _start(ctx: _Start, resume: bool, warn: Callable[[str], None]):
    """A fresh bake's files, or a resume's state: (simulation, next frame, accumulator, wall
    time before), or the manifest of a resume that has nothing left to do."""
    cache, scene, sha = ctx.cache, ctx.scene, ctx.sha
    first, last = scene.scene.frames
    state = None
    manifest = _check_resume(cache, scene, sha, ctx.scene_path, warn) if resume else None
    if manifest is not None and cache.has_checkpoint():
        if manifest.complete and ctx.req.frames is None and manifest.frames[1] >= last:
            warn(f"{cache.root}: the bake is already complete ({first}:{last}); nothing to do")
            return manifest
        state, next_frame, acc, _ = read_checkpoint(cache, len(scene.fluid.emitter))
    sim = _simulation(ctx, state)
    if state is not None:
        if manifest.scene_sha256 != sha:  # a change a resume allows (rebake.resume_allowed)
            _adopt_scene(ctx, next_frame)
        wall_before = _drop_records_from(cache, next_frame)
        return sim, next_frame, acc, wall_before
    _write_scene_files(ctx, sim)
    cache.clear_stats()
    m = new_manifest(scene, sha)
    m.blend_file = ctx.req.blend_file
    _write_or_fail(lambda: cache.write_manifest(m), "manifest.json")
    return sim, first, FrameAccumulator(), 0.0


def _write_scene_files(ctx: _Start, sim: Simulation) -> None:
    """The input meshes' copies, scene.toml and boundary.npz of the scene being baked."""
    cache = ctx.cache
    for inp, src in zip(ctx.inputs, ctx.sources, strict=True):
        _write_or_fail(lambda i=inp, s=src: cache.write_input(i.name, Path(s)), inp.key)
    text = scene_io.resolved_toml(ctx.scene).encode("utf-8")
    _write_or_fail(lambda: atomic_write(cache.scene_path, text), "scene.toml")
    b = sim.boundary
    # Rest pose: a moving boundary's particles in its own space (its poses are per frame).
    _write_or_fail(
        lambda: cache.write_boundary(b.rest_position, b.volume, b.object_index), "boundary.npz"
    )


def _adopt_scene(ctx: _Start, from_frame: int) -> None:
    """The cache's scene becomes ctx.scene from `from_frame` on: scene.toml and the manifest's
    scene, hash, frame range and scene_ranges (the blend file too, when the request names one)."""
    cache, scene = ctx.cache, ctx.scene
    text = scene_io.resolved_toml(scene).encode("utf-8")
    _write_or_fail(lambda: atomic_write(cache.scene_path, text), "scene.toml")
    baked = cache.frames()
    with cache.update_manifest() as m:
        rebake.start_range(m, from_frame, ctx.sha, baked)
        m.scene = scene.model_dump(mode="json")
        m.scene_sha256 = ctx.sha
        m.frames = list(scene.scene.frames)
        m.scene_name = scene.scene.name
        m.complete = False
        if ctx.req.blend_file is not None:
            m.blend_file = ctx.req.blend_file


def _start_from_frame(ctx: _Start):
    """--from-frame N: the state of the kept checkpoint nearest at or before N (or the scene's
    start), the cache's scene replaced by this one, and the old scene's records from N on
    dropped. Returns (simulation, next frame, accumulator, wall time before)."""
    cache, scene, n = ctx.cache, ctx.scene, ctx.req.from_frame
    path, next_frame = rebake.starting_checkpoint(cache, n)
    state, acc = None, FrameAccumulator()
    if path is not None:
        old = cache.manifest().scene
        rebake.check_checkpoint_fits(old, scene.model_dump(mode="json"), ctx.scene_path, n)
        state, next_frame, acc, _ = read_checkpoint(cache, len(scene.fluid.emitter), path)
    else:
        next_frame = scene.scene.frames[0]
    sim = _simulation(ctx, state)
    _write_scene_files(ctx, sim)
    with cache.update_manifest() as m:
        rebake.forget_from(cache, m, n, next_frame)
        wall_before = m.wall_s
    _adopt_scene(ctx, n)
    cache.truncate_stats(n)
    return sim, next_frame, acc if state is not None else FrameAccumulator(), wall_before


def _make_writable(cache: Cache, scene_path: Path) -> bool:
    """Create the cache folder if need be and check that it takes a file; whether it was made."""
    created = not cache.root.exists()
    try:
        cache.root.mkdir(parents=True, exist_ok=True)
        probe = cache.root / f".write-test{TMP_MARK}{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise SceneError(
            scene_path, "output.cache", f"cannot write the cache folder {cache.root}: {e.strerror}"
        ) from None
    return created


def _check_resume(
    cache: Cache, scene: Scene, sha: str, scene_path: Path, warn: Callable[[str], None]
) -> Manifest:
    """The manifest a resume continues, if its frames were baked from this scene. With or
    without a checkpoint: the frames of another scene stay on disk beyond the ones a resume
    bakes again, and the two would read as one simulation."""
    manifest = cache.manifest()
    new = scene.model_dump(mode="json")
    if manifest.scene_sha256 != sha and not rebake.resume_allowed(manifest.scene, new):
        raise SceneError(scene_path, None, _scene_change_message(manifest.scene, scene))
    if not cache.has_checkpoint():
        first = scene.scene.frames[0]
        warn(f"{cache.root}: no checkpoint left (freed?); baking again from frame {first}")
    return manifest


def _drop_records_from(cache: Cache, next_frame: int) -> float:
    """Forget the steps and frame records from `next_frame` on, which a resume bakes again;
    returns the wall time spent before."""
    cache.truncate_stats(next_frame)
    with cache.update_manifest() as m:
        m.frame_stats = {k: v for k, v in m.frame_stats.items() if int(k) < next_frame}
        return m.wall_s


@contextlib.contextmanager
def _holding(cache: Cache, created: bool, warn: Callable[[str], None]) -> Iterator[None]:
    """The bake's hold on its cache: CACHE/lock, and the writers' lock shared (free waits for
    it). A disk too full for their name tags says how to go on, as a frame's failed write does."""
    with contextlib.ExitStack() as stack:
        stack.enter_context(_removed_if_refused(cache.root, created))
        _write_or_fail(lambda: stack.enter_context(cache.bake_lock(warn)), "the cache's lock")
        _write_or_fail(lambda: stack.enter_context(cache.writing("baked")), "its writer's tag")
        yield


@contextlib.contextmanager
def _removed_if_refused(cache: Path, created: bool):
    """A scene refused (SceneError) before any file was written leaves no cache folder behind
    (the writers' lock file, which the bake made on entering, goes with it)."""
    try:
        yield
    except SceneError:
        if created and cache.is_dir():
            if [p.name for p in cache.iterdir()] == [WRITERS_LOCK]:
                (cache / WRITERS_LOCK).unlink()
            with contextlib.suppress(OSError):
                cache.rmdir()  # only if empty: never a file that was baked
        raise


def _scene_change_message(old: dict, scene: Scene) -> str:
    what = rebake.describe(rebake.scene_changes(old, scene.model_dump(mode="json")))
    return (
        f"the scene changed since this cache was baked ({what or 'the resolved scene differs'}); "
        "resuming would mix two simulations (a resume may only add frames at the end). Bake it "
        "again from a frame with --from-frame N, bake into a new cache, or run `capilla free "
        "CACHE --all` first"
    )


@dataclass
class _Run:
    """What every frame of one bake shares: the simulation, the request, the cache it writes,
    the scene hash its checkpoints carry, the step threads, the frames written and the wall time
    of earlier sessions of this bake."""

    sim: Simulation
    req: BakeRequest
    cache: Cache
    sha: str
    threads: StepThreads
    write_from: int
    write_to: int
    wall_before: float
    started: float = field(default_factory=time.monotonic)
    record_from: int = 0  # frames before it are simulated only (a re-bake's gap): no records
    wetness: Wetness | None = None  # the obstacles' wetness map (None: no boundary)


def _run_frames(run: _Run, next_frame: int, acc: FrameAccumulator) -> Manifest:
    stop: dict = {}
    handler = _stop_handler(stop)
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    run.started = time.monotonic()
    manifest = None
    try:
        for frame in range(next_frame, run.write_to + 1):
            frame_started = time.monotonic()
            _simulate_frame(run, frame, acc, stop)
            stats = {
                "time": run.sim.scene.frame_time(frame),
                "particles": int(len(run.sim.state.x)),
                **acc.summary(),
                "removed_total": run.sim.state.removed,
                "wall_s": round(time.monotonic() - frame_started, 4),
            }
            recorded, acc = _record_frame(run, frame, acc, stats)
            manifest = recorded or manifest
            if run.req.on_frame:
                run.req.on_frame(frame=frame, sim_time=stats["time"], **stats)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return manifest if manifest is not None else run.cache.manifest()


def _simulate_frame(run: _Run, frame: int, acc: FrameAccumulator, stop: dict) -> None:
    """Step until the frame's time; a SIGINT/SIGTERM checkpoints and raises Interrupted."""
    sim, scene = run.sim, run.sim.scene
    target = scene.frame_time(frame)
    run.threads.for_particles(len(sim.state.x))  # emitters change the count between frames
    while sim.state.t < target:
        if stop or stop_requested(run.cache.root):  # a signal, or baker/stop.py's requests
            write_checkpoint(run.cache, sim.state, frame, acc, run.sha)
            raise Interrupted(
                f"interrupted at frame {frame} (t = {sim.state.t:.6g} s); "
                "checkpoint written, resume with --resume"
            )
        st = sim.step(target)
        acc.add(frame, st, scene.solver.max_iterations)
        _check_state(sim, st, acc, frame)
        if run.req.on_step:
            run.req.on_step(frame, st)
    _check_density(sim, acc, frame)


def _record_in_manifest(run: _Run, frame: int, stats: dict) -> Manifest:
    """The frame's record, in a locked read-modify-write (a mesher or an export may be recording
    meanwhile); returns the manifest written."""
    sim = run.sim
    with run.cache.update_manifest() as manifest:
        # Moving boundaries' poses by boundary index: world = rotation @ x + translation.
        poses = {"poses": sim.walls.poses(stats["time"])} if sim.walls.moves else {}
        manifest.frame_stats[frame_key(frame)] = {**stats, **poses}
        if frame >= run.write_from:
            rebake.record_frame(manifest, frame, run.sha)
        manifest.removed_particles = sim.state.removed
        manifest.complete = frame == sim.scene.scene.frames[1]
        manifest.wall_s = round(run.wall_before + time.monotonic() - run.started, 3)
    return manifest


def _palette(scene: Scene) -> np.ndarray:
    """(sources + emitters, 3) float32: the colour of each source, then each emitter (the
    numbering of FluidState.source)."""
    items = [*scene.fluid.source, *scene.fluid.emitter]
    return np.array([i.color for i in items], np.float32).reshape(-1, 3)


def _record_frame(
    run: _Run, frame: int, acc: FrameAccumulator, stats: dict
) -> tuple[Manifest | None, FrameAccumulator]:
    """Write the frame, its step lines, its manifest record and the checkpoints; returns the
    manifest (None for a frame of a re-bake's gap) and the next frame's accumulator."""
    sim, cache, scene = run.sim, run.cache, run.sim.scene
    if frame >= run.write_from:
        _write_or_fail(
            lambda f=frame, s=sim.state: cache.write_frame(
                f, **s.frame_arrays(), color=_palette(scene)[s.source]
            ),
            f"frame {frame}",
        )
    if run.wetness is not None:
        wet = run.wetness.update(sim.walls.x, sim.state.x, sim.state.t)
        if frame >= run.write_from:
            _write_or_fail(lambda f=frame: cache.write_wetness(f, wet), f"frame {frame}'s wetness")
    manifest = None
    if frame >= run.record_from:  # a re-bake's gap keeps the records of the frames on disk
        _write_or_fail(lambda a=acc: cache.append_stats(a.lines), "stats.jsonl")
    acc = FrameAccumulator(stuck=acc.stuck)
    if frame >= run.record_from:
        # Manifest before checkpoint: a kill between them only repeats frames on resume.
        manifest = _write_or_fail(
            lambda: _record_in_manifest(run, frame, stats),
            f"frame {frame}'s record in manifest.json",
        )
    # The latest state after every frame (a resume loses at most the frame being baked); every
    # output.checkpoint_every frames it is also kept, for a re-bake from a later frame.
    _write_or_fail(
        lambda f=frame, a=acc: write_checkpoint(cache, sim.state, f + 1, a, run.sha),
        "the checkpoint",
    )
    if (frame - scene.scene.frames[0] + 1) % scene.output.checkpoint_every == 0:
        _write_or_fail(lambda f=frame: cache.keep_checkpoint(f), "a kept checkpoint")
    return manifest, acc
