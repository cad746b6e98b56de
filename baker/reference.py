"""Plain NumPy forms of the kernels, for calibrations at set-up and as test references."""

from __future__ import annotations

import numpy as np


def cubic_w_np(r: np.ndarray, h: float) -> np.ndarray:
    q = np.asarray(r, float) / h
    sigma = 8.0 / (np.pi * h**3)
    inner = sigma * (6 * q**3 - 6 * q**2 + 1)
    outer = sigma * 2 * (1 - q) ** 3
    return np.where(q <= 0.5, inner, np.where(q <= 1.0, outer, 0.0))


def cubic_dwdr_np(r: np.ndarray, h: float) -> np.ndarray:
    """dW/dr of the cubic spline (0 beyond h)."""
    q = np.asarray(r, float) / h
    sigma = 8.0 / (np.pi * h**3)
    dwdq = np.where(
        q <= 0.5, sigma * (18 * q**2 - 12 * q), np.where(q <= 1, -6 * sigma * (1 - q) ** 2, 0)
    )
    return dwdq / h


def cubic_grad_np(xij: np.ndarray, h: float) -> np.ndarray:
    """grad W for difference vectors xij (K,3)."""
    r = np.linalg.norm(xij, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(r > 1e-12 * h, cubic_dwdr_np(r, h) / r, 0.0)
    return f[..., None] * xij


def cubic_d2wdr2_np(r: np.ndarray, h: float) -> np.ndarray:
    """d^2W/dr^2 of the cubic spline for 0 < r <= h."""
    q = np.asarray(r, float) / h
    sigma = 8.0 / (np.pi * h**3)
    return np.where(q <= 0.5, sigma * (36 * q - 12) / h**2, 12 * sigma * (1 - q) / h**2)


def cubic_hessian_np(x: np.ndarray, h: float) -> np.ndarray:
    """Hessians (K,3,3) of the cubic spline W at offsets x (K,3), 0 < |x| <= h."""
    r = np.linalg.norm(x, axis=1)
    d2 = cubic_d2wdr2_np(r, h)
    u = x / r[:, None]
    uu = u[:, :, None] * u[:, None, :]
    return d2[:, None, None] * uu + (cubic_dwdr_np(r, h) / r)[:, None, None] * (np.eye(3) - uu)


def cohesion_c_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, float)
    base = 32.0 / (np.pi * h**9)
    t = (h - r) ** 3 * r**3
    return np.where(
        (r > 0.5 * h) & (r <= h),
        base * t,
        np.where((r > 0) & (r <= 0.5 * h), base * (2 * t - h**6 / 64), 0.0),
    )


def cohesion_slope_np(r: np.ndarray, h: float) -> np.ndarray:
    """dC/dr of Akinci's cohesion spline (kernels.cohesion_c): > 0 below h/2, < 0 above."""
    r = np.asarray(r, float)
    slope = 3.0 * (h - r) ** 2 * r**2 * (h - 2.0 * r)  # d/dr of (h - r)^3 r^3
    base = 32.0 / (np.pi * h**9)
    inside = (r > 0) & (r <= h)
    return np.where(inside, np.where(r > 0.5 * h, base * slope, 2.0 * base * slope), 0.0)


def cohesion_density_c_np(r: np.ndarray, h: float) -> np.ndarray:
    """The density-slope cohesion spline (kernels.cohesion_density_c), (h / 24) |dW/dr|."""
    r = np.asarray(r, float)
    return np.where((r > 0) & (r <= h), -cubic_dwdr_np(r, h) * h / 24.0, 0.0)


def cohesion_density_slope_np(r: np.ndarray, h: float) -> np.ndarray:
    """d/dr of the density-slope cohesion spline: -(h / 24) d^2W/dr^2."""
    r = np.asarray(r, float)
    return np.where((r > 0) & (r <= h), -cubic_d2wdr2_np(r, h) * h / 24.0, 0.0)


COHESION_SPLINES = {
    "akinci2013": (cohesion_c_np, cohesion_slope_np),
    "density": (cohesion_density_c_np, cohesion_density_slope_np),
}


def lattice_offsets(spacing: float, radius: float) -> np.ndarray:
    """Offsets (K,3) of the cubic lattice nodes within `radius` of a node (the node included)."""
    n = int(np.ceil(radius / spacing))
    k = np.arange(-n, n + 1) * spacing
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    return g[np.linalg.norm(g, axis=1) <= radius]


def adhesion_g_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, float)
    val = 0.01 / h**5 * (-((r - 0.75 * h) ** 2) + h * h / 16)
    return np.where((r > 0.5 * h) & (r <= h), val, 0.0)


def lattice_weights(spacing: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The cubic lattice nodes within reach of a node at the origin (it included) and W of each."""
    n = int(np.ceil(h / spacing)) + 1
    k = np.arange(-n, n + 1) * spacing
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    return g, cubic_w_np(np.linalg.norm(g, axis=1), h)
