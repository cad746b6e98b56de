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
import errno
import json
import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baker import cache as cache_io
from baker import memory, scene_io
from baker.errors import BakeError, CacheInUse, Interrupted, SceneError
from baker.scene import Scene
from baker.solver import FluidState, Simulation, StepStats

STUCK_SOLVER_STEPS = 50  # consecutive steps at max_iterations that count as a failed bake
SANE_SPEED = 1000.0  # m/s; faster than this is a blown-up state, not a splash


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


@dataclass
class BakeRequest:
    scene_path: Path
    cache: Path | None = None
    frames: tuple[int, int] | None = (
        None  # frames to write; simulation starts at the first scene frame
    )
    overrides: list[str] = field(default_factory=list)
    resume: bool = False
    threads: int | None = None
    on_frame: Callback | None = None  # on_frame(frame=, of=, sim_time=, particles=, ...)
    on_step: Callback | None = None  # on_step(frame, StepStats)


def resolve_cache(scene: Scene, scene_path: Path, cache: Path | None) -> Path:
    return Path(cache) if cache is not None else (scene_path.parent / scene.output.cache)


# -- lock ----------------------------------------------------------------------------------------


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class CacheLock:
    """`CACHE/lock` holding the owner's pid; a lock whose owner is dead is taken over."""

    def __init__(self, cache: Path, warn: Callable[[str], None]):
        self.path = cache / "lock"
        self.warn = warn

    def __enter__(self) -> CacheLock:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and pid_alive(pid):
                    raise CacheInUse(
                        f"{self.path.parent}: the cache is being baked by process {pid}; wait for "
                        "it to finish or stop it first"
                    ) from None
                self.warn(f"taking over the lock of {self.path.parent} left by dead process {pid}")
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise CacheInUse(f"{self.path}: could not take the lock")

    def __exit__(self, *exc: object) -> None:
        self.path.unlink(missing_ok=True)


# -- checkpoints ---------------------------------------------------------------------------------


def checkpoint_path(cache: Path) -> Path:
    return cache / "checkpoint" / "state.npz"


def write_checkpoint(
    cache: Path, state: FluidState, next_frame: int, acc: FrameAccumulator, sha: str
) -> None:
    meta = {
        "next_frame": next_frame,
        "t": state.t,
        "steps": state.steps,
        "removed": state.removed,
        "scene_sha256": sha,
        "frame_accumulator": acc.to_meta(),
    }
    cache_io.write_npz_atomic(
        checkpoint_path(cache), meta=np.array(json.dumps(meta)), **state.arrays()
    )


