"""Inflow: disk nozzles that add fluid during the bake, one lattice layer at a time, and mesh
emitters (baker/mesh_emitters.py) that fill their volume at a rate.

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

A keyframed nozzle (baker/motion.py) has its center and normal in its own space. Layer k is laid
at the pose of its own time t_k and leaves with the nozzle's velocity there: speed along the
posed normal plus the rigid velocity of the nozzle at each node, carried on to the step's end. In
the nozzle's frame the layers are then one spacing apart as for a still nozzle; where the nozzle
turns or changes speed the fluid ahead of it need not keep out of the way, so a moving nozzle
leaves out any new particle that would lie nearer than CLEAN spacings to fluid (the clean rule),
and while it emits it moves at most time_step.cfl h a step (its speed counts in the CFL bound,
`max_speed`). The spout moves with it: its fluid moves at the flow speed along the normal plus
the nozzle's rigid velocity where it lies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from baker.errors import SceneError
from baker.mesh_emitters import MeshInflow, build_mesh_inflow, due_by, particles_by
from baker.motion import Motion, Pose
from baker.scene import DiskEmitter, MeshEmitter, Scene

# The clean rule of a moving nozzle: a new particle nearer than this many spacings to fluid is
# left out. A layer meets the one before it one spacing away; 3/4 lets the few per cent that
# turning and the fluid's own forces take off that gap through, and refuses overlaps.
CLEAN = 0.75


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
    """One disk emitter, resolved: where its layer's particles sit and when layers leave. For a
    moving nozzle `points`, `direction` and `center` are its pose at its start time; `motion`
    poses the own-space `local` (points, direction, center) at any time."""

    points: np.ndarray  # (P,3) m, the layer in the nozzle plane (world)
    direction: np.ndarray  # (3,) unit normal n
    speed: float  # m/s
    start: float  # s
    end: float  # s (inf: until the bake ends)
    interval: float  # s between layers, spacing / speed
    center: np.ndarray  # (3,) m
    spout: float  # m, how far ahead of the nozzle plane the fluid moves at the flow speed (h)
    reach: float  # m, the spout's radius: the outermost node plus half a spacing
    motion: Motion | None = None  # None: the nozzle stays where it is
    local: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # own-space points, n, center
    spacing: float = 0.0  # m

    def layer_time(self, k: int) -> float:
        return self.start + (k + 0.5) * self.interval

    def layers_by(self, t: float) -> int:
        """How many layers this nozzle has emitted by the end of a step ending at t."""
        return due_by(self.start, self.end, self.interval, t)

    def posed(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, Pose | None]:
        """(points, direction, center, pose) at time t; pose None for a still nozzle."""
        if self.motion is None or self.local is None:
            return self.points, self.direction, self.center, None
        pose = self.motion.pose(t)
        points, n, c = self.local
        return pose.apply(points), pose.rotation @ n, pose.apply(c[None])[0], pose

    def flow_velocity(self, t: float, x: np.ndarray) -> np.ndarray:
        """(N,3) velocity at t of fluid leaving this nozzle at x: speed along the normal plus
        the nozzle's rigid velocity at x."""
        _, n, _, pose = self.posed(t)
        v = np.broadcast_to(self.speed * n, x.shape)
        if pose is None:
            return v
        return v + self.motion.point_velocity(t, x, pose)

    def max_speed(self, t0: float, t1: float) -> float:
        """An upper bound of the speed of the nozzle's nodes during [t0, t1] while it emits (0
        outside its flow or when it does not move)."""
        if self.motion is None or self.local is None or t1 < self.start or t0 >= self.end:
            return 0.0
        reach = float(np.linalg.norm(self.local[0], axis=1).max())
        return self.motion.max_speed(t0, t1, reach)


Emitter = Nozzle | MeshInflow


