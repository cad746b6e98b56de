"""Deforming obstacles: boundary particles that ride on the triangles of a vertex animation.

A deforming boundary (`boundary[].deform`, the file of baker/deform_file.py) is sampled on its
rest mesh (`path`) by every boundary's barycentric lattice (baker/lattice.py), each particle
recording its triangle and its lattice coordinates (u, w) there: x = A + u (B - A) + w (C - A),
A the corner opposite the triangle's longest edge at rest. At any time t the particles sit at
those coordinates on the posed triangles, move with the vertex velocities interpolated the same
way, and take the mean of the unit normals of the posed triangles that share them (a point on an
edge or a vertex belongs to each triangle around it); their volumes are recomputed from the posed
particles (Akinci 2012; boundary.deforming_volumes).

Resampling rule: a triangle's lattice divides its two spanning edges AB and AC into the rest
pose's counts times 2^k (one k >= 0 per edge), k the smallest for which the lattice step along
that edge at the pose is at most STRETCH spacings. At rest every step is at most one spacing
(boundary.py); a stretched triangle refines by halving, so a step stays within (STRETCH / 2,
STRETCH] spacings, and a triangle that relaxes returns to its rest lattice. The divisions are a
function of the pose alone, hence of the time: a resumed bake rebuilds the same particles from the
checkpoint's time, and the bake stays bitwise. Compression never coarsens the lattice below its
rest counts (particles crowd, and the recomputed volumes shrink to match).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from baker.deform_file import VertexAnimation
from baker.lattice import lattice_corner, lattice_points, lattice_steps, merge_points

# The longest lattice step along an edge (in spacings) before the triangle refines: a quarter
# above the rest sampling's at most one spacing, so a plate that flexes by a few per cent keeps
# its particles, while the widest gap stays well under the support radius (2 spacings).
STRETCH = 1.25


@dataclass(frozen=True)
class Sampling:
    """The particles of one deforming body: triangle, lattice coordinates and, per particle, the
    triangles that share its point (CSR: share_tri[share_start[p]:share_start[p + 1]])."""

    steps: np.ndarray  # (T, 2) int64, divisions of AB and AC
    tri: np.ndarray  # (P,) int64
    uw: np.ndarray  # (P, 2) float64
    share_start: np.ndarray  # (P + 1,) int64
    share_tri: np.ndarray  # (S,) int64

    @property
    def count(self) -> int:
        return len(self.tri)


@njit(cache=True, parallel=True)
def ride(posed, lattice, side, out):
    """Place each particle on its posed triangle: posed = (vertices, velocities) (V, 3) each;
    lattice = (corners (T, 3) vertex indices with A first, tri, uw, share_start, share_tri) of a
    `Sampling`; out = (x, v, n). Its position and velocity at (u, w), its normal the normalised sum
    of the unit normals of the triangles sharing it, times `side` (0 for an open mesh). A gather:
    particle p writes only row p of x, v and n."""
    vertices, velocities = posed
    corners, tri, uw, share_start, share_tri = lattice
    x, v, n = out
    for p in prange(tri.shape[0]):
        t = tri[p]
        a, b, c = corners[t, 0], corners[t, 1], corners[t, 2]
        u, w = uw[p, 0], uw[p, 1]
        for d in range(3):
            xa = vertices[a, d]
            x[p, d] = xa + u * (vertices[b, d] - xa) + w * (vertices[c, d] - xa)
            va = velocities[a, d]
            v[p, d] = va + u * (velocities[b, d] - va) + w * (velocities[c, d] - va)
        s0, s1, s2 = 0.0, 0.0, 0.0
        for k in range(share_start[p], share_start[p + 1]):
            q = share_tri[k]
            i0, i1, i2 = corners[q, 0], corners[q, 1], corners[q, 2]
            e0 = vertices[i1, 0] - vertices[i0, 0]
            e1 = vertices[i1, 1] - vertices[i0, 1]
            e2 = vertices[i1, 2] - vertices[i0, 2]
            f0 = vertices[i2, 0] - vertices[i0, 0]
            f1 = vertices[i2, 1] - vertices[i0, 1]
            f2 = vertices[i2, 2] - vertices[i0, 2]
            c0, c1, c2 = e1 * f2 - e2 * f1, e2 * f0 - e0 * f2, e0 * f1 - e1 * f0
            norm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) + 1e-300
            s0 += c0 / norm
            s1 += c1 / norm
            s2 += c2 / norm
        norm = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2) + 1e-300
        n[p, 0] = side * s0 / norm
        n[p, 1] = side * s1 / norm
        n[p, 2] = side * s2 / norm


@dataclass(frozen=True)
class DeformingBody:
    """One deforming boundary: rest vertices, triangles (A first), animation, rest lattice."""

    index: int  # into scene.boundary
    rest: np.ndarray  # (V, 3) m, the mesh at `path`
    corners: np.ndarray  # (T, 3) int64, each triangle's vertices from its lattice corner A
    animation: VertexAnimation
    side: float  # +1 solid, -1 container, 0 open mesh (no normals)
    spacing: float
    rest_steps: np.ndarray  # (T, 2) int64

    @classmethod
    def build(cls, index, rest, faces, animation, side, spacing) -> DeformingBody:
        rest = np.asarray(rest, np.float64)
        faces = np.asarray(faces, np.int64)
        corner = lattice_corner(rest[faces])
        rows = np.arange(len(faces))[:, None]
        corners = np.ascontiguousarray(faces[rows, (corner[:, None] + np.arange(3)) % 3])
        steps = np.stack(lattice_steps(rest[corners], spacing), axis=1)
        return cls(index, rest, corners, animation, float(side), float(spacing), steps)

    def steps_at(self, vertices: np.ndarray) -> np.ndarray:
        """The divisions of every triangle at a pose (the resampling rule, module doc)."""
        tri = vertices[self.corners]
        lengths = np.stack(
            [
                np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1),
                np.linalg.norm(tri[:, 2] - tri[:, 0], axis=1),
            ],
            axis=1,
        )
        need = lengths / (self.rest_steps * STRETCH * self.spacing)
        # 2^k >= need: k = ceil(log2(need)) where the step is too long, else 0.
        k = np.where(need > 1.0, np.ceil(np.log2(np.maximum(need, 1.0)) - 1e-12), 0.0)
        k = np.where(need > 2.0**k, k + 1, k)  # log2 rounding never leaves a step too long
        return self.rest_steps << k.astype(np.int64)

    def sampling(self, steps: np.ndarray) -> Sampling:
        """The lattice of these divisions on the rest mesh, shared points merged (at rest, where
        they coincide whatever the pose)."""
        tri, uw, pts = lattice_points(self.rest[self.corners], steps)
        first, inverse = merge_points(pts, self.spacing)
        # Each merged point's triangles: the pre-merge samples grouped by merged index.
        order = np.argsort(inverse, kind="stable")
        share_tri = tri[order]
        share_start = np.zeros(len(first) + 1, np.int64)
        np.cumsum(np.bincount(inverse, minlength=len(first)), out=share_start[1:])
        return Sampling(steps, tri[first], uw[first], share_start, share_tri)

    def pose(self, t: float, sampling: Sampling):
        """(x, v, n) of the sampling's particles at time t."""
        p = sampling.count
        x, v, n = np.empty((p, 3)), np.empty((p, 3)), np.empty((p, 3))
        posed = (
            np.ascontiguousarray(self.animation.pose(t)),
            np.ascontiguousarray(self.animation.velocity(t)),
        )
        lattice = (
            self.corners,
            sampling.tri,
            sampling.uw,
            sampling.share_start,
            sampling.share_tri,
        )
        ride(posed, lattice, self.side, (x, v, n))
        return x, v, n

    def max_speed(self, t0: float, t1: float) -> float:
        """An upper bound of any body point's speed during [t0, t1]: a point moves at a convex
        combination of its triangle's vertex velocities, constant over each interval of the file,
        so the fastest vertex of the intervals [t0, t1] overlaps bounds it."""
        times = self.animation.times
        best = 0.0
        for k in range(len(times) - 1):
            if times[k + 1] <= t0 or times[k] > t1:
                continue
            speed = self._interval_speeds()[k]
            best = max(best, float(speed))
        return best

    def _interval_speeds(self) -> np.ndarray:
        cached = self.__dict__.get("_speeds")
        if cached is None:
            a = self.animation
            d = np.diff(a.points, axis=0) / np.diff(a.times)[:, None, None]
            cached = np.linalg.norm(d, axis=2).max(axis=1) if len(d) else np.zeros(0)
            object.__setattr__(self, "_speeds", cached)
        return cached
