"""Binary little-endian PLY of a surface mesh: per vertex x y z, the normal nx ny nz, the velocity
vx vy vz (float), and when the particles carried them speed (m/s) and age (s) as float, source as
int and the colour as red green blue (uchar, the PLY convention every reader takes); uchar/int
faces. Blender's and trimesh's readers take the normals and colours; the rest are named
properties."""

from __future__ import annotations

import numpy as np

_POSITION = ("x", "y", "z")
_NORMAL = ("nx", "ny", "nz")
_VELOCITY = ("vx", "vy", "vz")
_COLOR = ("red", "green", "blue")
_FACE = np.dtype([("n", "u1"), ("v", "<i4", (3,))])
_PLY_TYPES = {"<f4": "float", "<i4": "int", "u1": "uchar"}
_NUMPY_TYPES = {"float": "<f4", "float32": "<f4", "int": "<i4", "int32": "<i4", "uchar": "u1"}

_SURFACE_ID = "comment capilla level set "
_HEAD_LIMIT = 1024  # bytes: more than the header ply_bytes writes


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals: the sum of the cross products of the triangles around each
    vertex (twice their area times their unit normal), normalised; (V, 3) float32, zero for a
    vertex on no triangle. Summed in face order (np.add.at), so the same bits every run."""
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for corner in range(3):
        np.add.at(n, f[:, corner], cross)
    length = np.sqrt((n**2).sum(axis=1))
    out = np.zeros_like(n)
    np.divide(n, length[:, None], out=out, where=length[:, None] > 0)
    return out.astype(np.float32)


def _vertex_table(vertices, normals, velocity, attributes) -> np.ndarray:
    """The structured vertex array in the order of the header."""
    columns: list[tuple[str, str, np.ndarray]] = []
    for names, values in ((_POSITION, vertices), (_NORMAL, normals), (_VELOCITY, velocity)):
        values = np.asarray(values, np.float32).reshape(-1, 3)
        columns += [(n, "<f4", values[:, i]) for i, n in enumerate(names)]
    for name, dtype in (("speed", "<f4"), ("age", "<f4"), ("source", "<i4")):
        if name in attributes:
            columns.append((name, dtype, np.asarray(attributes[name]).reshape(-1)))
    if "color" in attributes:
        rgb = np.clip(np.asarray(attributes["color"], np.float64).reshape(-1, 3), 0.0, 1.0)
        rgb = np.rint(rgb * 255.0).astype(np.uint8)
        columns += [(n, "u1", rgb[:, i]) for i, n in enumerate(_COLOR)]
    table = np.empty(len(vertices), dtype=np.dtype([(n, t) for n, t, _ in columns]))
    for name, _, values in columns:
        table[name] = values
    return table


def ply_parts(
    vertices: np.ndarray,
    faces: np.ndarray,
    velocity: np.ndarray | None = None,
    surface_id: str | None = None,
    normals: np.ndarray | None = None,
    attributes: dict[str, np.ndarray] | None = None,
) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The PLY file as its three parts, header, vertex table and face table, for a writer that
    writes them one after the other (no copy of the whole file); ply_bytes joins them."""
    vertices = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if velocity is None:
        velocity = np.zeros_like(vertices)
    if normals is None:
        normals = vertex_normals(vertices, faces)
    v = _vertex_table(vertices, normals, velocity, attributes or {})
    props = "".join(
        f"property {_PLY_TYPES[v.dtype[name].str.lstrip('|')]} {name}\n" for name in v.dtype.names
    )
    header = (
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment capilla surface mesh (m), vertex normal, velocity (m/s), speed (m/s), age (s), "
        "source, colour\n"
        + (f"{_SURFACE_ID}{surface_id}\n" if surface_id else "")
        + f"element vertex {len(vertices)}\n"
        + props
        + f"element face {len(faces)}\n"
        "property list uchar int vertex_indices\n"
        "end_header\n"
    ).encode("ascii")
    f = np.empty(len(faces), dtype=_FACE)
    f["n"] = 3
    f["v"] = faces
    return header, v, f


def ply_bytes(
    vertices: np.ndarray,
    faces: np.ndarray,
    velocity: np.ndarray | None = None,
    surface_id: str | None = None,
    normals: np.ndarray | None = None,
    attributes: dict[str, np.ndarray] | None = None,
) -> bytes:
    """The PLY file; `surface_id` (the level set's file id, meshing/vdb.py's file_id) goes into
    a header comment, so the mesh says which level set it was made with. `normals` default to
    vertex_normals; `attributes`: speed, age, source, color per vertex (any of them)."""
    header, v, f = ply_parts(vertices, faces, velocity, surface_id, normals, attributes)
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


def vertex_attribute_names(path) -> list[str]:
    """What a PLY's vertices carry beside their position, from its header: normal, velocity,
    speed, age, source, color (those it has); [] for a missing or unreadable file."""
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD_LIMIT * 2)
    except OSError:
        return []
    props = {
        line.split()[-1].decode("ascii", errors="replace")
        for line in head.split(b"end_header")[0].split(b"\n")
        if line.startswith(b"property ") and b" list " not in line
    }
    groups = {"normal": _NORMAL, "velocity": _VELOCITY, "color": _COLOR}
    names = [name for name, group in groups.items() if set(group) <= props]
    names += [name for name in ("speed", "age", "source") if name in props]
    order = ("normal", "velocity", "speed", "age", "source", "color")
    return sorted(names, key=order.index)


def read_ply_vertices(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The structured vertex table (every property the header names) and the faces of a file
    `ply_bytes` wrote, this version's or an earlier one's (x y z vx vy vz only)."""
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").splitlines()
    nv = next(int(line.split()[2]) for line in head if line.startswith("element vertex"))
    nf = next(int(line.split()[2]) for line in head if line.startswith("element face"))
    start = next(i for i, line in enumerate(head) if line.startswith("element vertex"))
    fields = []
    for line in head[start + 1 :]:
        if not line.startswith("property "):
            break
        _, kind, name = line.split()
        fields.append((name, _NUMPY_TYPES[kind]))
    vtype = np.dtype(fields)
    v = np.frombuffer(data, dtype=vtype, count=nv, offset=end)
    f = np.frombuffer(data, dtype=_FACE, count=nf, offset=end + nv * vtype.itemsize)
    return v, np.array(f["v"])


def read_ply(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read back what `ply_bytes` wrote: vertices, faces, vertex velocity."""
    v, faces = read_ply_vertices(data)
    xyz = np.stack([v[n] for n in _POSITION], axis=1)
    vel = np.stack([v[n] for n in _VELOCITY], axis=1)
    return xyz, faces, vel


def vertex_attributes(v: np.ndarray) -> dict[str, np.ndarray]:
    """normal, speed, age, source, color (float RGB in [0, 1]) of a vertex table, those it has."""
    names = set(v.dtype.names or ())
    out = {}
    if set(_NORMAL) <= names:
        out["normal"] = np.stack([v[n] for n in _NORMAL], axis=1).astype(np.float32)
    for name in ("speed", "age", "source"):
        if name in names:
            out[name] = np.ascontiguousarray(v[name])
    if set(_COLOR) <= names:
        rgb = np.stack([v[n] for n in _COLOR], axis=1).astype(np.float32)
        out["color"] = rgb / 255.0 if v.dtype["red"] == np.uint8 else rgb
    return out
