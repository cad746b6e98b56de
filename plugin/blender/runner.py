"""`capilla` subprocesses: the bake, watched without blocking, and the short commands (free, mesh,
export, scene-schema). No bpy here (portable.py has what needs it): the operators and the timer
call into this module.

Which capilla: the `capilla_executable` preference when set (farms, custom installs), else
BLENDER_PYTHON: `python -m plugin.cli` on Blender's own Python with the packages and wheels this
extension carries (portable.py). Either way the same code below runs it, on every platform:

- A bake prints one JSON object per line (`--progress json`, plugin/progress.py): `compile` events
  while Numba compiles, `start` after its first step, `frame` events with frame / of / sim_time /
  eta_s, then `done` or `error` (message, status). A reader thread moves the lines into a queue,
  each with the time it arrived; `BakeJob.poll()` takes what arrived and returns at once, so a
  Blender timer can call it.
- Cancel creates the cache's stop-request file, which the bake polls between steps
  (baker/stop.py): it checkpoints and exits with 130, resumable. No signal is needed; on POSIX a
  bake that has not stopped after CANCEL_GRACE_S (a capilla too old to know the file) is sent
  SIGINT as before.
- The bake watches Blender's pid (CAPILLA_PARENT_PID) and stops when Blender is gone; on Linux
  the kernel's parent-death signal does it at once as well.
"""

from __future__ import annotations

import ctypes
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import layout

EXIT_DONE = 0
EXIT_BAD_INPUT = 2
EXIT_FAILED = 3
EXIT_INTERRUPTED = 130
_PR_SET_PDEATHSIG = 1
BLENDER_PYTHON = "<Blender's Python>"  # the executable when no capilla_executable is set
PARENT_ENV = "CAPILLA_PARENT_PID"  # baker/stop.py: the bake stops when this process is gone
COMPILE_LINE_S = 5.0  # a first bake's console gets a compile progress line this often at most
CANCEL_GRACE_S = 10.0  # after this long a bake that ignored the stop request gets SIGINT (POSIX)
# Windows: no console window for the bake, and Ctrl+C in Blender's console is not the bake's.
_WINDOWS_FLAGS = 0x08000000 | 0x00000200  # CREATE_NO_WINDOW | CREATE_NEW_PROCESS_GROUP


class CapillaNotFound(RuntimeError):
    pass


