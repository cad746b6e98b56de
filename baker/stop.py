"""Stop requests a bake honours between steps without POSIX signals, so that it checkpoints and
exits with 130 (resumable) on every platform, Windows included, where a child in the same
console cannot be sent SIGINT alone and PR_SET_PDEATHSIG does not exist:

- the stop-request file (CACHE/.stop-request, baker/cache.py's STOP_REQUEST): whoever started the
  bake creates it (the Blender extension's Cancel); the bake removes it when it honours it, so a
  later `--resume` is not stopped by the same request;
- the death of the process named by CAPILLA_PARENT_PID (the Blender that started the bake crashed
  or was killed): the bake stops instead of running on as an orphan.

SIGINT and SIGTERM still work as before (baker/bake.py). Checked at most every POLL_S seconds:
a stat and a process probe cost microseconds, a step milliseconds.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from baker import oscompat
from baker.cache import STOP_REQUEST

PARENT_ENV = "CAPILLA_PARENT_PID"
POLL_S = 0.05


class _Watch:
    """One bake's view of its stop requests: the request file, the parent and when it looked."""

    def __init__(self, cache: Path):
        self.request = Path(cache) / STOP_REQUEST
        self.parent = _parent_probe(os.environ.get(PARENT_ENV, "").strip())
        self.next_check = 0.0
        self.reason = ""

    def check(self) -> str:
        now = time.monotonic()
        if self.reason or now < self.next_check:
            return self.reason
        self.next_check = now + POLL_S
        if self.request.exists():
            self.reason = "a stop was requested"
            self.request.unlink(missing_ok=True)  # honoured: a resume starts afresh
        elif self.parent is not None and not self.parent():
            self.reason = "the process that started the bake is gone"
        return self.reason


_watches: dict[str, _Watch] = {}


def requested(cache: Path) -> str:
    """Why the bake into `cache` should checkpoint and stop now ("" to go on)."""
    key = str(cache)
    if key not in _watches:
        _watches[key] = _Watch(Path(cache))
    return _watches[key].check()


def _parent_probe(value: str):
    """A function telling whether process `value` still runs, or None when no pid is given."""
    if not value:
        return None
    try:
        pid = int(value)
    except ValueError:
        return None
    if sys.platform == "win32":
        return _windows_probe(pid)
    return lambda: oscompat.pid_alive(pid)


def _windows_probe(pid: int):
    """A handle held from the start keeps the pid from being reused; the process has ended when
    the handle is signalled."""
    import ctypes

    kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
    synchronize, wait_object_0 = 0x00100000, 0
    handle = kernel32.OpenProcess(synchronize, False, pid)
    if not handle:
        return lambda: False  # already gone (or never ours to see): stop

    def alive() -> bool:
        return kernel32.WaitForSingleObject(handle, 0) != wait_object_0

    return alive
