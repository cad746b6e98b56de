"""Bounds on what a user's input may make capilla read or count: frame numbers, the size of the
files it reads (scene, meshes, a cache's manifest) and the length of names that become paths.

Plain Python with no third-party import, so that the CLI's light commands (`info`, `free`,
`--help`) and the scene model (baker/scene.py) share these numbers without loading pydantic.
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from baker import oscompat

# Blender's last frame: keeps a typo like 1-100000000 from listing or allocating a frame each.
MAX_FRAME = 1048574

# Generous: the examples' scenes are under a kilobyte; a manifest holds about 330 bytes a baked
# frame (examples/drop_on_board, 36 frames: 12 KB), so MAX_FRAME frames with a meshing record
# and a moving boundary's poses each stay under its limit; a mesh of 20 million triangles is
# 1 GB as binary STL.
SCENE_BYTES = 64 * 2**20
MANIFEST_BYTES = 1 * 2**30
MESH_BYTES = 2 * 2**30
STATS_BYTES = 4 * 2**30  # about ten million steps of stats.jsonl
LOCK_BYTES = 64  # a pid
ARRAYS_BYTES = 256 * 2**30  # a frame or checkpoint (.npz) of a billion particles
# A deforming obstacle's vertex animation: 1,000 poses of a million vertices as float32 is 12 GB.
DEFORM_BYTES = 16 * 2**30

# The mesh formats, by extension, that trimesh reads into triangles: its
# trimesh.exchange.load.mesh_formats() less xyz (points without faces) and stl_ascii (its name
# for a kind of .stl).
MESH_FORMATS = ("glb", "gltf", "obj", "off", "ply", "stl")

# The longest name a folder entry may have on Linux (NAME_MAX), macOS and Windows, in bytes of
# UTF-8 (the strictest of the three counts).
NAME_BYTES = 255


class NotReadable(ValueError):
    """A file that capilla refuses to read: not a regular file, or larger than its limit."""


@contextlib.contextmanager
def open_regular(path: str | Path, limit: int) -> Iterator[BinaryIO]:
    """`path` opened for reading if it is a regular file (symlinks followed) of at most `limit`
    bytes. A FIFO, a device (/dev/zero), a socket or a folder is NotReadable without a byte read:
    the file is opened non-blocking, so a FIFO without a writer does not hang the open, and its
    type is that of the open file, not of the name. FileNotFoundError and other OSErrors pass
    through."""
    fd = os.open(path, os.O_RDONLY | oscompat.O_NONBLOCK | oscompat.O_CLOEXEC | oscompat.O_BINARY)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise NotReadable(f"{path} is {_kind(info.st_mode)}, not a regular file")
        if info.st_size > limit:
            raise NotReadable(f"{path} is {info.st_size:,} bytes, more than {_size(limit)}")
        f = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with f:
        yield f


def read_regular(path: str | Path, limit: int) -> bytes:
    """The bytes of `path`, opened as open_regular opens it."""
    with open_regular(path, limit) as f:
        data = f.read(limit + 1)
    if len(data) > limit:  # it grew while being read
        raise NotReadable(f"{path} is more than {_size(limit)}")
    return data


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a file"


def _size(limit: int) -> str:
    if limit >= 2**30:
        return f"{limit / 2**30:g} GiB"
    return f"{limit / 2**20:g} MiB" if limit >= 2**20 else f"{limit} bytes"


def long_name(path: str | Path) -> str | None:
    """The first component of `path` longer than NAME_BYTES (UTF-8), or None: no file system
    capilla runs on can hold it."""
    for part in Path(path).parts:
        try:
            size = len(os.fsencode(part))
        except UnicodeEncodeError:  # a lone surrogate, which the scene's own check names
            size = len(part.encode("utf-8", "surrogatepass"))
        if size > NAME_BYTES:
            return part
    return None