def read_checkpoint(cache: Path) -> tuple[FluidState, int, FrameAccumulator, str]:
    path = checkpoint_path(cache)
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in ("x", "v", "p", "a_p", "ids")}
    except FileNotFoundError:
        raise cache_io.CacheError(f"{cache}: no checkpoint to resume from") from None
    except (OSError, ValueError, KeyError) as e:
        raise cache_io.CacheError(f"{path}: unreadable checkpoint: {e}") from None
    state = FluidState(**arrays, t=meta["t"], steps=meta["steps"], removed=meta["removed"])
    return (
        state,
        meta["next_frame"],
        FrameAccumulator.from_meta(meta["frame_accumulator"]),
        meta["scene_sha256"],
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
        raise BakeError(
            f"the bake became unstable at frame {frame} (t = {sim.state.t:.6g} s): {cause}. "
            "Frames before it are intact. Try a smaller time_step.dt_max, lower surface tension or "
            "adhesion coefficients, or finer particles (smaller fluid.particle_radius)."
        )


def _write_or_fail(write: Callable[[], None], what: str) -> None:
    try:
        write()
    except OSError as e:
        if e.errno == errno.ENOSPC:
            raise BakeError(
                f"the disk is full: could not write {what}. Every frame before it is intact; free "
                "space and run the bake again with --resume."
            ) from None
        raise


def new_manifest(scene: Scene, sha: str) -> dict:
    return {
        "format": cache_io.FORMAT,
        "version": cache_io.VERSION,
        "scene_name": scene.scene.name,
        "scene": scene.model_dump(mode="json"),
        "scene_sha256": sha,
        "fps": scene.scene.fps,
        "frames": list(scene.scene.frames),
        "particle_radius": scene.fluid.particle_radius,
        "rest_density": scene.fluid.rest_density,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "complete": False,
        "removed_particles": 0,
        "wall_s": 0.0,
        "frame_stats": {},
    }


def _absolute_paths(scene: Scene, scene_dir: Path) -> Scene:
    """The same scene with mesh paths absolute, so the cache's copy is valid where it lies."""
    doc = scene.model_dump(mode="json")
    for item in doc["fluid"]["source"] + doc["boundary"]:
        if item.get("path"):
            item["path"] = str((scene_dir / item["path"]).resolve())
    return scene_io.validate(doc)


def bake(req: BakeRequest, warn: Callable[[str], None] = print) -> dict:
    """Run (or resume) a bake; returns the final manifest. Raises SceneError, CacheError,
    CacheInUse, BakeError or Interrupted."""
    scene_path = Path(req.scene_path)
    scene, _ = scene_io.load(scene_path, req.overrides)
    scene = _absolute_paths(scene, scene_path.parent)
    first, last = scene.scene.frames
    write_from, write_to = req.frames or (first, last)
    if write_from < first or write_to > last:
        raise SceneError(
            scene_path,
            "scene.frames",
            f"--frames {write_from}:{write_to} lies outside the scene's frames {first}:{last}",
        )
    memory.check_fits(scene, scene_path)
    cache = resolve_cache(scene, scene_path, req.cache)
    sha = scene_io.scene_sha256(scene)
    manifest_file = cache / "manifest.json"
    if manifest_file.exists() and not req.resume:
        raise SceneError(
            scene_path,
            None,
            f"the cache {cache} already exists: pass --resume to continue it, or run "
            f"`capilla free {cache} --all` to start over",
        )
    created = not cache.exists()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        probe = cache / f".write-test{cache_io.TMP_MARK}{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise SceneError(
            scene_path, "output.cache", f"cannot write the cache folder {cache}: {e.strerror}"
        ) from None
    if req.threads:
        import numba

        numba.set_num_threads(max(1, min(req.threads, numba.config.NUMBA_NUM_THREADS)))

    with _removed_if_refused(cache, created), CacheLock(cache, warn):
        cache_io.remove_temporaries(cache)
        resumable = checkpoint_path(cache).exists()
        if req.resume and manifest_file.exists() and not resumable:
            warn(f"{cache}: no checkpoint left (freed?); baking again from frame {first}")
        state = None
        if req.resume and manifest_file.exists() and resumable:
            manifest = cache_io.read_manifest(cache)
            if manifest.get("scene_sha256") != sha:
                raise SceneError(scene_path, None, _scene_change_message(manifest, scene))
            if manifest.get("complete") and req.frames is None:
                warn(f"{cache}: the bake is already complete ({first}:{last}); nothing to do")
                return manifest
            state, next_frame, acc, _ = read_checkpoint(cache)
        try:
            sim = Simulation(scene, scene_path.parent, state)
        except SceneError as e:  # geometry errors know the key, not the file
            raise SceneError(scene_path, e.key, e.problem) from None
        if state is not None:
            manifest["frame_stats"] = {
                k: v for k, v in manifest["frame_stats"].items() if int(k) < next_frame
            }
            _truncate_stats(cache, next_frame)
        else:
            manifest = new_manifest(scene, sha)
            cache_io.write_text_atomic(cache / "scene.toml", scene_io.resolved_toml(scene))
            _write_boundary(cache, sim)
            (cache / "stats.jsonl").unlink(missing_ok=True)
            next_frame, acc = first, FrameAccumulator()
        return _run_frames(sim, req, cache, manifest, next_frame, write_from, write_to, acc, sha)


@contextlib.contextmanager
def _removed_if_refused(cache: Path, created: bool):
    """A scene refused (SceneError) before any file was written leaves no cache folder behind."""
    try:
        yield
    except SceneError:
        if created:
            with contextlib.suppress(OSError):
                cache.rmdir()  # only if empty: never a file that was baked
        raise


