"""The obstacles' wetness map on their collider meshes (baker/wetness.py computes it per
boundary particle; the bake saves it per frame in wetness/).

A collider's mesh is subdivided until its edges are no longer than two particle spacings (or
1/64 of its size, whichever is longer, so that a fine bake of a large obstacle stays a few
hundred thousand vertices at most): a box's 8 corners could not show a wet patch. Each vertex
then takes the inverse-distance-weighted mean of the wetness of its 4 nearest boundary particles
of the same obstacle, in the obstacle's own space (where boundary.npz keeps a moving one's
particles), so the map moves with it. A deforming collider (boundary[].deform) is mapped at its
first pose, its mesh file, where its particles sit at rest; `ColliderWetness.posed` carries its
later poses onto the subdivided vertices.
"""

from __future__ import annotations

import numpy as np

from baker.cache import Cache

NEAREST = 4  # boundary particles a vertex takes its wetness from
CLOSEST = 1e-3  # of the particle radius: the distance weights stop at (a vertex on a particle)
FINEST_FRACTION = 1 / 64  # of the mesh's diagonal: the shortest edge subdivision aims for


def wetness_frames(cache: Cache, frames: list[int]) -> list[int]:
    """The frames among `frames` that have a wetness file."""
    return [f for f in frames if cache.wetness(f).is_file()]


class ColliderWetness:
    """One collider's subdivided mesh and how its vertices read the boundary particles."""

    def __init__(self, vertices, faces, rest: np.ndarray, particle_radius: float):
        import trimesh.remesh
        from scipy.spatial import cKDTree

        v = np.asarray(vertices, np.float64)
        diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
        edge = max(4.0 * particle_radius, FINEST_FRACTION * diag)
        self._source = (v, np.asarray(faces), edge if len(v) and edge > 0 else None)
        if self._source[2] is not None:
            v, faces = trimesh.remesh.subdivide_to_size(v, faces, edge, max_iter=12)
        self.vertices = np.ascontiguousarray(v, np.float32)
        self.faces = np.ascontiguousarray(faces, np.int32)
        k = min(NEAREST, len(rest))
        dist, self.index = cKDTree(rest).query(self.vertices, k=k)
        dist = dist.reshape(len(self.vertices), k)
        self.index = self.index.reshape(len(self.vertices), k)
        w = 1.0 / np.maximum(dist, CLOSEST * particle_radius)
        self.weights = w / w.sum(axis=1, keepdims=True)

    def posed(self, values: np.ndarray) -> np.ndarray:
        """Per-vertex values of the mesh before subdivision (a deforming collider's points or
        velocities at some time, (V, 3)) carried onto the subdivided vertices. Subdivision puts
        each new vertex at the midpoint of an edge, so a value linear in the positions follows
        it; trimesh splits edges by the first three columns alone, so with the rest positions
        there the subdivision is the one made here, and the extra columns come along."""
        import trimesh.remesh

        rest, faces, edge = self._source
        if edge is None:
            return np.asarray(values, np.float64)
        both = np.hstack([rest, np.asarray(values, np.float64).reshape(len(rest), -1)])
        v, _ = trimesh.remesh.subdivide_to_size(both, faces, edge, max_iter=12)
        return v[:, 3:]

    def at(self, wetness_of_object: np.ndarray) -> np.ndarray:
        """Per vertex, float32, from the object's particles' wetness."""
        return (wetness_of_object[self.index] * self.weights).sum(axis=1).astype(np.float32)


def collider_wetness(
    cache: Cache, index: int, vertices, faces, particle_radius: float, placed=None
) -> ColliderWetness | None:
    """The wetness map of boundary `index`'s collider, None when it has no boundary particles.
    `placed`: the 4x4 that places a collider whose keyframes never change, whose mesh is in its
    own space while boundary.npz keeps its particles where they stand (baker/boundary.py): they
    are taken back into its own space, where the mesh is."""
    b = cache.read_boundary()
    rest = np.asarray(b["position"], np.float64)[b["object"] == index]
    if not len(rest):
        return None
    if placed is not None:
        m = np.asarray(placed, np.float64)
        rest = (rest - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    return ColliderWetness(vertices, faces, rest, particle_radius)


def object_wetness(cache: Cache, frame: int, index: int) -> np.ndarray | None:
    """Boundary `index`'s particles' wetness at `frame` (None without a file or on a count that
    is not boundary.npz's)."""
    w = cache.read_wetness(frame)
    obj = cache.read_boundary()["object"]
    if w is None or len(w) != len(obj):
        return None
    return w[obj == index]
