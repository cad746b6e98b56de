"""Mesh emitters: a watertight mesh whose volume fills with fluid at `rate` m^3/s.

The emitter's sites are the particle lattice's nodes inside its mesh (spacing s = 2r, anchored
at the mesh's lower corner like a mesh source, in the emitter's own space), taken once and posed
by its keyframes at each emission. Particle k is due at start + (k + 1/2) s^3 / rate (before
`end`), so the count due by t is rate (t - start) / s^3 rounded to the nearest whole particle.
At the end of a step the particles due are laid on the free sites, nearest the sites' middle
first (a fixed order, computed once in the emitter's own space): a site is free when no fluid
lies nearer than CLEAR spacings, no boundary particle nearer than boundary.WALL_GAP spacings and
it lies inside scene.domain. While the mesh is full the emitted count falls behind the due count
and catches up as fluid leaves. The count emitted is the emitter's phase (the checkpoint's
`emitted` entry); everything else is derived from the time and the fluid's positions, so a
resumed bake lays the same particles.

A new particle moves at the emitter's `velocity` plus the emitter's rigid velocity at its site.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from baker.boundary import WALL_GAP
from baker.errors import SceneError
from baker.motion import Motion
from baker.scene import MeshEmitter, Scene
from baker.sources import closed_mesh, mesh_lattice

# A site is taken while fluid lies nearer than this many spacings: fluid at rest sits one spacing
# apart, a few per cent closer under its own weight, so a whole spacing would refuse sites next
# to settled fluid; 0.9 keeps new particles no closer to old ones than resting fluid is, within
# a tenth.
CLEAR = 0.9


def due_by(start: float, end: float, interval: float, t: float) -> int:
    """How many items leave by t when item k leaves at start + (k + 1/2) interval and only
    before `end` (the layers of a disk, the particles of a mesh emitter)."""

    def leaves(k: int) -> bool:
        tk = start + (k + 0.5) * interval
        return tk <= t and tk < end

    last = min(t, end)
    if last < start + 0.5 * interval:
        return 0
    k = int(math.floor((last - start) / interval - 0.5)) + 1
    # Floor of a quotient may land one off: settle it on the exact rule.
    while k > 0 and not leaves(k - 1):
        k -= 1
    while leaves(k):
        k += 1
    return k


@dataclass(frozen=True)
class MeshInflow:
    """One mesh emitter, resolved."""

    sites: np.ndarray  # (P,3) m, lattice nodes inside the mesh (own space), in emission order
    motion: Motion | None  # None: the mesh is in the world
    velocity: np.ndarray  # (3,) m/s
    start: float  # s
    end: float  # s (inf: until the bake ends)
    interval: float  # s between particles, s^3 / rate
    spacing: float  # m

    def count_by(self, t: float) -> int:
        """Particles due by the end of a step ending at t."""
        return due_by(self.start, self.end, self.interval, t)

    def world_sites(self, t: float):
        """(sites in the world at t (P,3), the pose at t or None)."""
        if self.motion is None:
            return self.sites, None
        pose = self.motion.pose(t)
        return pose.apply(self.sites), pose

    def emit(
        self, done: int, t1: float, fluid: np.ndarray, walls: np.ndarray, domain
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Positions (N,3) and velocities (N,3) of the particles laid at the end of a step ending
        at t1 (on free sites, in site order, as many as are due), and the new count emitted."""
        want = self.count_by(t1) - done
        if want <= 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), done
        x, pose = self.world_sites(t1)
        free = np.all((x > domain[0]) & (x < domain[1]), axis=1)
        free &= _clear_of(x, fluid, CLEAR * self.spacing)
        free &= _clear_of(x, walls, WALL_GAP * self.spacing)
        take = np.flatnonzero(free)[:want]
        new = np.ascontiguousarray(x[take])
        v = np.broadcast_to(self.velocity, new.shape).copy()
        if self.motion is not None:
            v += self.motion.point_velocity(t1, new, pose)
        return new, v, done + len(take)


def _clear_of(x: np.ndarray, others: np.ndarray, gap: float) -> np.ndarray:
    """Which points of x have none of `others` nearer than gap (only those within gap of x's
    bounding box are put in the tree: the rest of the fluid cannot be that near)."""
    if not len(others) or not len(x):
        return np.ones(len(x), bool)
    lo, hi = x.min(axis=0) - gap, x.max(axis=0) + gap
    near = others[np.all((others >= lo) & (others <= hi), axis=1)]
    if not len(near):
        return np.ones(len(x), bool)
    dist, _ = cKDTree(near).query(x, distance_upper_bound=gap)
    return dist >= gap


def build_mesh_inflow(e: MeshEmitter, key: str, scene: Scene, scene_dir: Path) -> MeshInflow:
    """The emitter's sites; SceneError naming `key`.path for a mesh that is open or holds no
    lattice site, `key` for one with no site inside scene.domain where it starts."""
    mesh = closed_mesh(e.path, scene_dir, key, "an emitter's mesh")
    s = scene.spacing
    sites = mesh_lattice(mesh, s)
    if not len(sites):
        raise SceneError(
            None,
            f"{key}.path",
            f"{e.path} holds no node of the particle lattice (spacing {s:g} m): the mesh is "
            "thinner than a particle, so it can emit nothing",
        )
    middle = sites.mean(axis=0)
    sites = sites[np.argsort(np.linalg.norm(sites - middle, axis=1), kind="stable")]
    motion = Motion.from_keyframes(e.keyframe) if e.keyframe else None
    if motion is not None and not motion.moves:
        sites, motion = motion.pose(0.0).apply(sites), None  # one pose: place it once
    inflow = MeshInflow(
        sites=np.ascontiguousarray(sites),
        motion=motion,
        velocity=np.asarray(e.velocity, float),
        start=float(e.start),
        end=math.inf if e.end is None else float(e.end),
        interval=s * s * s / float(e.rate),
        spacing=s,
    )
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    x, _ = inflow.world_sites(inflow.start)
    if not np.all((x > lo) & (x < hi), axis=1).any():
        raise SceneError(
            None,
            key,
            f"the emitter's mesh ({e.path}) lies outside scene.domain (min "
            f"{list(scene.scene.domain.min)}, max {list(scene.scene.domain.max)}) when it starts",
        )
    return inflow


def particles_by(e: MeshEmitter, spacing: float, t: float) -> int:
    """Particles the emitter has laid by t if it is never full (the memory estimate's count)."""
    end = math.inf if e.end is None else float(e.end)
    return due_by(float(e.start), end, spacing**3 / float(e.rate), t)