def _scene_change_message(manifest: dict, scene: Scene) -> str:
    old, new = manifest.get("scene", {}), scene.model_dump(mode="json")
    changed = []

    def walk(a: object, b: object, path: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        elif (
            isinstance(a, list)
            and isinstance(b, list)
            and len(a) == len(b)
            and any(isinstance(x, dict) for x in a)
        ):
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                walk(x, y, f"{path}[{i}]")
        elif a != b:
            changed.append(f"{path}: {json.dumps(a)} -> {json.dumps(b)}")

    walk(old, new, "")
    what = "; ".join(changed[:5]) or "the resolved scene differs"
    return (
        f"the scene changed since this cache was baked ({what}); resuming would mix two "
        "simulations. Bake into a new cache, or run `capilla free CACHE --all` first"
    )


def _write_boundary(cache: Path, sim: Simulation) -> None:
    b = sim.boundary
    cache_io.write_npz_atomic(
        cache / "boundary.npz",
        position=b.position.astype(np.float32),
        volume=b.volume.astype(np.float32),
        object=b.object_index.astype(np.int32),
    )


def _truncate_stats(cache: Path, next_frame: int) -> None:
    path = cache / "stats.jsonl"
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["frame"] < next_frame:
                keep.append(line)
        except (ValueError, KeyError):
            continue  # a line torn by a kill
    cache_io.write_text_atomic(path, "".join(k + "\n" for k in keep))


def _run_frames(
    sim: Simulation,
    req: BakeRequest,
    cache: Path,
    manifest: dict,
    next_frame: int,
    write_from: int,
    write_to: int,
    acc: FrameAccumulator,
    sha: str,
) -> dict:
    scene = sim.scene
    stop: dict = {}
    handler = _stop_handler(stop)
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    wall_before = manifest.get("wall_s", 0.0)
    try:
        frame = next_frame
        while frame <= write_to:
            target = scene.frame_time(frame)
            frame_started = time.monotonic()
            while sim.state.t < target:
                if stop:
                    write_checkpoint(cache, sim.state, frame, acc, sha)
                    raise Interrupted(
                        f"interrupted at frame {frame} (t = {sim.state.t:.6g} s); "
                        "checkpoint written, resume with --resume"
                    )
                st = sim.step(target)
                acc.add(frame, st, scene.solver.max_iterations)
                _check_state(sim, st, acc, frame)
                if req.on_step:
                    req.on_step(frame, st)
            stats = {
                "time": target,
                "particles": int(len(sim.state.x)),
                **acc.summary(),
                "removed_total": sim.state.removed,
                "wall_s": round(time.monotonic() - frame_started, 4),
            }
            if frame >= write_from:
                _write_or_fail(lambda f=frame: _write_frame(cache, f, sim.state), f"frame {frame}")
            _write_or_fail(lambda a=acc: _append_stats(cache, a.lines), "stats.jsonl")
            manifest["frame_stats"][f"{frame:04d}"] = stats
            manifest["removed_particles"] = sim.state.removed
            manifest["complete"] = frame == scene.scene.frames[1]
            manifest["wall_s"] = round(wall_before + time.monotonic() - started, 3)
            acc = FrameAccumulator(stuck=acc.stuck)
            # Manifest before checkpoint: a kill between them only repeats frames on resume.
            _write_or_fail(lambda: cache_io.write_manifest(cache, manifest), "manifest.json")
            if (
                frame == write_to
                or (frame - scene.scene.frames[0]) % scene.output.checkpoint_every == 0
            ):
                _write_or_fail(
                    lambda f=frame, a=acc: write_checkpoint(cache, sim.state, f + 1, a, sha),
                    "the checkpoint",
                )
            if req.on_frame:
                req.on_frame(frame=frame, sim_time=target, **stats)
            frame += 1
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return manifest


def _write_frame(cache: Path, frame: int, state: FluidState) -> None:
    cache_io.write_npz_atomic(
        cache_io.particles_path(cache, frame),
        position=state.x.astype(np.float32),
        velocity=state.v.astype(np.float32),
        id=state.ids.astype(np.uint32),
    )


def _append_stats(cache: Path, lines: list[dict]) -> None:
    if not lines:
        return
    with open(cache / "stats.jsonl", "a", encoding="utf-8") as f:
        f.write("".join(json.dumps(line) + "\n" for line in lines))
        f.flush()
