"""Binary little-endian PLY with per-vertex velocity (x y z vx vy vz float; uchar/int faces)."""

from __future__ import annotations

import numpy as np

_VERTEX = np.dtype([(n, "<f4") for n in ("x", "y", "z", "vx", "vy", "vz")])
_FACE = np.dtype([("n", "u1"), ("v", "<i4", (3,))])


_SURFACE_ID = "comment capilla level set "
_HEAD_LIMIT = 1024  # bytes: more than the header ply_bytes writes


def ply_bytes(
    vertices: np.ndarray,
    faces: np.ndarray,
    velocity: np.ndarray | None = None,
    surface_id: str | None = None,
) -> bytes:
    """The PLY file; `surface_id` (the level set's file id, meshing/vdb.py's file_id) goes into
    a header comment, so the mesh says which level set it was made with."""
    vertices = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if velocity is None:
        velocity = np.zeros_like(vertices)
    velocity = np.asarray(velocity, dtype=np.float32).reshape(-1, 3)
    header = (
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment capilla surface mesh (m), vertex velocity (m/s)\n"
        + (f"{_SURFACE_ID}{surface_id}\n" if surface_id else "")
        + f"element vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float vx\nproperty float vy\nproperty float vz\n"
        f"element face {len(faces)}\n"
        "property list uchar int vertex_indices\n"
        "end_header\n"
    ).encode("ascii")
    v = np.empty(len(vertices), dtype=_VERTEX)
    v["x"], v["y"], v["z"] = vertices.T
    v["vx"], v["vy"], v["vz"] = velocity.T
    f = np.empty(len(faces), dtype=_FACE)
    f["n"] = 3
    f["v"] = faces
    return header + v.tobytes() + f.tobytes()


def surface_id(path) -> str | None:
    """The level set's id in a PLY's header (ply_bytes), None for a missing file or none."""
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD_LIMIT)
    except OSError:
        return None
    for line in head.split(b"\n"):
        if line == b"end_header":
            break
        if line.startswith(_SURFACE_ID.encode()):
            return line[len(_SURFACE_ID) :].decode("ascii", errors="replace")
    return None


def read_ply(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read back what `ply_bytes` wrote: vertices, faces, vertex velocity."""
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").splitlines()
    nv = next(int(line.split()[2]) for line in head if line.startswith("element vertex"))
    nf = next(int(line.split()[2]) for line in head if line.startswith("element face"))
    v = np.frombuffer(data, dtype=_VERTEX, count=nv, offset=end)
    f = np.frombuffer(data, dtype=_FACE, count=nf, offset=end + nv * _VERTEX.itemsize)
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1)
    vel = np.stack([v["vx"], v["vy"], v["vz"]], axis=1)
    return xyz, np.array(f["v"]), vel
