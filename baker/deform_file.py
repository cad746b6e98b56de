"""The vertex-animation file of a deforming obstacle (the file `boundary[].deform` names).

One .npz with three arrays, written by the Blender extension (one pose a frame of the evaluated
mesh) or by any script with `save`:

- `times`  (F,) float64, seconds, strictly increasing, F >= 1;
- `points` (F, V, 3) float32 or float64, metres: every vertex's world position at each time;
- `faces`  (T, 3) integers: the triangles over the V vertices, the same at every time
  (a deforming obstacle keeps its topology).

Between two times a vertex moves on the straight line from one pose to the next (the velocity is
constant over the interval); before the first time and after the last the pose holds. Plain NumPy
with no import from the solver, so the extension, the preview and USD export read it too.
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baker.limits import DEFORM_BYTES, NotReadable, open_regular

ARRAYS = ("times", "points", "faces")


class DeformFileError(ValueError):
    """A vertex-animation file that cannot be used; the message names the file and the array."""


@dataclass(frozen=True)
class VertexAnimation:
    times: np.ndarray  # (F,) s
    points: np.ndarray  # (F, V, 3) m, float64
    faces: np.ndarray  # (T, 3) int64

    def interval(self, t: float) -> tuple[int, float]:
        """(i, u): time t lies u of the way from times[i] to times[i + 1], u in [0, 1]; with one
        pose, or outside the times, the nearest pose holds (i = 0 or the last interval)."""
        n = len(self.times)
        if n == 1 or t <= self.times[0]:
            return 0, 0.0
        if t >= self.times[-1]:
            return n - 2, 1.0
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return i, float((t - self.times[i]) / (self.times[i + 1] - self.times[i]))

    def pose(self, t: float) -> np.ndarray:
        """(V, 3) vertex positions at time t."""
        if len(self.times) == 1:
            return self.points[0].copy()
        i, u = self.interval(t)
        return (1.0 - u) * self.points[i] + u * self.points[i + 1]

    def velocity(self, t: float) -> np.ndarray:
        """(V, 3) vertex velocities at time t: the interval's constant one, zero where the pose
        holds (before the first time, from the last on, or with one pose)."""
        if len(self.times) == 1 or t < self.times[0] or t >= self.times[-1]:
            return np.zeros_like(self.points[0])
        i, _ = self.interval(t)
        return (self.points[i + 1] - self.points[i]) / (self.times[i + 1] - self.times[i])


def save(path: str | Path, times, points, faces) -> None:
    """Write a vertex-animation file, checked as `load` checks it: a bad one is never written."""
    anim = _checked(Path(path), np.asarray(times), np.asarray(points), np.asarray(faces))
    with open(path, "wb") as f:
        np.savez(f, times=anim.times, points=anim.points, faces=anim.faces)


def load(path: str | Path) -> VertexAnimation:
    """The animation in `path`; DeformFileError naming the file and the problem otherwise."""
    path = Path(path)
    try:
        with open_regular(path, DEFORM_BYTES) as f, np.load(f, allow_pickle=False) as data:
            missing = [k for k in ARRAYS if k not in data.files]
            if missing:
                raise DeformFileError(
                    f"{path}: no array {missing[0]!r} (needs {', '.join(ARRAYS)})"
                )
            arrays = {k: data[k] for k in ARRAYS}
    except FileNotFoundError:
        raise DeformFileError(f"{path}: no such file") from None
    except (NotReadable, OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        if isinstance(e, DeformFileError):
            raise
        raise DeformFileError(f"{path}: not a readable .npz vertex animation ({e})") from None
    return _checked(path, arrays["times"], arrays["points"], arrays["faces"])


def _checked(path: Path, times: np.ndarray, points: np.ndarray, faces: np.ndarray):
    def bad(problem: str) -> DeformFileError:
        return DeformFileError(f"{path}: {problem}")

    if times.ndim != 1 or len(times) < 1 or times.dtype.kind not in "fiu":
        raise bad(f"times must be a 1-D array of seconds, got shape {times.shape}")
    if points.ndim != 3 or points.shape[0] != len(times) or points.shape[2] != 3:
        raise bad(
            f"points must have shape (len(times), V, 3) = ({len(times)}, V, 3), got {points.shape}"
        )
    if points.dtype.kind != "f":
        raise bad(f"points must be floats (metres), got {points.dtype}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 1 or faces.dtype.kind not in "iu":
        raise bad(f"faces must be a (T, 3) array of vertex indices, got shape {faces.shape}")
    times = times.astype(np.float64)
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise bad("times must be finite and strictly increasing")
    if not np.all(np.isfinite(points)):
        raise bad("points hold NaN or infinity")
    if faces.min() < 0 or faces.max() >= points.shape[1]:
        raise bad(f"faces index vertices outside 0..{points.shape[1] - 1}")
    return VertexAnimation(times, points.astype(np.float64), faces.astype(np.int64))
