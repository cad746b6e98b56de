"""Light mesh smoothing: Taubin's lambda|mu filter (1995) with the uniform umbrella Laplacian.

It removes the particle-scale bumps of the Zhu-Bridson surface without the shrinking of plain
Laplacian smoothing; the topology (closedness, genus) is unchanged. Numba gathers: each vertex
reads its neighbours' old positions and writes only its own new one.
"""

from __future__ import annotations

import numba as nb
import numpy as np

LAMBDA = 0.5
MU = -0.53


@nb.njit(cache=True)
def vertex_neighbours(faces, n_vertices):
    """CSR (indptr, indices) of each vertex's neighbours from the directed edges a->b, b->c, c->a
    of the faces (in a closed manifold mesh each neighbour appears once), in face order."""
    count = np.zeros(n_vertices + 1, dtype=np.int64)
    for f in range(faces.shape[0]):
        for e in range(3):
            count[faces[f, e] + 1] += 1
    indptr = np.cumsum(count)
    fill = indptr[:-1].copy()
    indices = np.empty(indptr[-1], dtype=np.int64)
    for f in range(faces.shape[0]):
        for e in range(3):
            a = faces[f, e]
            indices[fill[a]] = faces[f, (e + 1) % 3]
            fill[a] += 1
    return indptr, indices


@nb.njit(cache=True, parallel=True)
def umbrella_step(x, indptr, indices, factor):
    """x_i + factor * (mean of neighbours - x_i), for every vertex. (V, 3) float64."""
    n = x.shape[0]
    out = np.empty_like(x)
    for i in nb.prange(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        a = indptr[i]
        b = indptr[i + 1]
        for t in range(a, b):
            j = indices[t]
            s0 += x[j, 0]
            s1 += x[j, 1]
            s2 += x[j, 2]
        if b > a:
            m = 1.0 / (b - a)
            out[i, 0] = x[i, 0] + factor * (s0 * m - x[i, 0])
            out[i, 1] = x[i, 1] + factor * (s1 * m - x[i, 1])
            out[i, 2] = x[i, 2] + factor * (s2 * m - x[i, 2])
        else:
            out[i, 0] = x[i, 0]
            out[i, 1] = x[i, 1]
            out[i, 2] = x[i, 2]
    return out


def taubin(vertices: np.ndarray, faces: np.ndarray, iterations: int) -> np.ndarray:
    """`iterations` lambda/mu pairs; returns new float32 vertices."""
    if iterations <= 0 or len(faces) == 0:
        return vertices
    indptr, indices = vertex_neighbours(np.asarray(faces, dtype=np.int64), len(vertices))
    x = np.asarray(vertices, dtype=np.float64)
    for _ in range(iterations):
        x = umbrella_step(x, indptr, indices, LAMBDA)
        x = umbrella_step(x, indptr, indices, MU)
    return x.astype(np.float32)