def build_emitters(scene: Scene, scene_dir: Path) -> tuple[Emitter, ...]:
    """Every emitter of the scene, in order: a Nozzle for a disk, a MeshInflow for a mesh
    (whose file is read from scene_dir). SceneErrors name the emitter's key."""
    out: list[Emitter] = []
    for i, e in enumerate(scene.fluid.emitter):
        key = f"fluid.emitter[{i}]"
        if isinstance(e, MeshEmitter):
            out.append(build_mesh_inflow(e, key, scene, scene_dir))
        else:
            out.append(_checked_nozzle(e, key, scene))
    return tuple(out)


def build_nozzles(scene: Scene) -> tuple[Nozzle, ...]:
    """The scene's disk emitters (mesh emitters left out); a nozzle that does not lie inside
    scene.domain when it starts is a SceneError."""
    return tuple(
        _checked_nozzle(e, f"fluid.emitter[{i}]", scene)
        for i, e in enumerate(scene.fluid.emitter)
        if isinstance(e, DiskEmitter)
    )


def _checked_nozzle(e: DiskEmitter, key: str, scene: Scene) -> Nozzle:
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    nz = _nozzle(e, scene.spacing)
    if not np.all((nz.points > lo) & (nz.points < hi)):
        raise SceneError(
            None,
            f"{key}.center",
            f"the nozzle (centre {list(e.center)}, radius {e.radius}) does not lie inside "
            f"scene.domain (min {list(scene.scene.domain.min)}, max "
            f"{list(scene.scene.domain.max)})"
            + (" when it starts" if nz.motion is not None else ""),
        )
    return nz


def _nozzle(e: DiskEmitter, spacing: float) -> Nozzle:
    n, u, v = plane_basis(e.normal)
    off = disk_offsets(e.radius, spacing)
    center = np.asarray(e.center, float)
    points = center + off[:, :1] * u + off[:, 1:] * v
    motion = Motion.from_keyframes(e.keyframe) if e.keyframe else None
    local = None
    if motion is not None:
        local = (np.ascontiguousarray(points), n, center)
        pose = motion.pose(float(e.start) if motion.moves else 0.0)
        points, n, center = pose.apply(points), pose.rotation @ n, pose.apply(center[None])[0]
        if not motion.moves:  # one pose: place it once
            motion, local = None, None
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
        motion=motion,
        local=local,
        spacing=spacing,
    )


def in_spout(
    nozzles: tuple[Emitter, ...], x: np.ndarray, t: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Which particles are still in a nozzle's spout at time t (less than `spout` ahead of its
    plane, not behind it, within `reach` of its axis), and the velocity (N,3) the flow holds them
    at (zero for the others): the flow speed along the normal plus a moving nozzle's rigid
    velocity there. A particle in two spouts follows the first. Mesh emitters have no spout."""
    held = np.zeros(len(x), bool)
    velocity = np.zeros((len(x), 3))
    for nz in nozzles:
        if not isinstance(nz, Nozzle):
            continue
        _, n, c, _ = nz.posed(t)
        rel = x - c
        ahead = rel @ n
        side = rel - ahead[:, None] * n
        # A layer emitted at the step's end sits on the plane: allow rounding below it.
        inside = (ahead > -1e-9 * nz.spout) & (ahead < nz.spout)
        inside &= (side * side).sum(axis=1) <= nz.reach * nz.reach
        inside &= ~held
        held |= inside
        velocity[inside] = nz.flow_velocity(t, x[inside])
    return held, velocity


def max_speed(nozzles: tuple[Emitter, ...], t0: float, t1: float) -> float:
    """The fastest moving nozzle's node speed during [t0, t1] while it emits (the CFL bound
    keeps it within time_step.cfl h a step, for the clean rule); 0 when none moves."""
    return max((nz.max_speed(t0, t1) for nz in nozzles if isinstance(nz, Nozzle)), default=0.0)


@dataclass
class Emission:
    """What the emitters lay at the end of a step: positions (N,3), velocities (N,3), the index
    of the emitter (in fluid.emitter) of each particle (N,) and each emitter's new phase."""

    x: np.ndarray
    v: np.ndarray
    emitter: np.ndarray
    done: tuple[int, ...]


