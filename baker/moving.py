"""Boundary particles during a bake: static ones fixed, moving and deforming ones re-posed.

`Walls` holds the world state the passes read (`passes.BoundaryParticles`): positions, normals,
volumes, velocities and the solid's properties of every boundary particle. Static particles never
move and keep the one grid built at the start; the particles of moving boundaries (keyframed,
baker/motion.py) are placed at each step's pose, and those of deforming boundaries (a vertex
animation, baker/deforming.py) on their posed triangles; both are sorted into one more grid,
rebuilt each step. A fluid particle's boundary neighbours are its static ones, then its moving
ones (`merge_pairs`), indexed into the one array of all boundary particles (static first, then
moving body by body, then deforming body by body).

Within a step the boundary velocity is the one at the step's start (keys exported one per frame
change velocity only on frame times, where steps land); the particles end the step at the pose of
its end time. Volumes of rigid bodies were computed once per body in its own space (boundary.py);
a deforming body's are recomputed from its posed particles each step, and where its lattice is
resampled the arrays are replaced (their length changes). Everything here is a function of the
time, so walls made at a checkpoint's time are those a bake had there.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from baker.boundary import BoundarySet, deforming_volumes
from baker.grid import NeighbourGrid, Pairs, neighbour_pairs
from baker.passes import BoundaryParticles


@njit(cache=True, parallel=True)
def merge_pairs(a, b, b_index, out):
    """Fill `out` (Pairs whose start is the merged prefix sum) row by row: the pairs of list a,
    then those of list b with their indices mapped through b_index (a gather: each row writes
    only its own slots)."""
    a_start, a_nbr, a_grad = a
    b_start, b_nbr, b_grad = b
    start, nbr, grad = out
    n = a_start.shape[0] - 1
    for i in prange(n):
        slot = start[i]
        for k in range(a_start[i], a_start[i + 1]):
            nbr[slot] = a_nbr[k]
            grad[slot, 0] = a_grad[k, 0]
            grad[slot, 1] = a_grad[k, 1]
            grad[slot, 2] = a_grad[k, 2]
            slot += 1
        for k in range(b_start[i], b_start[i + 1]):
            nbr[slot] = b_index[b_nbr[k]]
            grad[slot, 0] = b_grad[k, 0]
            grad[slot, 1] = b_grad[k, 1]
            grad[slot, 2] = b_grad[k, 2]
            slot += 1


def merged(a: Pairs, b: Pairs, b_index: np.ndarray) -> Pairs:
    """The union of two pair lists of the same queries (a's pairs first in every row)."""
    start = a.start + b.start
    out = Pairs(start, np.empty(int(start[-1]), np.int32), np.empty((int(start[-1]), 3)))
    merge_pairs(a, b, b_index, out)
    return out


# The per-particle properties a boundary particle takes from its solid (BoundarySet's names).
PROPERTIES = ("adhesion", "friction", "wall_colour", "pinning", "contact_angle")


class Walls:
    """The world state of every boundary particle at the time of the last `move_to`."""

    def __init__(self, boundary: BoundarySet, rest_density: float, h: float, t: float = 0.0):
        self.boundary = boundary
        self.h = h
        self.rho0 = rest_density
        b = boundary
        self.static_grid = NeighbourGrid(b.position[: b.n_static], h)
        # build_boundary left the static particles in this grid's cell order: indices agree.
        if not np.array_equal(self.static_grid.order, np.arange(b.n_static)):
            raise AssertionError("static boundary particles are not in cell order")
        self.world = b.position.copy()
        self.normal = b.normal.copy()
        self.v = np.zeros_like(self.world)
        self.psi = rest_density * b.volume
        self.props = {name: getattr(b, name).copy() for name in PROPERTIES}
        self.bodies = [(b.motions[i], lo, hi) for i, lo, hi in b.moving]
        # Farthest particle of each body from its own origin: bounds the speed of rotation.
        self.reach = [
            float(np.linalg.norm(b.rest_position[lo:hi], axis=1).max()) for _, lo, hi in self.bodies
        ]
        # Deforming bodies (baker/deforming.py), last: [body, first, end, sampling]; they start
        # on their rest lattice (boundary.npz's particles) and resample as the rule says.
        self.deforming = [[d, lo, hi, d.sampling(d.rest_steps)] for d, lo, hi in b.deforming]
        self.rest_samplings = [s for *_, s in self.deforming]
        self.constants = {
            d.index: {name: float(self.props[name][lo]) for name in PROPERTIES}
            for d, lo, _, _ in self.deforming
        }
        self.t = t
        self.moving_grid: NeighbourGrid | None = None
        self.move_to(t)

    @property
    def moves(self) -> bool:
        return bool(self.bodies or self.deforming)

    def move_to(self, t: float) -> None:
        """Place the moving particles at their pose at t, with their velocity at t, and rebuild
        their grid. The arrays change in place, but where a deforming body resamples: then the
        particles of the old lattice are first placed at t in the old arrays (a step's collision
        net, on the lists of its start, reads them), and new arrays take the new lattice."""
        self.t = t
        if not self.moves:
            return
        rest, rest_n = self.boundary.rest_position, self.boundary.rest_normal
        for motion, lo, hi in self.bodies:
            pose = motion.pose(t)
            self.world[lo:hi] = pose.apply(rest[lo:hi])
            self.normal[lo:hi] = rest_n[lo:hi] @ pose.rotation.T
            self.v[lo:hi] = motion.point_velocity(t, self.world[lo:hi], pose)
        resample = False
        for entry in self.deforming:
            body, lo, hi, sampling = entry
            self._place(body, sampling, t, lo, hi)
            steps = body.steps_at(body.animation.pose(t))
            if not np.array_equal(steps, sampling.steps):
                entry[3] = body.sampling(steps)
                resample = True
        if resample:
            self._resampled(t)
        self.moving_grid = NeighbourGrid(self.world[self.boundary.n_static :], self.h)

    def _place(self, body, sampling, t: float, lo: int, hi: int) -> None:
        x, v, n = body.pose(t, sampling)
        self.world[lo:hi], self.v[lo:hi], self.normal[lo:hi] = x, v, n
        self.psi[lo:hi] = self.rho0 * deforming_volumes(x, body.spacing, self.h)

    def _resampled(self, t: float) -> None:
        """New arrays: the static and rigid particles as they are, then every deforming body's
        current lattice at t."""
        first = self.deforming[0][1]
        sizes = [entry[3].count for entry in self.deforming]
        end = first + sum(sizes)
        grown = {
            "world": np.empty((end, 3)),
            "normal": np.empty((end, 3)),
            "v": np.empty((end, 3)),
            "psi": np.empty(end),
        }
        for name, arr in grown.items():
            arr[:first] = getattr(self, name)[:first]
            setattr(self, name, arr)
        props = {name: np.empty(end) for name in PROPERTIES}
        lo = first
        for entry, size in zip(self.deforming, sizes, strict=True):
            entry[1], entry[2] = lo, lo + size
            for name in PROPERTIES:
                props[name][:first] = self.props[name][:first]
                props[name][lo : lo + size] = self.constants[entry[0].index][name]
            self._place(entry[0], entry[3], t, lo, lo + size)
            lo += size
        self.props = props

    @property
    def x(self) -> np.ndarray:
        """The positions of boundary.npz's particles (the rest lattice for a deforming body) at
        the time of the last `move_to`: what the wetness map samples. The passes read `world`,
        the same array until a deforming body resamples."""
        pairs = list(zip(self.deforming, self.rest_samplings, strict=True))
        if all(np.array_equal(e[3].steps, r.steps) for e, r in pairs):
            return self.world
        parts = [self.world[: self.deforming[0][1]]]
        parts += [e[0].pose(self.t, r)[0] for e, r in pairs]
        return np.concatenate(parts)

    @property
    def count(self) -> int:
        """Boundary particles the passes see now."""
        return len(self.psi)

    @property
    def particles(self) -> BoundaryParticles:
        p = self.props
        return BoundaryParticles(
            self.world,
            self.psi,
            p["adhesion"],
            p["friction"],
            self.normal,
            self.v,
            p["wall_colour"],
            p["pinning"],
            p["contact_angle"],
        )

    def pairs(self, query: np.ndarray) -> Pairs:
        """Boundary neighbours within h of each query point: static ones, then moving ones."""
        static = neighbour_pairs(query, self.static_grid, self.h)
        if self.moving_grid is None:
            return static
        moving = neighbour_pairs(query, self.moving_grid, self.h)
        index = (self.boundary.n_static + self.moving_grid.order).astype(np.int32)
        return merged(static, moving, index)

    def max_speed(self, t0: float, t1: float) -> float:
        """An upper bound of any boundary particle's speed during [t0, t1] (the CFL bound)."""
        rigid = (
            m.max_speed(t0, t1, r) for (m, _, _), r in zip(self.bodies, self.reach, strict=True)
        )
        deform = (d.max_speed(t0, t1) for d, *_ in self.deforming)
        return max([*rigid, *deform], default=0.0)

    def poses(self, t: float) -> dict[str, dict]:
        """The pose of each moving boundary at t, by scene index (`boundary[i]`), for the cache:
        world = rotation @ x + translation."""
        out = {}
        for (motion, _, _), (i, _, _) in zip(self.bodies, self.boundary.moving, strict=True):
            pose = motion.pose(t)
            out[str(i)] = {
                "rotation": pose.rotation.tolist(),
                "translation": pose.translation.tolist(),
            }
        return out