def _die_with_parent():
    """A function for the child to run before exec (Linux): if Blender dies without stopping the
    bake (a crash, a kill), the kernel sends the bake SIGINT, so it checkpoints and exits instead
    of running on as an orphan. libc is looked up here, in the parent: the child between fork and
    exec should do as little as it can."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    parent = os.getpid()

    def in_child() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGINT)
        if os.getppid() != parent:  # Blender died before the request took effect
            os._exit(EXIT_INTERRUPTED)

    return in_child


def resolve_executable(name: str) -> str:
    """The `capilla` executable: a path, or a name looked up on PATH; BLENDER_PYTHON when `name`
    is empty (or BLENDER_PYTHON itself)."""
    name = name.strip()
    if not name or name == BLENDER_PYTHON:
        _portable()  # NotPortable when this build carries no capilla packages
        return BLENDER_PYTHON
    if os.sep in name or (os.altsep and os.altsep in name):
        path = Path(name).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
        raise CapillaNotFound(f"capilla executable {name!r} does not exist or is not executable")
    found = shutil.which(name)
    if found is None:
        raise CapillaNotFound(
            f"{name!r} is not on PATH; install capilla or set its path in the extension's "
            "preferences (Capilla executable), or leave that empty to bake on Blender's Python"
        )
    return found


def _portable():
    from . import portable

    try:
        return portable.child(__package__)
    except portable.NotPortable as e:
        raise CapillaNotFound(str(e)) from None


def command(executable: str) -> tuple[list[str], dict[str, str] | None]:
    """argv prefix and environment that run `executable` (a path, or BLENDER_PYTHON)."""
    if executable != BLENDER_PYTHON:
        return [executable], None
    child = _portable()
    return list(child.argv), {**os.environ, **child.env}


def _popen_options() -> dict:
    if sys.platform == "win32":
        return {"creationflags": _WINDOWS_FLAGS}
    if sys.platform.startswith("linux"):
        return {"preexec_fn": _die_with_parent()}
    return {}


def _noise(line: str) -> bool:
    """nanobind's leak report, which Blender's `openvdb` prints when a Python exits
    (meshing/openvdb_binding.py's is_noise: this module cannot import capilla)."""
    s = line.strip()
    return s.startswith("nanobind:") or s.startswith("- leaked ") or s == "- ... skipped remainder"


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str

    @property
    def message(self) -> str:
        """The error line capilla printed (`capilla: error: ...`), else the last stderr line."""
        lines = [ln.strip() for ln in self.stderr.splitlines() if ln.strip() and not _noise(ln)]
        for ln in reversed(lines):
            if ln.startswith("capilla: error:"):
                return ln[len("capilla: error:") :].strip()
        return lines[-1] if lines else f"exit status {self.returncode}"


def run(executable: str, *args: str, timeout: float | None = None) -> Result:
    """A short `capilla` command, waited for."""
    prefix, env = command(executable)
    if executable == BLENDER_PYTHON and args[:1] == ("mesh",):
        _wait_for_warmups()
    proc = subprocess.run(
        [*prefix, *args],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=timeout,
        env=env,
        **({"creationflags": _WINDOWS_FLAGS} if sys.platform == "win32" else {}),
    )
    return Result(proc.returncode, proc.stdout, proc.stderr)


def check_executable(name: str) -> tuple[str, str, dict]:
    """(path, version, scene schema) of a usable capilla, or CapillaNotFound saying why not. A
    capilla without `scene-schema` is too old for this extension."""
    path = resolve_executable(name)
    if path == BLENDER_PYTHON:
        # The capilla this extension carries was built with it: its scene model is the
        # extension's own (scene_schema.json came from it). Asking it would start a Python that
        # imports pydantic and the scene model: 1-3 s of a session's first Bake on 2 shared
        # cores (bench/portable_start.py); a capilla that does not start fails its bake instead,
        # with its own message.
        from . import portable, schema

        return path, f"capilla {portable.version()} (on Blender's Python)", schema.load()
    probe = run(path, "scene-schema", timeout=300)
    if probe.returncode != 0:
        raise CapillaNotFound(
            f"{path} is too old for this extension (it has no `capilla scene-schema`): "
            "update capilla"
        )
    try:
        table = json.loads(probe.stdout)
    except ValueError:
        raise CapillaNotFound(f"{path}: `capilla scene-schema` did not print JSON") from None
    version = run(path, "--version", timeout=60)
    return path, (version.stdout.strip() if version.returncode == 0 else ""), table


def _start_meshing_warmup(prefix: list[str], env: dict) -> subprocess.Popen | None:
    """The first bake of an install compiles the solver's kernels; beside it, the meshing
    kernels compile in a second process (`python -m baker.warmup --meshing`, one core), so the
    first Load does not freeze Blender for the compiler after the bake already did; then it
    writes hash-checked bytecode (`--bytecode`), which Blender's next extraction of the wheels
    does not make stale."""
    argv = [prefix[0], "-m", "baker.warmup", "--meshing", "--bytecode"]
    try:
        proc = subprocess.Popen(
            argv,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            env={**env, "NUMBA_NUM_THREADS": "1"},
            **_popen_options(),
        )
    except OSError:
        return None  # the Load compiles them instead
    _warmups.append(proc)
    return proc


_warmups: list[subprocess.Popen] = []


def _wait_for_warmups() -> None:
    """A `capilla mesh` waits for a meshing warm-up still compiling, instead of compiling the
    same kernels beside it on the same cores."""
    while _warmups:
        _warmups.pop().wait()


@dataclass
class BakeJob:
    """One `capilla bake --progress json` subprocess and what its lines said so far. `argv[0]`
    is the executable as resolve_executable gave it (a path, or BLENDER_PYTHON)."""

    argv: list[str]
    cache: Path
    state: str = "RUNNING"  # RUNNING | DONE | CANCELLED | FAILED
    frame: int | None = None
    of: int | None = None
    frames_done: int = 0
    sim_time: float | None = None
    eta_s: float | None = None
    particles: int | None = None
    compiled: int = 0  # Numba kernels compiled so far (`compile` events)
    first_run: bool = False  # Blender's Python with an empty Numba cache: it compiles, once
    message: str = ""
    returncode: int | None = None
    events: list[dict] = field(default_factory=list)
    # The console's lines, in order: compile progress on a first run, then one per frame.
    frame_lines: list[str] = field(default_factory=list)
    # Seconds from the request (this object made) to the `start` event (the first step done)
    # and to the first frame, as the reader thread saw the lines arrive: a bake's start.
    start_s: float | None = None
    first_frame_s: float | None = None
    cancel_requested: bool = False
    signalled: bool = False  # the stop request went unanswered and SIGINT was sent
    _cancelled_at: float | None = None

    def __post_init__(self) -> None:
        self._requested = time.monotonic()
        self._compile_shown = (0, 0.0)  # kernels and time of the last compile line printed
        self._compiling = False  # the last event was a compile
        prefix, env = command(self.argv[0])
        env = dict(os.environ if env is None else env)
        env[PARENT_ENV] = str(os.getpid())
        self._warmup = None
        if self.argv[0] == BLENDER_PYTHON:
            self.first_run = _portable().first_run
            if self.first_run:
                self._warmup = _start_meshing_warmup(prefix, env)
        self._clear_stop_request()
        self._stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [*prefix, *self.argv[1:]],
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            stdin=subprocess.DEVNULL,
            env=env,
            **_popen_options(),
        )
        self._lines: queue.SimpleQueue = queue.SimpleQueue()
        self._reader = threading.Thread(
            target=self._read, name=f"capilla bake {self.cache.name}", daemon=True
        )
        self._reader.start()

    @property
    def running(self) -> bool:
        return self.state == "RUNNING"

    @property
    def stop_request(self) -> Path:
        return self.cache / layout.name("stop_request")

    def _clear_stop_request(self) -> None:
        """A request left by an earlier cancel must not stop this bake (the bake removes the
        ones it honours; one it never saw, because it ended first, stays)."""
        try:
            self.stop_request.unlink(missing_ok=True)
        except OSError:
            pass

    def _read(self) -> None:
        """The reader thread: blocking reads of whole lines, into the queue with the time each
        arrived (a poll may come later); None at the end."""
        try:
            for line in self.proc.stdout:
                self._lines.put((time.monotonic(), line))
        finally:
            self._lines.put(None)

    def _drain(self) -> bool:
        """Handle the lines that arrived; False once the reader reached the end of the pipe."""
        while True:
            try:
                got = self._lines.get_nowait()
            except queue.Empty:
                return True
            if got is None:
                return False
            self._handle(*got)

    def _handle(self, at: float, line: bytes) -> None:
        try:
            event = json.loads(line)
        except ValueError:
            return  # not a progress line (a library printing to stdout): not ours to parse
        if not isinstance(event, dict):
            return
        self.events.append(event)
        kind = event.get("event")
        self._compiling = kind == "compile"  # the step's kernels compile after frame 1 is out
        if kind == "start" and self.start_s is None:
            self.start_s = at - self._requested
        elif kind == "frame":
            if self.first_frame_s is None:
                self.first_frame_s = at - self._requested
            self.frames_done += 1
            self.frame = event.get("frame", self.frame)
            self.of = event.get("of", self.of)
            self.sim_time = event.get("sim_time", self.sim_time)
            self.eta_s = event.get("eta_s")
            self.particles = event.get("particles", self.particles)
            line = self.status_text
            if self.particles is not None:
                line += f", {self.particles} particles"
            self.frame_lines.append(line)
        elif kind == "compile":
            self.compiled = int(event.get("compiled", self.compiled + 1))
            self._compile_line(at)
        elif kind == "error":
            self.message = str(event.get("message", ""))

    def _compile_line(self, at: float) -> None:
        """A console line for the compile's progress: at the first kernel, then at most one every
        COMPILE_LINE_S, so a headless first bake does not sit silent for its half minute of
        compiling, nor print a line per kernel."""
        shown, when = self._compile_shown
        if shown == 0 or at - when >= COMPILE_LINE_S:
            self._compile_shown = (self.compiled, at)
            self.frame_lines.append(self.compile_text)

    def poll(self) -> bool:
        """One polling step: handle the lines that arrived, notice the exit. Never blocks.
        Returns whether the bake is still running."""
        if not self.running:
            return False
        open_ = self._drain()
        if self.proc.poll() is None:
            self._escalate()
            return True
        if open_:  # exited: the reader reaches the end of the pipe at once
            self._reader.join(timeout=10)
            self._drain()
        self._finish(self.proc.returncode)
        return False

    def _escalate(self) -> None:
        """POSIX: SIGINT for a bake that let the stop request go unanswered for CANCEL_GRACE_S
        (a capilla without baker/stop.py, or one still compiling); it checkpoints the same way."""
        if (
            self._cancelled_at is not None
            and not self.signalled
            and sys.platform != "win32"
            and time.monotonic() - self._cancelled_at > CANCEL_GRACE_S
        ):
            self.signalled = True
            self.proc.send_signal(signal.SIGINT)

    def _finish(self, code: int) -> None:
        self.returncode = code
        self.proc.stdout.close()
        self._stderr.seek(0)
        stderr = self._stderr.read().decode("utf-8", "replace")
        self._stderr.close()
        if self.cancel_requested:
            self._clear_stop_request()  # unanswered when the bake ended first
        if code == EXIT_DONE:
            self.state = "DONE"
            self.message = f"baked {self.frames_done} frames into {self.cache}"
        elif code == EXIT_INTERRUPTED or (code == -signal.SIGINT and self.cancel_requested):
            self.state = "CANCELLED"
            where = f" after frame {self.frame}" if self.frame is not None else ""
            self.message = f"bake interrupted{where}; Resume continues from the checkpoint"
        else:
            self.state = "FAILED"
            if not self.message:
                self.message = Result(code, "", stderr).message
            if code not in (EXIT_BAD_INPUT, EXIT_FAILED):
                self.message = f"capilla exited with status {code}: {self.message}"

    def cancel(self) -> None:
        """Ask the bake to stop (its stop-request file): it checkpoints between two steps and
        exits with 130; the cache stays resumable."""
        if self.running and self.proc.poll() is None and not self.cancel_requested:
            self.cancel_requested = True
            self._cancelled_at = time.monotonic()
            try:
                fd = os.open(self.stop_request, os.O_WRONLY | os.O_CREAT, 0o644)
                os.close(fd)
            except OSError:  # the cache folder is gone or read-only: the signal must do
                self._cancelled_at -= CANCEL_GRACE_S

    def wait(self, interval: float = 0.1, timeout: float | None = None) -> str:
        """Poll until the bake ends (the operators' blocking path); returns the final state."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll():
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"the bake of {self.cache} did not end within {timeout} s")
            time.sleep(interval)
        return self.state

    def interrupt(self, timeout: float = 60.0) -> None:
        """Stop for good (Blender closing, another file loading): the stop request, and wait for
        the checkpoint; a bake that does not stop in `timeout` s is killed, never left behind."""
        if self._warmup is not None and self._warmup.poll() is None:
            self._warmup.kill()  # it only compiles: nothing to save
            self._warmup.wait()
        self.cancel()
        try:
            self.wait(interval=0.05, timeout=timeout)
        except TimeoutError:
            self.proc.kill()
            self.proc.wait()
            self.poll()

    @property
    def compile_text(self) -> str:
        done = f": {self.compiled} kernels so far" if self.compiled else ""
        after = f", frame {self.frame} written" if self.frame is not None else ""
        return f"capilla: compiling, once (the first bake after installing){done}{after}..."

    @property
    def status_text(self) -> str:
        if not self.running:
            return self.message
        if self._compiling:
            return self.compile_text
        if self.frame is None:
            if self.compiled or self.first_run:
                return self.compile_text
            if self.start_s is not None:
                return "capilla: baking the first frame..."
            return "capilla: starting the bake..."
        text = f"capilla: frame {self.frame}"
        if self.of:
            text += f" ({self.frames_done}/{self.of})"
        if self.sim_time is not None:
            text += f", t = {self.sim_time:.3f} s"
        if self.eta_s is not None:
            text += f", ETA {self.eta_s:.0f} s"
        return text


class Jobs:
    """The bakes this Blender session started, one per cache folder."""

    def __init__(self) -> None:
        self._jobs: dict[str, BakeJob] = {}

    @staticmethod
    def key(cache: Path) -> str:
        return str(Path(cache).resolve())

    def get(self, cache: Path) -> BakeJob | None:
        return self._jobs.get(self.key(cache))

    def start(self, argv: list[str], cache: Path) -> BakeJob:
        current = self.get(cache)
        if current is not None and current.running:
            raise RuntimeError(f"{cache} is already being baked")
        job = BakeJob(argv, Path(cache))
        self._jobs[self.key(cache)] = job
        return job

    def running(self) -> list[BakeJob]:
        return [j for j in self._jobs.values() if j.running]

    def poll_all(self) -> list[BakeJob]:
        """Poll every running bake; returns those that ended in this step."""
        ended = []
        for job in self.running():
            if not job.poll():
                ended.append(job)
        return ended

    def interrupt_all(self) -> None:
        for job in self.running():
            job.interrupt()