def emit(
    nozzles: tuple[Emitter, ...],
    layers: tuple[int, ...],
    t1: float,
    fluid: np.ndarray | None = None,
    walls: np.ndarray | None = None,
    domain=None,
) -> Emission:
    """What is due by the end of a step ending at t1, emitter by emitter: a nozzle's layers
    (oldest first, in offset order; a moving one's clean of the fluid), a mesh emitter's
    particles on its free sites. `fluid`, `walls`: the positions (N,3), (M,3) the clean rule and
    the free sites are checked against (the particles laid by earlier emitters in this call
    count as fluid); `domain`: (min, max), where a mesh emitter's sites must lie."""
    fluid = np.zeros((0, 3)) if fluid is None else fluid
    walls = np.zeros((0, 3)) if walls is None else walls
    parts, done = [], []
    for j, (nz, k0) in enumerate(zip(nozzles, layers, strict=True)):
        taken = np.concatenate([fluid, *(p[0] for p in parts)]) if parts else fluid
        if isinstance(nz, MeshInflow):
            x, v, k1 = nz.emit(k0, t1, taken, walls, domain)
        else:
            x, v, k1 = _layers(nz, k0, t1, taken)
        done.append(k1)
        if len(x):
            parts.append((x, v, np.full(len(x), j, np.int64)))
    if not parts:
        return Emission(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), tuple(done))
    x, v, which = (np.concatenate(a) for a in zip(*parts, strict=True))
    return Emission(x, v, which, tuple(done))


def _layers(
    nz: Nozzle, k0: int, t1: float, fluid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """A nozzle's layers k0.. due by t1, each laid at the pose of its own time and carried on to
    t1 at its velocity; a moving nozzle's particles nearer than CLEAN spacings to `fluid` (or to
    an earlier layer of this call) are left out."""
    k1 = nz.layers_by(t1)
    xs, vs = [], []
    for k in range(k0, k1):
        tk = nz.layer_time(k)
        if nz.motion is None:  # the still nozzle's arithmetic, bit for bit as before it moved
            xs.append(nz.points + nz.speed * (t1 - tk) * nz.direction)
            vs.append(np.broadcast_to(nz.speed * nz.direction, nz.points.shape))
            continue
        points, _, _, _ = nz.posed(tk)
        v = nz.flow_velocity(tk, points)
        xs.append(points + (t1 - tk) * v)
        vs.append(v)
    if not xs:
        return np.zeros((0, 3)), np.zeros((0, 3)), k1
    x, v = np.concatenate(xs), np.concatenate(vs)
    if nz.motion is not None:
        keep = _clean(x, fluid, CLEAN * nz.spacing)
        x, v = x[keep], v[keep]
    return np.ascontiguousarray(x), np.ascontiguousarray(v), k1


def _clean(x: np.ndarray, fluid: np.ndarray, gap: float) -> np.ndarray:
    """Which of the new particles x (in order) to keep: none nearer than gap to `fluid` or to a
    kept one before it."""
    lo, hi = x.min(axis=0) - gap, x.max(axis=0) + gap
    near = fluid[np.all((fluid >= lo) & (fluid <= hi), axis=1)] if len(fluid) else fluid
    keep = np.ones(len(x), bool)
    if len(near):
        dist, _ = cKDTree(near).query(x, distance_upper_bound=gap)
        keep = dist >= gap
    # Among themselves (layers of one call, a turning nozzle): the earlier particle stays.
    tree = cKDTree(x)
    for i, j in sorted(tree.query_pairs(gap)):
        if keep[i] and keep[j]:
            keep[j] = False
    return keep


def emitted_particles(scene: Scene) -> int:
    """How many particles the emitters add over the whole bake (for the memory estimate): a
    nozzle's every layer, a mesh emitter's count due if it never fills."""
    t_end = scene.frame_time(scene.scene.frames[1])
    disks = sum(len(nz.points) * nz.layers_by(t_end) for nz in build_nozzles(scene))
    meshes = sum(
        particles_by(e, scene.spacing, t_end)
        for e in scene.fluid.emitter
        if isinstance(e, MeshEmitter)
    )
    return disks + meshes
