"""Inflow: disk nozzles that add fluid during the bake, one lattice layer at a time.

A disk emitter (scene `[[fluid.emitter]]`) is a round nozzle of radius R at `center` whose normal
n is the flow direction, at speed v. Its flow is cut into slabs one spacing s = 2r thick, each one
layer of particles on a square lattice in the nozzle's plane: the whole rings of nodes whose count
is nearest pi R^2 / s^2. Layer k leaves at t_k = start + (k + 1/2) s / v and, emitted at the end of
a step ending at t1, is placed v (t1 - t_k) ahead of the nozzle, so consecutive layers are one
spacing apart whatever the steps. The fluid less than h ahead of the nozzle is the spout's: it
moves at the flow speed exactly (`in_spout`), which is what holds a pendant drop (unlike a real
tap's, the spout's last h lies outside the nozzle plane). The phase (layers emitted) is an integer
the checkpoint stores, and new particles get ids after every id given. docs/moving.md ("Emitters")
has the measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baker.errors import SceneError
from baker.scene import DiskEmitter, Scene


def disk_offsets(radius: float, spacing: float) -> np.ndarray:
    """In-plane lattice offsets (P,2) in units of m: whole rings, count nearest pi R^2 / s^2."""
    n = int(math.ceil(radius / spacing)) + 2
    a = np.arange(-n, n + 1)
    ij = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
    d2 = (ij**2).sum(axis=1)
    rings = np.unique(d2)
    counts = np.array([(d2 <= r).sum() for r in rings])
    target = math.pi * radius**2 / spacing**2
    # The first ring count nearest the target (ties: the smaller nozzle).
    best = rings[int(np.argmin(np.abs(counts - target)))]
    keep = ij[d2 <= best]
    # Fixed order: by ring, then by angle, so ids follow the same pattern in every layer.
    order = np.lexsort((np.arctan2(keep[:, 1], keep[:, 0]), (keep**2).sum(axis=1)))
    return keep[order].astype(float) * spacing


def plane_basis(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal n and two unit vectors u, v with (u, v, n) right-handed; u is the world axis
    least aligned with n, made orthogonal to it (the first such axis in a tie)."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    u = e - (e @ n) * n
    u /= np.linalg.norm(u)
    return n, u, np.cross(n, u)


@dataclass(frozen=True)
class Nozzle:
    """One disk emitter, resolved: where its layer's particles sit and when layers leave."""

    points: np.ndarray  # (P,3) m, the layer in the nozzle plane (world)
    direction: np.ndarray  # (3,) unit normal n
    speed: float  # m/s
    start: float  # s
    end: float  # s (inf: until the bake ends)
    interval: float  # s between layers, spacing / speed
    center: np.ndarray  # (3,) m
    spout: float  # m, how far ahead of the nozzle plane the fluid moves at the flow speed (h)
    reach: float  # m, the spout's radius: the outermost node plus half a spacing

    def layer_time(self, k: int) -> float:
        return self.start + (k + 0.5) * self.interval

    def layers_by(self, t: float) -> int:
        """How many layers this nozzle has emitted by the end of a step ending at t."""
        last = min(t, self.end)
        if last < self.layer_time(0):
            return 0
        k = int(math.floor((last - self.start) / self.interval - 0.5)) + 1
        # Floor of a quotient may land one off: settle it on the exact rule t_k <= t, t_k < end.
        while k > 0 and not self._emits(k - 1, t):
            k -= 1
        while self._emits(k, t):
            k += 1
        return k

    def _emits(self, k: int, t: float) -> bool:
        tk = self.layer_time(k)
        return tk <= t and tk < self.end


def build_nozzles(scene: Scene) -> tuple[Nozzle, ...]:
    """The scene's emitters; a nozzle that does not lie inside scene.domain is a SceneError."""
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    out = []
    for i, e in enumerate(scene.fluid.emitter):
        out.append(_nozzle(e, scene.spacing))
        if not np.all((out[-1].points > lo) & (out[-1].points < hi)):
            raise SceneError(
                None,
                f"fluid.emitter[{i}].center",
                f"the nozzle (centre {list(e.center)}, radius {e.radius}) does not lie inside "
                f"scene.domain (min {list(scene.scene.domain.min)}, max "
                f"{list(scene.scene.domain.max)})",
            )
    return tuple(out)


def _nozzle(e: DiskEmitter, spacing: float) -> Nozzle:
    n, u, v = plane_basis(e.normal)
    off = disk_offsets(e.radius, spacing)
    center = np.asarray(e.center, float)
    points = center + off[:, :1] * u + off[:, 1:] * v
    return Nozzle(
        points=np.ascontiguousarray(points),
        direction=n,
        speed=float(e.speed),
        start=float(e.start),
        end=math.inf if e.end is None else float(e.end),
        interval=spacing / float(e.speed),
        center=center,
        spout=2.0 * spacing,  # the support h = 4r
        reach=float(np.sqrt((off**2).sum(axis=1)).max()) + 0.5 * spacing,
    )


def in_spout(nozzles: tuple[Nozzle, ...], x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which particles are still in a nozzle's spout (less than `spout` ahead of its plane, not
    behind it, within `reach` of its axis), and the velocity (N,3) the flow holds them at (zero
    for the others). A particle in two spouts follows the first."""
    held = np.zeros(len(x), bool)
    velocity = np.zeros((len(x), 3))
    for nz in nozzles:
        rel = x - nz.center
        ahead = rel @ nz.direction
        side = rel - ahead[:, None] * nz.direction
        # A layer emitted at the step's end sits on the plane: allow rounding below it.
        inside = (ahead > -1e-9 * nz.spout) & (ahead < nz.spout)
        inside &= (side * side).sum(axis=1) <= nz.reach * nz.reach
        inside &= ~held
        held |= inside
        velocity[inside] = nz.speed * nz.direction
    return held, velocity


def emit(
    nozzles: tuple[Nozzle, ...], layers: tuple[int, ...], t1: float
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Layers due by the end of a step ending at t1: positions (N,3), velocities (N,3) and the new
    layer counts. Nozzle by nozzle, then layer by layer (oldest first), in offset order."""
    xs, vs, done = [], [], []
    for nz, k0 in zip(nozzles, layers, strict=True):
        k1 = nz.layers_by(t1)
        for k in range(k0, k1):
            ahead = nz.speed * (t1 - nz.layer_time(k))
            xs.append(nz.points + ahead * nz.direction)
            vs.append(np.broadcast_to(nz.speed * nz.direction, nz.points.shape))
        done.append(k1)
    if not xs:
        return np.zeros((0, 3)), np.zeros((0, 3)), tuple(done)
    return np.concatenate(xs), np.concatenate(vs), tuple(done)


def emitted_particles(scene: Scene) -> int:
    """How many particles the emitters add over the whole bake (for the memory estimate)."""
    t_end = scene.frame_time(scene.scene.frames[1])
    return sum(len(nz.points) * nz.layers_by(t_end) for nz in build_nozzles(scene))
