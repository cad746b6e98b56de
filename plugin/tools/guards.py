"""What the cache commands (mesh, export, free, plot, preview, farm wedge) check around their
writes, so that a user sees a message instead of a traceback and nothing outside a cache is
touched:

- `os_errors`: an OSError (a read-only folder, a name over 255 bytes, a file where a folder is
  wanted) becomes a CacheError naming the path (exit 2); a full disk becomes DiskFull (exit 3).
- `holding_lock`: the bake's lock, CACHE/lock (baker/cache.py's BakeLock, the pid file a bake
  holds), which free takes beside the writers' lock (Cache.freeing) before it removes anything.
- `stale_temporaries`: writers' temporaries (NAME.tmp-PID, and NAME.tmp-PID.EXT for USD, which
  picks a layer's format by its extension) whose writer is dead, the ones a killed command left.
- pictures: a preview or plot written into a cache is recorded in its manifest ("pictures"), so
  that `free` removes it with the frames it shows; `inside_cache` says where a path lands.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from baker.cache import (
    FRAME_FOLDERS,
    PLOT,
    PREVIEW,
    Cache,
    frame_of,
    live_writer,
    temporary_owner,
)
from baker.errors import CacheError, CacheInUse, DiskFull

PICTURES = "pictures"  # manifest key: pictures commands wrote into the cache (relative paths)
_CMDLINE_LIMIT = 4096  # bytes of /proc/PID/cmdline read to name what a lock holder runs
_DOING = {"bake": "baked", "mesh": "meshed", "export": "exported", "free": "freed"}
_HINTS = {
    errno.EACCES: " (capilla may not write there: see the folder's owner and permissions)",
    errno.EPERM: " (capilla may not write there: see the folder's owner and permissions)",
    errno.EROFS: " (capilla cannot write there: copy the cache to a writable place)",
    errno.ENAMETOOLONG: " (a file or folder name may have at most 255 bytes)",
    errno.EISDIR: " (a folder where a file is wanted)",
    errno.ENOTDIR: " (a file where a folder is wanted)",
    errno.EEXIST: " (something is in the way)",
}


# ---------------------------------------------------------------------------------------------
# OSError as a message


def as_user_error(e: OSError, what: str) -> Exception:
    """The error a user reads for an OSError met while doing `what`: DiskFull for a full disk,
    else a CacheError naming the path (or `what` when the OS named none) and the reason."""
    where = what if e.filename is None else _final_name(os.fsdecode(e.filename))
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        return DiskFull(f"the disk is full: could not write {where}")
    if e.filename2 is not None:
        where = f"{where} -> {_final_name(os.fsdecode(e.filename2))}"
    reason = e.strerror or str(e) or type(e).__name__
    return CacheError(f"{where}: {reason}{_HINTS.get(e.errno, '')}")


def _final_name(path: str) -> str:
    """A writer's temporary named by the file it becomes, which is what the user asked for."""
    owner = temporary_owner(os.path.basename(path))
    return path if owner is None else os.path.join(os.path.dirname(path), owner[0])


@contextlib.contextmanager
def os_errors(what: str) -> Iterator[None]:
    """Turn an OSError raised in the body into as_user_error's message; a closed stdout
    (BrokenPipeError) is plugin/cli/__init__.py's to answer, the same for every command."""
    try:
        yield
    except BrokenPipeError:
        raise
    except OSError as e:
        raise as_user_error(e, what) from None


# ---------------------------------------------------------------------------------------------
# The lock


