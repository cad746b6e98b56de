"""Area-weighted vertex normals as a Numba gather: the same bits as meshing/ply.py's NumPy
`vertex_normals` (which stays the reference, and the one readers of ply.py use without Numba),
about 10x faster on a frame's mesh.

np.add.at there sums each vertex's face cross products corner by corner (every face's first
corner, then the second, then the third), each in face order. Here a counting sort lists each
vertex's (face, corner) incidences in that same order, and each vertex sums its own list: a
gather, so the sums, and the normals, do not depend on the thread count. The kernels release
Python's lock (nogil): meshing/surface.py runs them beside OpenVDB's work.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, parallel=True, nogil=True)
def face_cross(vertices, faces):
    """(b - a) x (c - a) of every face (F, 3) float64, as np.cross computes it."""
    out = np.empty((faces.shape[0], 3))
    for f in nb.prange(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        u0 = float(vertices[b, 0]) - float(vertices[a, 0])
        u1 = float(vertices[b, 1]) - float(vertices[a, 1])
        u2 = float(vertices[b, 2]) - float(vertices[a, 2])
        v0 = float(vertices[c, 0]) - float(vertices[a, 0])
        v1 = float(vertices[c, 1]) - float(vertices[a, 1])
        v2 = float(vertices[c, 2]) - float(vertices[a, 2])
        out[f, 0] = u1 * v2 - u2 * v1
        out[f, 1] = u2 * v0 - u0 * v2
        out[f, 2] = u0 * v1 - u1 * v0
    return out


@nb.njit(cache=True, nogil=True)
def incidences(faces, n_vertices):
    """CSR (indptr, face indices) of each vertex's faces, corner-major then in face order (the
    order np.add.at visits them). Serial: a counting sort, a few ms for a million faces."""
    count = np.zeros(n_vertices + 1, dtype=np.int64)
    for f in range(faces.shape[0]):
        for c in range(3):
            count[faces[f, c] + 1] += 1
    indptr = np.cumsum(count)
    fill = indptr[:-1].copy()
    out = np.empty(indptr[-1], dtype=np.int64)
    for c in range(3):
        for f in range(faces.shape[0]):
            v = faces[f, c]
            out[fill[v]] = f
            fill[v] += 1
    return indptr, out


@nb.njit(cache=True, parallel=True, nogil=True)
def gather_normals(cross, indptr, incident):
    """Each vertex's sum of its faces' cross products, normalised; (V, 3) float32, zero for a
    vertex on no face."""
    n = indptr.shape[0] - 1
    out = np.zeros((n, 3), dtype=np.float32)
    for v in nb.prange(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for t in range(indptr[v], indptr[v + 1]):
            f = incident[t]
            s0 += cross[f, 0]
            s1 += cross[f, 1]
            s2 += cross[f, 2]
        length = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        if length > 0.0:
            out[v, 0] = s0 / length
            out[v, 1] = s1 / length
            out[v, 2] = s2 / length
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V, 3) float32: meshing/ply.py's vertex_normals, in Numba."""
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros((len(v), 3), np.float32)
    indptr, incident = incidences(f, len(v))
    return gather_normals(face_cross(v, f), indptr, incident)
