"""Rigid motion of a boundary from its keyframes: pose and rigid velocity at any time.

A keyframe holds a time (s), a translation t (m) and a rotation as XYZ Euler angles in degrees,
Blender's default order: R = Rz Ry Rx (X applied first). A point x of the boundary's own space sits
at world = R x + t. Between two keys the translation goes linearly and the rotation by slerp (the
shorter arc: keys must be less than 180 degrees apart to turn the long way round, as the Blender
extension's one key per frame always is); before the first key and after the last one the pose
holds and the velocity is zero.

Within a segment between keys k and k+1 (times T_k, T_k+1) the origin moves at the constant
velocity u = (t_k+1 - t_k) / (T_k+1 - T_k) and the body turns at the constant angular velocity
omega = rotvec(R_k+1 R_k^T) / (T_k+1 - T_k), in world axes, so a world point p of the body moves at
v = u + omega x (p - t). Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def euler_xyz_quaternion(degrees) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of Blender's XYZ Euler rotation R = Rz Ry Rx."""
    hx, hy, hz = (math.radians(a) / 2.0 for a in degrees)
    qx = np.array([math.cos(hx), math.sin(hx), 0.0, 0.0])
    qy = np.array([math.cos(hy), 0.0, math.sin(hy), 0.0])
    qz = np.array([math.cos(hz), 0.0, 0.0, math.sin(hz)])
    return quat_mul(qz, quat_mul(qy, qx))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3,3) of a unit quaternion."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _relative(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """q1 q0^-1 on the shorter arc (w >= 0): the world-frame rotation taking pose 0 to pose 1."""
    conj = q0 * np.array([1.0, -1.0, -1.0, -1.0])
    d = quat_mul(q1, conj)
    return d if d[0] >= 0 else -d


def _rotvec(d: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of a unit quaternion with w >= 0."""
    s = float(np.linalg.norm(d[1:]))
    if s < 1e-15:
        return np.zeros(3)
    return d[1:] * (2.0 * math.atan2(s, min(float(d[0]), 1.0)) / s)


def _quat_exp(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-300:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], rotvec / angle * math.sin(angle / 2)])


@dataclass(frozen=True)
class Pose:
    rotation: np.ndarray  # (3,3)
    translation: np.ndarray  # (3,) m

    def apply(self, x: np.ndarray) -> np.ndarray:
        """World positions of object-space points x (N,3)."""
        return x @ self.rotation.T + self.translation

    def to_local(self, world: np.ndarray) -> np.ndarray:
        """Object-space positions of world points (N,3): R^T (p - t)."""
        return (world - self.translation) @ self.rotation


@dataclass(frozen=True)
class Motion:
    """Keyframed rigid motion; build it with `from_keyframes`."""

    times: np.ndarray  # (K,) s, strictly increasing
    translations: np.ndarray  # (K,3) m
    quaternions: np.ndarray  # (K,4) unit, (w, x, y, z)

    @classmethod
    def from_keyframes(cls, keyframes) -> Motion:
        """From scene keyframes (objects with time, translation, rotation_euler)."""
        times = np.array([k.time for k in keyframes], float)
        translations = np.array([k.translation for k in keyframes], float).reshape(-1, 3)
        quats = np.array([euler_xyz_quaternion(k.rotation_euler) for k in keyframes])
        return cls(times, translations, quats.reshape(-1, 4))

    @property
    def moves(self) -> bool:
        """Does the pose ever change (more than one key, and not all keys alike)?"""
        if len(self.times) < 2:
            return False
        q = self.quaternions
        same_rotation = np.abs(np.abs(q @ q[0]) - 1.0) < 1e-15
        same_place = np.all(self.translations == self.translations[0], axis=1)
        return not bool(np.all(same_rotation & same_place))

    def _segment(self, t: float) -> int:
        """k such that times[k] <= t < times[k+1]; -1 before the first key, K-1 from the last."""
        return int(np.searchsorted(self.times, t, side="right")) - 1

    def pose(self, t: float) -> Pose:
        k = self._segment(t)
        last = len(self.times) - 1
        if k < 0 or k >= last:
            i = 0 if k < 0 else last
            return Pose(quat_matrix(self.quaternions[i]), self.translations[i].copy())
        t0, t1 = self.times[k], self.times[k + 1]
        s = (t - t0) / (t1 - t0)
        tr = (1.0 - s) * self.translations[k] + s * self.translations[k + 1]
        q0 = self.quaternions[k]
        d = _relative(q0, self.quaternions[k + 1])
        q = quat_mul(_quat_exp(s * _rotvec(d)), q0)
        return Pose(quat_matrix(q), tr)

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(linear velocity of the origin dt/dt in m/s, angular velocity omega in rad/s, world
        axes) at time t; zero outside the keys. At a key the later segment's velocity."""
        k = self._segment(t)
        if k < 0 or k >= len(self.times) - 1:
            return np.zeros(3), np.zeros(3)
        span = self.times[k + 1] - self.times[k]
        linear = (self.translations[k + 1] - self.translations[k]) / span
        d = _relative(self.quaternions[k], self.quaternions[k + 1])
        return linear, _rotvec(d) / span

    def point_velocity(self, t: float, world: np.ndarray, pose: Pose | None = None) -> np.ndarray:
        """Rigid velocity (N,3) at time t of world points (N,3) that move with the body (`pose`:
        its pose at t, when the caller has it already)."""
        linear, omega = self.velocity(t)
        origin = (self.pose(t) if pose is None else pose).translation
        return linear + np.cross(omega, world - origin)

    def max_speed(self, t0: float, t1: float, reach: float) -> float:
        """An upper bound of the speed of any point within `reach` of the body's origin (object
        space) during [t0, t1]: max over the segments it overlaps of |dt/dt| + |omega| reach."""
        best = 0.0
        for k in range(len(self.times) - 1):
            if self.times[k + 1] <= t0 or self.times[k] > t1:
                continue
            linear, omega = self.velocity(float(self.times[k]))
            best = max(best, float(np.linalg.norm(linear) + np.linalg.norm(omega) * reach))
        return best


def matrix(rotation, translation) -> np.ndarray:
    """The 4x4 homogeneous transform (column vectors: world = M @ [x, 1]) of a pose."""
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def collider_transforms(scene: dict, frame_stats: dict, frames) -> dict[int, dict]:
    """Transforms of the scene's keyframed boundaries for an export, by boundary index: a moving
    one gets {"frames": {frame: 4x4}} from the poses the bake stored with each frame
    (frame_stats[key]["poses"][str(index)]; frames without them are left out), a boundary whose
    keys never change gets {"static": 4x4}. Boundaries without keys are absent (their meshes are
    in the world)."""
    from types import SimpleNamespace

    from baker.cache import frame_key

    out: dict[int, dict] = {}
    for i, b in enumerate(scene.get("boundary") or []):
        keys = b.get("keyframe") or []
        if not keys:
            continue
        motion = Motion.from_keyframes([SimpleNamespace(**k) for k in keys])
        if not motion.moves:
            pose = motion.pose(0.0)
            out[i] = {"static": matrix(pose.rotation, pose.translation)}
            continue
        samples = {}
        for frame in frames:
            pose = (frame_stats.get(frame_key(frame)) or {}).get("poses", {}).get(str(i))
            if pose is not None:
                samples[frame] = matrix(pose["rotation"], pose["translation"])
        out[i] = {"frames": samples}
    return out
