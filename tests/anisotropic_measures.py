"""A flat sheet and a resting drop of particles meshed against their exact surfaces, for
tests/test_anisotropic.py (which asserts on them) and bench/anisotropic.py (which prints them).

Lengths in metres at particle radius R; errors in units of R and degrees. The exact surfaces are
the particle volume's (count x (2r)^3, the volume meshing/surface.py's calibrations aim at): the
sheet's faces half a spacing beyond its two layers, the drop's sphere of the particles' volume.
"""

from __future__ import annotations

import time

import numpy as np

from meshing.surface import Settings, surface_from_particles

R = 0.05  # particle radius (m)
D = 2 * R  # lattice spacing
DX = R / 2  # the default voxel size
CENTRE = np.array([0.013, 0.031, 0.007])  # off the voxel grid, as a frame's liquid is
SHEET_COLUMNS = 20  # the sheet is 20 x 20 columns of two particles: 40 r on a side
SHEET_JITTER = 0.1  # spacings: a baked sheet is never on the lattice
# Only vertices this far (m) from the sheet's centre line are measured: its edges are more than
# the neighbourhood (2 h = 8 r) plus the kernel radius (4 r) from them.
SHEET_MEASURED = 4 * R
DROP_RADIUS = 12 * R


def sheet(seed: int = 0) -> np.ndarray:
    """Two lattice layers at z = +-r (the liquid two spacings thick: faces at z = +-2r),
    jittered by SHEET_JITTER spacings."""
    g = (np.arange(SHEET_COLUMNS) - (SHEET_COLUMNS - 1) / 2) * D
    p = np.stack(np.meshgrid(g, g, np.array([-R, R]), indexing="ij"), -1).reshape(-1, 3)
    p = p + np.random.default_rng(seed).uniform(-SHEET_JITTER * D, SHEET_JITTER * D, p.shape)
    return (p + CENTRE).astype(np.float32)


def drop() -> np.ndarray:
    """A resting drop: the lattice sites inside a sphere of DROP_RADIUS."""
    n = int(np.ceil(DROP_RADIUS / D)) + 1
    g = np.arange(-n, n + 1) * D
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return (p[np.linalg.norm(p, axis=1) < DROP_RADIUS] + CENTRE).astype(np.float32)


def _angles(normals: np.ndarray, exact: np.ndarray) -> np.ndarray:
    cos = (normals * exact).sum(1) / np.linalg.norm(normals, axis=1) / np.linalg.norm(exact, axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _summary(dist: np.ndarray, angle: np.ndarray, seconds: float, fs) -> dict:
    return {
        "distance_mean": float(dist.mean()),
        "distance_max": float(dist.max()),
        "normal_mean": float(angle.mean()),
        "normal_max": float(angle.max()),
        "seconds": seconds,
        "triangles": int(len(fs.faces)),
    }


def _mesh(p: np.ndarray, settings: Settings):
    t0 = time.perf_counter()
    fs = surface_from_particles(p, np.zeros_like(p), settings)
    return fs, time.perf_counter() - t0


def measure_sheet(settings: Settings, seed: int = 0) -> dict:
    """Distance (R) and normal (degrees) errors of the sheet's vertices near its centre."""
    fs, seconds = _mesh(sheet(seed), settings)
    v = fs.vertices - CENTRE
    inner = (np.abs(v[:, 0]) < SHEET_MEASURED) & (np.abs(v[:, 1]) < SHEET_MEASURED)
    v, n = v[inner], fs.normals[inner]
    dist = np.abs(np.abs(v[:, 2]) - 2 * R) / R
    exact = np.zeros_like(v)
    exact[:, 2] = np.sign(v[:, 2])
    return _summary(dist, _angles(n, exact), seconds, fs)


def measure_drop(settings: Settings) -> dict:
    """Distance (R) and normal (degrees) errors of every vertex of the drop, and its volume
    over the particle volume."""
    p = drop()
    exact_radius = (len(p) * D**3 * 3 / (4 * np.pi)) ** (1 / 3)
    fs, seconds = _mesh(p, settings)
    v = fs.vertices - CENTRE
    dist = np.abs(np.linalg.norm(v, axis=1) - exact_radius) / R
    out = _summary(dist, _angles(fs.normals, v), seconds, fs)
    out["volume_ratio"] = fs.stats["volume"] / (len(p) * D**3)
    return out


def settings(kernel: str) -> Settings:
    return Settings.default(R, DX, kernel=kernel)
