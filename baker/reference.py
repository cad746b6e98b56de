"""Plain NumPy forms of the kernels, for calibrations at set-up and as test references."""

from __future__ import annotations

import numpy as np


def cubic_w_np(r: np.ndarray, h: float) -> np.ndarray:
    q = np.asarray(r, float) / h
    sigma = 8.0 / (np.pi * h**3)
    inner = sigma * (6 * q**3 - 6 * q**2 + 1)
    outer = sigma * 2 * (1 - q) ** 3
    return np.where(q <= 0.5, inner, np.where(q <= 1.0, outer, 0.0))


def cubic_grad_np(xij: np.ndarray, h: float) -> np.ndarray:
    """grad W for difference vectors xij (K,3)."""
    r = np.linalg.norm(xij, axis=-1)
    q = r / h
    sigma = 8.0 / (np.pi * h**3)
    dwdq = np.where(
        q <= 0.5, sigma * (18 * q**2 - 12 * q), np.where(q <= 1, -6 * sigma * (1 - q) ** 2, 0)
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(r > 1e-12 * h, dwdq / (h * r), 0.0)
    return f[..., None] * xij


def cohesion_c_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, float)
    base = 32.0 / (np.pi * h**9)
    t = (h - r) ** 3 * r**3
    return np.where(
        (r > 0.5 * h) & (r <= h),
        base * t,
        np.where((r > 0) & (r <= 0.5 * h), base * (2 * t - h**6 / 64), 0.0),
    )


def adhesion_g_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, float)
    val = 0.01 / h**5 * (-((r - 0.75 * h) ** 2) + h * h / 16)
    return np.where((r > 0.5 * h) & (r <= h), val, 0.0)
