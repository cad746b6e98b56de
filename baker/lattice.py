"""The barycentric lattice every boundary is sampled with (boundary.py for static and rigid ones,
deforming.py for those that ride on a vertex animation).

Each triangle's lattice is spanned from its corner A opposite the longest edge: AB and AC are
divided into n_b and n_c pieces and the lattice holds A + (i / n_b) (B - A) + (j / n_c) (C - A)
for i / n_b + j / n_c <= 1. Points that neighbouring triangles share (their edges and vertices)
are merged on a grid of a thousandth of the spacing.
"""

from __future__ import annotations

import numpy as np


def lattice_corner(tri: np.ndarray) -> np.ndarray:
    """Per triangle (T,3,3), the corner (0-2) opposite its longest edge: the lattice spans the
    two edges from it."""
    edge = np.stack(
        [
            np.linalg.norm(tri[:, 2] - tri[:, 1], axis=1),
            np.linalg.norm(tri[:, 0] - tri[:, 2], axis=1),
            np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1),
        ],
        axis=1,
    )  # edge[:, k] is opposite corner k
    return np.argmax(edge, axis=1)


def lattice_steps(abc: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The divisions of AB and AC (triangles (T,3,3) with the lattice corner A first) into pieces
    of at most `spacing`."""
    a, b, c = abc[:, 0], abc[:, 1], abc[:, 2]
    return tuple(
        np.maximum(1, np.ceil(np.linalg.norm(e - a, axis=1) / spacing - 1e-9)).astype(np.int64)
        for e in (b, c)
    )


def lattice_points(abc: np.ndarray, steps: np.ndarray):
    """The barycentric lattice of every triangle (T,3,3), A first, AB and AC divided into
    steps[:, 0] and steps[:, 1] pieces: (triangle (P,), (u, w) (P,2), points (P,3)) with
    x = A + u (B - A) + w (C - A), grouped by divisions (before any merge)."""
    steps_b, steps_c = steps[:, 0], steps[:, 1]
    a, b, c = abc[:, 0], abc[:, 1], abc[:, 2]
    rows = np.arange(len(abc))
    tris, uws, points = [], [], []
    for n_b, n_c in np.unique(steps, axis=0):
        sel = (steps_b == n_b) & (steps_c == n_c)
        i, j = np.meshgrid(np.arange(n_b + 1), np.arange(n_c + 1), indexing="ij")
        keep = i * n_c + j * n_b <= n_b * n_c  # i / n_b + j / n_c <= 1, exactly
        u = (i[keep] / n_b)[None, :, None]
        w = (j[keep] / n_c)[None, :, None]
        pa, pb, pc = a[sel][:, None, :], b[sel][:, None, :], c[sel][:, None, :]
        points.append((pa + u * (pb - pa) + w * (pc - pa)).reshape(-1, 3))
        tris.append(np.repeat(rows[sel], u.shape[1]))
        uw = np.stack([u[0, :, 0], w[0, :, 0]], axis=1)
        uws.append(np.tile(uw, (int(sel.sum()), 1)))
    return np.concatenate(tris), np.concatenate(uws), np.concatenate(points)


def merge_points(pts: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points that neighbouring triangles share (edges, vertices), found on a grid of a
    thousandth of the spacing: (the first sample of each merged point, in the order of first
    appearance; each sample's merged index in that order)."""
    key = np.round(pts / (spacing * 1e-3)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return first[order], rank[inverse.ravel()]
