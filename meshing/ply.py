"""Binary little-endian PLY with per-vertex velocity (x y z vx vy vz float; uchar/int faces)."""

from __future__ import annotations

import numpy as np

_VERTEX = np.dtype([(n, "<f4") for n in ("x", "y", "z", "vx", "vy", "vz")])
_FACE = np.dtype([("n", "u1"), ("v", "<i4", (3,))])


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, velocity: np.ndarray | None = None) -> bytes:
    vertices = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if velocity is None:
        velocity = np.zeros_like(vertices)
    velocity = np.asarray(velocity, dtype=np.float32).reshape(-1, 3)
    header = (
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment capilla surface mesh (m), vertex velocity (m/s)\n"
        f"element vertex {len(vertices)}\n"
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
