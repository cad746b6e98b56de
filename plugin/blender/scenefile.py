"""Writing a scene document as TOML and meshes as binary PLY, with only what Blender's Python has
(the standard library and NumPy). No bpy here, so it is usable and testable anywhere."""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np


def f32_value(x: float) -> float:
    """Blender stores float properties in single precision: 0.05 comes back as
    0.05000000074505806. Return the shortest decimal that is the same float32, so the scene
    file says 0.05, as the artist typed it."""
    target = struct.pack("<f", x)
    for digits in range(1, 10):
        candidate = float(f"{x:.{digits}g}")
        if struct.pack("<f", candidate) == target:
            return candidate
    return float(x)


# JSON's escapes within the Basic Multilingual Plane (TOML has the same), TOML's \UXXXXXXXX
# beyond it, where JSON's surrogate pairs are not TOML: as baker/scene_io.py writes a scene.
_ESCAPE = re.compile(r'[\x00-\x1f"\\\x7f-\U0010ffff]')
_SURROGATE = re.compile("[\ud800-\udfff]")


def _string(text: str) -> str:
    if _SURROGATE.search(text):
        raise ValueError(f"cannot write {text!r} to TOML: it holds a lone surrogate")

    def escape(m: re.Match) -> str:
        code = ord(m[0])
        return f"\\U{code:08x}" if code > 0xFFFF else json.dumps(m[0])[1:-1]

    return '"' + _ESCAPE.sub(escape, text) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} to TOML")


def to_toml(doc: dict, prefix: str = "") -> str:
    """A nested dict (tables, arrays of tables, scalars and arrays) as TOML text."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for key, v in doc.items():
        if isinstance(v, dict) or (
            isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
        ):
            tables.append((key, v))
        else:
            lines.append(f"{key} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, v in tables:
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(v, dict):
            out += f"\n[{name}]\n" + to_toml(v, name)
        else:
            for item in v:
                out += f"\n[[{name}]]\n" + to_toml(item, name)
    return out


def write_atomic(path: Path, data: bytes) -> None:
    """Write to a temporary name and rename: a crash never leaves half a scene or mesh."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def ply_bytes(vertices: np.ndarray, triangles: np.ndarray) -> bytes:
    """A binary little-endian PLY of float32 vertices (N, 3) and int32 triangles (M, 3)."""
    vertices = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    triangles = np.ascontiguousarray(triangles, dtype="<i4").reshape(-1, 3)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by the capilla Blender extension\n"
        f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(triangles)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(triangles), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = triangles
    return header.encode("ascii") + vertices.tobytes() + faces.tobytes()
