"""The cache folder of DESIGN.md: paths, atomic writes and readers shared by every part.

Every file is written to a temporary name in its own folder and renamed into place, so a killed
bake never leaves a truncated frame; readers ignore the temporary names (`*.tmp-*`).
"""

from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path

import numpy as np

from baker.errors import CacheError

FORMAT = "capilla-cache"
VERSION = 1
TMP_MARK = ".tmp-"
_FRAME_RE = re.compile(r"^fluid_(\d{4,})\.npz$")


def frame_name(frame: int, ext: str) -> str:
    return f"fluid_{frame:04d}.{ext}"


def particles_path(cache: str | Path, frame: int) -> Path:
    return Path(cache) / "particles" / frame_name(frame, "npz")


def surface_path(cache: str | Path, frame: int) -> Path:
    return Path(cache) / "surface" / frame_name(frame, "vdb")


def mesh_path(cache: str | Path, frame: int) -> Path:
    return Path(cache) / "mesh" / frame_name(frame, "ply")


def _tmp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write to `name.tmp-PID`, fsync, rename over `name`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: object) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=False) + "\n")


def write_npz_atomic(path: str | Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def remove_temporaries(cache: str | Path) -> int:
    """Delete `*.tmp-*` files a killed writer left behind; returns how many."""
    n = 0
    for p in Path(cache).rglob(f"*{TMP_MARK}*"):
        if not p.is_dir():  # a file, or a link or pipe left in its place
            p.unlink(missing_ok=True)
            n += 1
    return n


def read_manifest(cache: str | Path) -> dict:
    path = Path(cache) / "manifest.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CacheError(f"{cache}: not a capilla cache (no manifest.json)") from None
    except (OSError, ValueError) as e:
        raise CacheError(f"{path}: unreadable manifest: {e}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise CacheError(f"{path}: not a capilla cache manifest (format is not {FORMAT!r})")
    return manifest


def write_manifest(cache: str | Path, manifest: dict) -> None:
    write_json_atomic(Path(cache) / "manifest.json", manifest)


def baked_frames(cache: str | Path) -> list[int]:
    """Frame numbers with a particle file on disk, ascending (temporaries ignored)."""
    folder = Path(cache) / "particles"
    if not folder.is_dir():
        return []
    frames = []
    for p in folder.iterdir():
        m = _FRAME_RE.match(p.name)
        if m:
            frames.append(int(m.group(1)))
    return sorted(frames)


def read_frame(cache: str | Path, frame: int) -> dict[str, np.ndarray]:
    """One frame's particles: position (N,3) float32 m, velocity (N,3) float32 m/s,
    id (N,) uint32."""
    path = particles_path(cache, frame)
    try:
        with np.load(path) as data:
            return {k: data[k] for k in ("position", "velocity", "id")}
    except FileNotFoundError:
        raise CacheError(f"{path}: frame {frame} is not baked") from None
    except (OSError, ValueError, KeyError) as e:
        raise CacheError(f"{path}: unreadable particle file: {e}") from None


def read_boundary(cache: str | Path) -> dict[str, np.ndarray]:
    """Boundary particles: position (M,3) float32 m, volume (M,) float32 m^3, object (M,) int32."""
    path = Path(cache) / "boundary.npz"
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise CacheError(f"{path}: no boundary file") from None
    except (OSError, ValueError) as e:
        raise CacheError(f"{path}: unreadable boundary file: {e}") from None
