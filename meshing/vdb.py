"""OpenVDB side: level-set and velocity grids from sparse bricks, volume to mesh, .vdb files.

What the Python binding does that its documentation leaves out: copyFromArray ignores strides
(always pass contiguous float32) and leaves voxels equal to the background inactive (the band's
edge, meshing/band.py), the level set needs signedFloodFill for the inside's -background, and
convertToPolygons returns inward-facing quads.
"""

from __future__ import annotations

import errno
import hashlib
import os
import uuid
from pathlib import Path

import numpy as np

from baker.cache import atomic_path
from meshing import openvdb_binding

HALF_WIDTH = 3  # background in voxels (OpenVDB's LEVEL_SET_HALF_WIDTH)
SURFACE = "surface"
VELOCITY = "vel"  # Houdini's name; Blender reads it as velocity too


VdbUnavailable = openvdb_binding.VdbUnavailable  # no OpenVDB Python binding is installed


def openvdb():
    """The OpenVDB module, whichever binding this Python has (meshing/openvdb_binding.py)."""
    return openvdb_binding.binding()


def level_set_grid(keys: np.ndarray, phi: np.ndarray, dx: float, background: float):
    """FloatGrid "surface" (class level set) from bricks `keys` (M,) with values (M, 8, 8, 8)."""
    vdb = openvdb()
    grid = vdb.FloatGrid(background=float(background))
    grid.name = SURFACE
    grid.gridClass = vdb.GridClass.LEVEL_SET
    grid.transform = vdb.createLinearTransform(voxelSize=float(dx))
    _copy_bricks(grid, keys, phi)
    grid.signedFloodFill()
    return grid


def velocity_grid(keys: np.ndarray, vel: np.ndarray, dx: float):
    """Vec3SGrid "vel" (m/s, contravariant relative) from bricks (M, 8, 8, 8, 3)."""
    vdb = openvdb()
    grid = vdb.Vec3SGrid()
    grid.name = VELOCITY
    grid.vectorType = vdb.VectorType.CONTRAVARIANT_RELATIVE
    grid.saveFloatAsHalf = True  # 16-bit floats on disk: plenty for motion blur
    grid.transform = vdb.createLinearTransform(voxelSize=float(dx))
    _copy_bricks(grid, keys, vel)
    return grid


def _runs(b: np.ndarray) -> list[tuple[int, int]]:
    """Split sorted brick coordinates into runs of consecutive k with the same (i, j)."""
    if len(b) == 0:
        return []
    brk = np.nonzero(
        (b[1:, 0] != b[:-1, 0]) | (b[1:, 1] != b[:-1, 1]) | (b[1:, 2] != b[:-1, 2] + 1)
    )[0]
    starts = np.concatenate([[0], brk + 1])
    ends = np.concatenate([brk + 1, [len(b)]])
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _copy_bricks(grid, keys: np.ndarray, values: np.ndarray) -> None:
    """copyFromArray, one call per run of bricks adjacent along k (keys sorted: i, j, k)."""
    from meshing.sdf import BRICK, unpack_keys  # numba: not for the readers of this module

    # One small block a run, copied as it is passed: a single buffer for every run measured 3.5x
    # slower (a frame's 68 MB of fresh pages fault in; the blocks of a run reuse freed memory).
    # The loop runs some 1,600 times a grid: a fixed transpose and corners as Python ints, not
    # np.moveaxis and NumPy scalars, whose checks cost more than the copy of a small run.
    b = unpack_keys(keys)
    corners = (b * BRICK).tolist()
    axes = (1, 2, 0, *range(3, values.ndim))  # (n, 8, 8, 8[, 3]) -> (8, 8, n, 8[, 3])
    tail = values.shape[4:]
    values = np.ascontiguousarray(values, dtype=np.float32)
    for s, e in _runs(b):
        block = values[s:e].transpose(axes).reshape((BRICK, BRICK, BRICK * (e - s), *tail))
        grid.copyFromArray(block, ijk=tuple(corners[s]))


def empty_grids(dx: float, background: float):
    return (
        level_set_grid(np.zeros(0, np.int64), np.zeros((0, 8, 8, 8), np.float32), dx, background),
        velocity_grid(np.zeros(0, np.int64), np.zeros((0, 8, 8, 8, 3), np.float32), dx),
    )


def to_mesh(grid) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of the zero level set: vertices (V, 3) float32 world, faces (F, 3)
    int32 wound outward (counter-clockwise seen from outside)."""
    points, tris, quads = grid.convertToPolygons(isovalue=0.0, adaptivity=0.0)
    points = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    quads = np.asarray(quads, dtype=np.int32).reshape(-1, 4)
    tris = np.asarray(tris, dtype=np.int32).reshape(-1, 3)
    faces = np.empty((len(tris) + 2 * len(quads), 3), dtype=np.int32)
    # OpenVDB's winding faces inward: flip every polygon.
    faces[: len(tris)] = tris[:, ::-1]
    q = faces[len(tris) :]
    q[0::2] = quads[:, [0, 2, 1]]
    q[1::2] = quads[:, [0, 3, 2]]
    return points, faces


_UUID = slice(21, 57)  # header: magic 8, file version 4, library version 8, offsets flag 1
_MAGIC = b" BDV\x00\x00\x00\x00"  # OpenVDB's file magic number, little-endian


def _content_uuid(data: bytes) -> bytes:
    """A UUID from the file's content outside the UUID field (OpenVDB writes a random one)."""
    digest = hashlib.blake2b(data[: _UUID.start], digest_size=16)
    digest.update(memoryview(data)[_UUID.stop :])  # a view: no copy of the grids' bytes
    return str(uuid.UUID(bytes=digest.digest(), version=4)).encode("ascii")


