"""Kernel properties: normalisation, symmetry and the shapes of the surface-tension splines."""

from __future__ import annotations

import numpy as np
from numba import njit

from baker.kernels import adhesion_g, cohesion_c, cubic_grad_factor, cubic_w
from baker.reference import adhesion_g_np, cohesion_c_np, cubic_grad_np, cubic_w_np

H = 0.2


@njit
def _eval(fn_id, r, h):
    out = np.empty_like(r)
    for i in range(r.size):
        if fn_id == 0:
            out[i] = cubic_w(r[i], h)
        elif fn_id == 1:
            out[i] = cohesion_c(r[i], h)
        elif fn_id == 2:
            out[i] = adhesion_g(r[i], h)
        else:
            out[i] = cubic_grad_factor(r[i], h) * r[i]
    return out


def test_cubic_spline_integrates_to_one():
    r = np.linspace(0, H, 200001)
    integral = np.trapz(4 * np.pi * r**2 * _eval(0, r, H), r)
    assert abs(integral - 1.0) < 1e-6
    assert _eval(0, np.array([H * 1.0001]), H)[0] == 0.0


def test_cubic_gradient_antisymmetric_and_matches_reference():
    rng = np.random.default_rng(0)
    d = rng.uniform(-H, H, (500, 3))
    np.testing.assert_allclose(cubic_grad_np(d, H), -cubic_grad_np(-d, H), rtol=0, atol=0)
    r = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(_eval(0, r, H), cubic_w_np(r, H), rtol=1e-13)
    # dW/dr from the Numba factor equals a finite difference of W
    rr = np.linspace(0.01 * H, 0.99 * H, 50)
    fd = (cubic_w_np(rr + 1e-7, H) - cubic_w_np(rr - 1e-7, H)) / 2e-7
    np.testing.assert_allclose(_eval(3, rr, H), fd, rtol=1e-5, atol=1e-3)


def test_cohesion_spline_shape():
    eps = 1e-9
    left = _eval(1, np.array([H / 2 - eps]), H)[0]
    right = _eval(1, np.array([H / 2 + eps]), H)[0]
    assert abs(left - right) < 1e-6 * abs(right)
    at0 = _eval(1, np.array([1e-12]), H)[0]
    assert abs(at0 - (-1 / (2 * np.pi * H**3))) < 1e-9
    assert _eval(1, np.array([0.05 * H]), H)[0] < 0  # repulsive near 0
    assert _eval(1, np.array([0.5 * H]), H)[0] > 0  # attractive near h/2
    assert _eval(1, np.array([H * 1.01]), H)[0] == 0
    r = np.linspace(0, 1.2 * H, 1000)
    np.testing.assert_allclose(_eval(1, r, H), cohesion_c_np(r, H), rtol=1e-12, atol=1e-12)


def test_adhesion_spline_shape():
    r = np.linspace(0, 1.2 * H, 2401)
    g = _eval(2, r, H)
    assert not np.isnan(g).any()
    assert _eval(2, np.array([H / 2]), H)[0] == 0
    assert abs(_eval(2, np.array([H]), H)[0]) < 1e-12
    assert abs(r[np.argmax(g)] - 0.75 * H) <= (r[1] - r[0])
    assert np.isclose(g.max(), 0.01 / H**5 * H**2 / 16)
    np.testing.assert_allclose(g, adhesion_g_np(r, H), rtol=1e-12, atol=1e-15)
