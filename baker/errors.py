"""The errors a user sees as a message and an exit status, never as a traceback. They live here,
apart from the modules that raise them, so that the CLI can map them without importing numba,
trimesh or pydantic (`capilla --help`, `info` and `free` answer at once)."""

from __future__ import annotations

from pathlib import Path


class SceneError(Exception):
    """A mistake in a scene: what the user must fix. Exit status 2."""

    def __init__(self, file: str | Path | None, key: str | None, problem: str):
        self.file = str(file) if file is not None else "<scene>"
        self.key = key
        self.problem = problem
        where = f"{self.file}: {key}: " if key else f"{self.file}: "
        super().__init__(where + problem)


class CacheError(Exception):
    """A folder that is not a readable capilla cache, a damaged file or a missing frame (exit 2)."""


class CacheInUse(Exception):
    """Another live process holds the cache's lock (exit 2)."""


class BakeError(Exception):
    """The simulation failed (instability): exit status 3."""


class DiskFull(BakeError):
    """A write failed for lack of space (ENOSPC or quota): exit status 3, nothing written lost."""


class Interrupted(Exception):
    """SIGINT / SIGTERM: a checkpoint was written; the cache resumes (exit 130)."""
