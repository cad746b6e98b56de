"""`capilla` subprocesses: the bake, watched without blocking, and the short commands (free, mesh,
export, scene-schema). No bpy here: the operators and the timer call into this module.

A bake prints one JSON object per line (`--progress json`, plugin/progress.py): `frame` events
with frame / of / sim_time / eta_s, then `done` or `error` (message, status). `BakeJob.poll()`
reads whatever the pipe holds right now and returns at once, so a Blender timer can call it.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

EXIT_DONE = 0
EXIT_BAD_INPUT = 2
EXIT_FAILED = 3
EXIT_INTERRUPTED = 130
_PR_SET_PDEATHSIG = 1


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
    """The `capilla` executable: a path, or a name looked up on PATH."""
    name = name.strip() or "capilla"
    if os.sep in name:
        path = Path(name).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
        raise CapillaNotFound(f"capilla executable {name!r} does not exist or is not executable")
    found = shutil.which(name)
    if found is None:
        raise CapillaNotFound(
            f"{name!r} is not on PATH; install capilla or set its path in the extension's "
            "preferences (Capilla executable)"
        )
    return found


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str

    @property
    def message(self) -> str:
        """The error line capilla printed (`capilla: error: ...`), else the last stderr line."""
        lines = [ln.strip() for ln in self.stderr.splitlines() if ln.strip()]
        for ln in reversed(lines):
            if ln.startswith("capilla: error:"):
                return ln[len("capilla: error:") :].strip()
        return lines[-1] if lines else f"exit status {self.returncode}"


def run(executable: str, *args: str, timeout: float | None = None) -> Result:
    """A short `capilla` command, waited for."""
    proc = subprocess.run(
        [executable, *args],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=timeout,
    )
    return Result(proc.returncode, proc.stdout, proc.stderr)


def check_executable(name: str) -> tuple[str, str, dict]:
    """(path, version, scene schema) of a usable capilla, or CapillaNotFound saying why not. A
    capilla without `scene-schema` is too old for this extension."""
    path = resolve_executable(name)
    probe = run(path, "scene-schema", timeout=60)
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


@dataclass
class BakeJob:
    """One `capilla bake --progress json` subprocess and what its lines said so far."""

    argv: list[str]
    cache: Path
    state: str = "RUNNING"  # RUNNING | DONE | CANCELLED | FAILED
    frame: int | None = None
    of: int | None = None
    frames_done: int = 0
    sim_time: float | None = None
    eta_s: float | None = None
    particles: int | None = None
    message: str = ""
    returncode: int | None = None
    events: list[dict] = field(default_factory=list)
    cancel_requested: bool = False
    _buffer: bytes = b""

    def __post_init__(self) -> None:
        self._stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            self.argv,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent() if sys.platform.startswith("linux") else None,
        )
        os.set_blocking(self.proc.stdout.fileno(), False)

    @property
    def running(self) -> bool:
        return self.state == "RUNNING"

    def _read_available(self) -> bool:
        """Read what the pipe holds now; False at end of file."""
        fd = self.proc.stdout.fileno()
        while True:
            try:
                chunk = os.read(fd, 65536)
            except BlockingIOError:
                return True
            if not chunk:
                return False
            self._buffer += chunk
            *lines, self._buffer = self._buffer.split(b"\n")
            for line in lines:
                self._handle(line)

    def _handle(self, line: bytes) -> None:
        try:
            event = json.loads(line)
        except ValueError:
            return  # not a progress line (a library printing to stdout): not ours to parse
        if not isinstance(event, dict):
            return
        self.events.append(event)
        kind = event.get("event")
        if kind == "frame":
            self.frames_done += 1
            self.frame = event.get("frame", self.frame)
            self.of = event.get("of", self.of)
            self.sim_time = event.get("sim_time", self.sim_time)
            self.eta_s = event.get("eta_s")
            self.particles = event.get("particles", self.particles)
        elif kind == "error":
            self.message = str(event.get("message", ""))

    def poll(self) -> bool:
        """One polling step: read the lines that arrived, notice the exit. Never blocks.
        Returns whether the bake is still running."""
        if not self.running:
            return False
        open_ = self._read_available()
        if self.proc.poll() is None:
            return True
        if open_:
            os.set_blocking(self.proc.stdout.fileno(), True)
            self._read_available()
        self._finish(self.proc.returncode)
        return False

    def _finish(self, code: int) -> None:
        self.returncode = code
        self.proc.stdout.close()
        self._stderr.seek(0)
        stderr = self._stderr.read().decode("utf-8", "replace")
        self._stderr.close()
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
        """SIGINT: the bake checkpoints and exits with 130; the cache stays resumable."""
        if self.running and self.proc.poll() is None:
            self.cancel_requested = True
            self.proc.send_signal(signal.SIGINT)

    def wait(self, interval: float = 0.1, timeout: float | None = None) -> str:
        """Poll until the bake ends (the operators' blocking path); returns the final state."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll():
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"the bake of {self.cache} did not end within {timeout} s")
            time.sleep(interval)
        return self.state

    def interrupt(self, timeout: float = 60.0) -> None:
        """Stop for good (Blender closing, another file loading): SIGINT and wait for the
        checkpoint; a bake that does not stop in `timeout` s is killed, never left behind."""
        self.cancel()
        try:
            self.wait(interval=0.05, timeout=timeout)
        except TimeoutError:
            self.proc.kill()
            self.proc.wait()
            self.poll()

    @property
    def status_text(self) -> str:
        if not self.running:
            return self.message
        if self.frame is None:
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