def _has_uuid(data: bytes) -> bool:
    try:
        uuid.UUID(bytes(data[_UUID]).decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        return False
    return True


def vdb_bytes(grids: list) -> bytes:
    """The .vdb file of `grids` as bytes, with the header UUID derived from the content (so the
    same grids always give the same bytes). OpenVDB writes it away from the cache
    (openvdb_binding.file_bytes); its header and grid descriptors are walked (descriptor_names:
    every name and offset where it belongs) before the bytes are returned, and the caller
    writes them with Python, which reports a short write."""
    data = openvdb_binding.file_bytes(grids)
    try:
        names = descriptor_names(data)
    except ValueError as e:
        raise RuntimeError(f"OpenVDB wrote a file that does not read back: {e}") from None
    if names != [g.name for g in grids]:
        raise RuntimeError(f"OpenVDB wrote a file that does not read back ({len(data)} bytes)")
    if not _has_uuid(data):
        return data
    return data[: _UUID.start] + _content_uuid(data) + data[_UUID.stop :]


def write_vdb(path: str | Path, grids: list) -> str | None:
    """Write `grids` to `path` atomically (baker.cache.atomic_path: a temporary name, fsync,
    rename, folder fsync; a full disk is DiskFull). The temporary's size is checked against the
    bytes before the rename, so a frame is never left looking done when it is not. Returns the
    file's id (file_id)."""
    data = vdb_bytes(grids)
    with atomic_path(path) as tmp:
        write_checked(tmp, data)
    return id_of(data)


def write_checked(tmp: Path, data: bytes) -> None:
    """Write `data` to the temporary `tmp`, fsync it and check its size on disk (a short write
    is ENOSPC). Holds no lock of Python's while it waits on the disk, so it can run in a thread
    beside other work (meshing/run.py writes the PLY meanwhile)."""
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    written = tmp.stat().st_size
    if written != len(data):
        raise OSError(errno.ENOSPC, f"{written} of {len(data)} bytes written", str(tmp))


def id_of(data: bytes) -> str | None:
    """The file id (file_id) in the header of a .vdb file's bytes, None where it has none."""
    head = data[: _UUID.stop]
    return bytes(head[_UUID]).decode("ascii") if _has_uuid(head) else None


def file_id(path: str | Path) -> str | None:
    """The UUID in a .vdb file's header, which vdb_bytes derives from the file's content: the
    same id, the same file. None for a missing file or one without an id."""
    try:
        with open(path, "rb") as f:
            head = f.read(_UUID.stop)
    except OSError:
        return None
    return id_of(head) if len(head) == _UUID.stop and head.startswith(_MAGIC) else None


_MAX_NAME = 4096  # longest grid, type or metadata name a sane file holds, in bytes


def check_vdb_layout(path: str | Path) -> None:
    """Walk a .vdb file's header and grid descriptors (string lengths and the offsets of every
    grid) without OpenVDB, and raise ValueError on the first thing out of place. OpenVDB's reader
    trusts lengths it reads from the file: on a truncated or overwritten file it reads a "grid type"
    of hundreds of megabytes and quotes it in its exception."""
    descriptor_names(Path(path).read_bytes())


def descriptor_names(data: bytes) -> list[str]:
    """The grid names of a .vdb file's bytes, from its header and grid descriptors, walked as
    check_vdb_layout says (ValueError on the first thing out of place); [] for a file without
    grid offsets, whose descriptors cannot be walked."""
    import struct

    size, pos = len(data), 0

    def take(n: int) -> bytes:
        nonlocal pos
        if pos + n > size:
            raise ValueError(f"ends inside its header ({size} bytes)")
        pos += n
        return data[pos - n : pos]

    def u32() -> int:
        return struct.unpack("<I", take(4))[0]

    def name() -> bytes:
        n = u32()
        if n > _MAX_NAME:
            raise ValueError(f"holds a name of {n} bytes at offset {pos - 4}: not a VDB layout")
        return take(n)

    if take(8) != _MAGIC:
        raise ValueError("does not start with OpenVDB's magic number")
    version = u32()
    take(8)  # library version
    has_offsets = take(1) != b"\x00" if version >= 212 else True
    if version >= 220:
        take(36)  # UUID
    for _ in range(u32()):  # file metadata: name, type, value with its byte count
        name(), name()
        take(u32())
    count = u32()
    if not has_offsets:
        return []  # without grid offsets the descriptors cannot be walked; OpenVDB reads the rest
    names = []
    for _ in range(count):
        # A unique name is the grid's name, then (for a repeated name) \x1e and a number.
        names.append(name().split(b"\x1e")[0].decode("utf-8", errors="replace"))
        name()  # grid type
        if version >= 216:
            name()  # instance parent
        grid, block, end = struct.unpack("<qqq", take(24))
        if not pos <= grid <= block <= end <= size:
            raise ValueError(f"a grid's data lies outside the file ({size} bytes)")
        pos = end
    return names
