"""Every Numba pass equals its brute-force NumPy reference on a few hundred random particles."""

from __future__ import annotations

import numpy as np
import pytest
import reference_sph as ref

from baker import passes
from baker.grid import NeighbourGrid, NeighbourLists

H = 0.1
M = 0.125
RHO0 = 1000.0
DT = 0.002


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 0.4, (300, 3))
    xb = np.c_[rng.uniform(-0.05, 0.45, (200, 2)), np.full(200, -0.02)]
    grid = NeighbourGrid(x, H)
    x = grid.sorted_points  # the solver keeps fluid in cell order
    bgrid = NeighbourGrid(xb, H)
    xb = bgrid.sorted_points
    ff = NeighbourLists(x, grid, H)
    fb = NeighbourLists(x, bgrid, H)
    v = rng.normal(0, 0.5, x.shape)
    psi = rng.uniform(0.05, 0.2, len(xb))
    adh = rng.uniform(0, 3, len(xb))
    fric = rng.uniform(0, 0.02, len(xb))
    return dict(x=x, xb=xb, ff=ff, fb=fb, v=v, psi=psi, adh=adh, fric=fric)


def test_neighbour_lists_equal_all_pairs(setup):
    x, ff = setup["x"], setup["ff"]
    _, _, near = ref.pairs(x, x, H)
    for i in range(len(x)):
        got = set(ff.nbr[ff.start[i] : ff.start[i + 1]].tolist())
        assert got == set(np.flatnonzero(near[i]).tolist())
    g = ref.grad(x, x, H)
    for i in (0, 57, 299):
        for k in range(ff.start[i], ff.start[i + 1]):
            np.testing.assert_allclose(ff.grad[k], g[i, ff.nbr[k]], rtol=1e-12, atol=1e-9)


def test_density(setup):
    s = setup
    got = passes.density(
        s["x"], s["xb"], s["psi"], M, H, s["ff"].start, s["ff"].nbr, s["fb"].start, s["fb"].nbr
    )
    np.testing.assert_allclose(got, ref.density(s["x"], s["xb"], s["psi"], M, H), rtol=1e-12)


def _rho(s):
    return ref.density(s["x"], s["xb"], s["psi"], M, H) + 500.0  # keep densities sane


def test_normals_and_nonpressure(setup):
    s = setup
    ff, fb = s["ff"], s["fb"]
    rho = _rho(s)
    n = passes.surface_normals(rho, M, H, ff.start, ff.nbr, ff.grad)
    n_ref = ref.normals(s["x"], rho, M, H, H)
    np.testing.assert_allclose(n, n_ref, rtol=1e-10, atol=1e-12)
    args = (0.01, 1.5, 0.7, np.array([0.0, 0.0, -9.81]))
    got = passes.nonpressure_acceleration(
        s["x"],
        s["v"],
        rho,
        n,
        s["xb"],
        s["psi"],
        s["adh"],
        s["fric"],
        M,
        RHO0,
        H,
        *args,
        ff.start,
        ff.nbr,
        ff.grad,
        fb.start,
        fb.nbr,
        fb.grad,
    )
    want = ref.nonpressure(
        s["x"], s["v"], rho, n, s["xb"], s["psi"], s["adh"], s["fric"], M, RHO0, H, *args
    )
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_iisph_passes(setup):
    s = setup
    ff, fb, x, xb, psi = s["ff"], s["fb"], s["x"], s["xb"], s["psi"]
    rho = _rho(s)
    a = np.tile([0.0, 0.0, -9.81], (len(x), 1))
    v_adv, d_ii = passes.predict_advection(
        s["v"], a, rho, psi, M, DT, ff.start, ff.grad, fb.start, fb.nbr, fb.grad
    )
    rho_adv, a_ii = passes.predict_density(
        v_adv, d_ii, rho, psi, M, DT, ff.start, ff.nbr, ff.grad, fb.start, fb.nbr, fb.grad
    )
    r_v, r_d, r_rho, r_a = ref.iisph_setup(x, s["v"], a, rho, xb, psi, M, DT, H)
    np.testing.assert_allclose(v_adv, r_v, rtol=1e-12)
    np.testing.assert_allclose(d_ii, r_d, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rho_adv, r_rho, rtol=1e-10)
    np.testing.assert_allclose(a_ii, r_a, rtol=1e-9, atol=1e-15)

    p = np.random.default_rng(3).uniform(0, 2000, len(x))
    s_dij = passes.sum_dij_pj(p, rho, M, DT, ff.start, ff.nbr, ff.grad)
    np.testing.assert_allclose(s_dij, ref.dij_pj(p, rho, M, DT, x, H), rtol=1e-9, atol=1e-15)
    p_new, err = passes.pressure_jacobi(
        p,
        rho,
        rho_adv,
        a_ii,
        d_ii,
        s_dij,
        psi,
        M,
        RHO0,
        DT,
        0.5,
        ff.start,
        ff.nbr,
        ff.grad,
        fb.start,
        fb.nbr,
        fb.grad,
    )
    r_p, r_err = ref.jacobi(p, rho, rho_adv, a_ii, d_ii, s_dij, xb, psi, M, RHO0, DT, 0.5, x, H)
    np.testing.assert_allclose(p_new, r_p, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(err, r_err, rtol=1e-8, atol=1e-12)
    assert (p_new > 0).any() and (p_new == 0).any()  # both branches of the clamp exercised

    ap = passes.pressure_acceleration(
        p, rho, psi, M, ff.start, ff.nbr, ff.grad, fb.start, fb.nbr, fb.grad
    )
    np.testing.assert_allclose(ap, ref.pressure_acc(p, rho, xb, psi, M, x, H), rtol=1e-9, atol=1e-9)

    x_new, v_new = passes.integrate(x, v_adv, ap, DT)
    np.testing.assert_allclose(v_new, v_adv + DT * ap, rtol=1e-14)
    np.testing.assert_allclose(x_new, x + DT * v_new, rtol=1e-14)


def test_boundary_volume_sums():
    from baker.reference import cubic_w_np

    rng = np.random.default_rng(1)
    grid = NeighbourGrid(rng.uniform(0, 0.5, (250, 3)), H)
    pts = grid.sorted_points
    got = passes.boundary_volume_sums(pts, grid.cell_start, grid.origin, grid.dims, H)
    r = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    np.testing.assert_allclose(got, cubic_w_np(r, H).sum(1), rtol=1e-12)