def _doing(pid: int) -> str:
    """What the process `pid` in CACHE/lock does to the cache: what its command line names, else
    a bake's, whose lock it is (a farm wrapper or the Blender runner may have started it)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            args = f.read(_CMDLINE_LIMIT).split(b"\0")
    except OSError:  # not Linux, or the process just ended
        return _DOING["bake"]
    for arg in args:
        verb = _DOING.get(arg.decode("utf-8", "replace"))
        if verb is not None:
            return verb
    return _DOING["bake"]


def _warn(text: str) -> None:
    print(f"capilla: warning: {text}", file=sys.stderr)


@contextlib.contextmanager
def holding_lock(cache: Cache, action: str) -> Iterator[None]:
    """Hold CACHE/lock for the body, the lock a bake holds (a lock left by a dead process is
    taken over with a warning). Held by another live process: CacheInUse naming it and what it
    runs, before anything is written. A process that holds it already (a pipeline script that
    calls one command from another) goes on holding it."""
    if cache.lock_pid() == os.getpid():
        yield
        return
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(cache.bake_lock(_warn))
        except CacheInUse:
            pid = cache.baking_pid()
            raise CacheInUse(
                f"{cache.root}: the cache is being {_doing(pid) if pid else 'used'} by process "
                f"{pid}; wait for it to finish or stop it before {action}"
            ) from None
        except OSError as e:
            raise as_user_error(e, str(cache.root)) from None
        yield


# ---------------------------------------------------------------------------------------------
# Temporaries


def stale_temporaries(folder: Path, belongs: Callable[[str], bool]) -> list[Path]:
    """Temporaries in `folder` itself (not below it) whose final name `belongs` says is one of
    the caller's and whose writer is dead (this process's own count as dead: none of its writes
    is in flight when it looks). Regular files and links only; a link is removed, never what it
    points to."""
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return []
    out = []
    for entry in entries:
        owner = temporary_owner(entry.name)
        if owner is None or not belongs(owner[0]) or live_writer(entry.name) is not None:
            continue
        if entry.is_symlink() or entry.is_file(follow_symlinks=False):
            out.append(Path(entry.path))
    return sorted(out)


# ---------------------------------------------------------------------------------------------
# Pictures written into a cache


def inside_cache(cache: Cache, path: str | Path) -> str | None:
    """Where `path` lands relative to the cache folder (after following links to its folder),
    or None when it lands outside it."""
    root = cache.root.resolve()
    real = Path(path).parent.resolve() / Path(path).name
    try:
        return real.relative_to(root).as_posix()
    except ValueError:
        return None


def _format_owned(rel: str) -> bool:
    """The pictures the cache format names itself (preview/fluid_####.png, stats.png)."""
    parts = rel.split("/")
    if parts == [PLOT]:
        return True
    return len(parts) == 2 and parts[0] == PREVIEW and frame_of(parts[1], FRAME_FOLDERS[PREVIEW])


def record_pictures(cache: Cache, paths: list[Path]) -> None:
    """Record the pictures of `paths` that land inside the cache in its manifest, before they
    are written: a picture recorded and never written costs nothing, one written and never
    recorded would stay behind as a file capilla did not write."""
    rels = sorted({r for p in paths if (r := inside_cache(cache, p)) and not _format_owned(r)})
    if not rels:
        return
    with cache.update_manifest() as m:
        known = m.extra.get(PICTURES)
        known = [r for r in known if isinstance(r, str)] if isinstance(known, list) else []
        m.extra[PICTURES] = sorted(set(known) | set(rels))


def recorded_pictures(cache: Cache, extra: dict) -> tuple[list[Path], list[str]]:
    """(the recorded pictures present on disk, notes on the recorded ones refused): a record
    that leaves the folder ("..", an absolute path) or passes through a link, or names something
    other than a file, is refused, so free never deletes outside the cache."""
    names = extra.get(PICTURES)
    out: list[Path] = []
    notes: list[str] = []
    for rel in names if isinstance(names, list) else []:
        parts = rel.split("/") if isinstance(rel, str) else []
        if not parts or any(p in ("", ".", "..") for p in parts):
            notes.append(f"{rel!r} (a recorded picture outside the cache: kept)")
            continue
        path = cache.root.joinpath(*parts)
        steps = [cache.root.joinpath(*parts[: i + 1]) for i in range(len(parts))]
        if any(s.is_symlink() for s in steps):
            notes.append(f"{rel} (a link on the way: kept)")
        elif path.is_file():
            out.append(path)
    return out, notes


__all__ = [
    "PICTURES",
    "as_user_error",
    "holding_lock",
    "inside_cache",
    "live_writer",
    "os_errors",
    "record_pictures",
    "recorded_pictures",
    "stale_temporaries",
    "temporary_owner",
]
