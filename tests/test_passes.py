"""Every Numba pass equals its brute-force NumPy reference on a few hundred random particles."""

from __future__ import annotations

import numpy as np
import pytest
import reference_sph as ref

from baker import passes
from baker.grid import NeighbourGrid, Neighbours, neighbour_pairs

H = 0.1
M = 0.125
RHO0 = 1000.0
DT = 0.002
CONST = ref.constants(M, RHO0, H)  # every term off; a test switches on what it checks


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 0.4, (300, 3))
    xb = np.c_[rng.uniform(-0.05, 0.45, (200, 2)), np.full(200, -0.02)]
    grid = NeighbourGrid(x, H)
    x = grid.sorted_points  # the solver keeps fluid in cell order
    bgrid = NeighbourGrid(xb, H)
    xb = bgrid.sorted_points
    nb = Neighbours(neighbour_pairs(x, grid, H), neighbour_pairs(x, bgrid, H))
    v = rng.normal(0, 0.5, x.shape)
    psi = rng.uniform(0.05, 0.2, len(xb))
    adh = rng.uniform(0, 3, len(xb))
    fric = rng.uniform(0, 0.02, len(xb))
    normal = np.tile([0.0, 0.0, 1.0], (len(xb), 1))
    angle = np.where(rng.uniform(0, 1, len(xb)) < 0.3, -1.0, rng.uniform(0.2, 3.0, len(xb)))
    hold = np.where(rng.uniform(0, 1, len(xb)) < 0.3, 0.0, rng.uniform(0, 0.05, len(xb)))
    vb = rng.normal(0, 0.1, xb.shape)
    none = np.zeros(len(xb))
    walls = passes.BoundaryParticles(
        xb, psi, adh, fric, normal, np.zeros_like(xb), none, none, none - 1
    )
    # Wetting solids, moving: what the wetting passes read (walls itself has no wetting).
    colour = rng.uniform(-1.0, 4.0, len(xb))
    wetting = walls._replace(v=vb, angle=angle, colour=colour, pinning=hold, adhesion=none)
    return dict(x=x, xb=xb, nb=nb, v=v, psi=psi, adh=adh, fric=fric, walls=walls, wetting=wetting)


def test_neighbour_lists_equal_all_pairs(setup):
    x, ff = setup["x"], setup["nb"].ff
    _, _, near = ref.pairs(x, x, H)
    for i in range(len(x)):
        got = set(ff.nbr[ff.start[i] : ff.start[i + 1]].tolist())
        assert got == set(np.flatnonzero(near[i]).tolist())
    g = ref.grad(x, x, H)
    for i in (0, 57, 299):
        for k in range(ff.start[i], ff.start[i + 1]):
            np.testing.assert_allclose(ff.grad[k], g[i, ff.nbr[k]], rtol=1e-12, atol=1e-9)


def test_lists_of_queries_on_every_side_of_the_grid():
    """Queries around a grid and beyond its cells on every side (the scan clips the 27 cells to
    the grid): the pairs of a brute-force search, in ascending index (cells in order)."""
    rng = np.random.default_rng(4)
    grid = NeighbourGrid(rng.uniform(0.1, 0.3, (200, 3)), H)
    query = rng.uniform(-0.1, 0.5, (1000, 3))
    got = neighbour_pairs(query, grid, H)
    _, _, near = ref.pairs(query, grid.sorted_points, H)
    g = ref.grad(query, grid.sorted_points, H)
    for i in range(len(query)):
        row = got.nbr[got.start[i] : got.start[i + 1]]
        assert row.tolist() == np.flatnonzero(near[i]).tolist()
        np.testing.assert_allclose(got.grad[got.start[i] : got.start[i + 1]], g[i, row], atol=1e-9)
    outside = np.any((query < grid.origin) | (query >= grid.origin + grid.dims * H), axis=1)
    counts = np.diff(got.start)
    # The grid is padded by a cell, so a query beyond it has no neighbour (and reads no cell).
    assert outside.sum() > 100 and not counts[outside].any() and (counts > 0).sum() > 100


def test_density(setup):
    s = setup
    got = passes.density(s["x"], s["walls"], CONST, s["nb"])
    np.testing.assert_allclose(got, ref.density(s["x"], s["xb"], s["psi"], M, H), rtol=1e-12)


def _rho(s):
    return ref.density(s["x"], s["xb"], s["psi"], M, H) + 500.0  # keep densities sane


def _normals(s, rho):
    return passes.surface_normals(rho, CONST, s["nb"])


def test_surface_normals(setup):
    rho = _rho(setup)
    n_ref = ref.normals(setup["x"], rho, M, H, H)
    np.testing.assert_allclose(_normals(setup, rho), n_ref, rtol=1e-10, atol=1e-12)


# One non-pressure term at a time through the real pass: the other coefficients are 0.
TERMS = {
    "viscosity": lambda s, rho, n: ref.viscosity(s["x"], s["v"], rho, M, H, 0.01),
    "cohesion": lambda s, rho, n: ref.cohesion(s["x"], rho, M, RHO0, H, 1.5),
    "cohesion_density": lambda s, rho, n: ref.cohesion(s["x"], rho, M, RHO0, H, 1.2, "density"),
    "curvature": lambda s, rho, n: ref.curvature(s["x"], rho, n, RHO0, H, 0.7),
    "friction": lambda s, rho, n: ref.friction(
        s["x"], s["v"], s["xb"], s["psi"], s["fric"], RHO0, H
    ),
    "adhesion": lambda s, rho, n: ref.adhesion(s["x"], s["xb"], s["psi"], s["adh"], H),
}


def _nonpressure(s, rho, n, nu, coh, curv, walls, gravity=(0.0, 0.0, 0.0), coh_density=0.0):
    """The pass with cohesion `coh` on Akinci's spline, or `coh_density` on the density spline."""
    assert not (coh and coh_density)
    const = CONST._replace(
        nu=nu, cohesion=coh or coh_density, curvature=curv, density_spline=coh_density != 0.0,
        gravity=gravity,
    )  # fmt: skip
    return passes.nonpressure_acceleration(s["x"], s["v"], rho, n, walls, const, s["nb"])


@pytest.mark.parametrize("term", sorted(TERMS))
def test_each_nonpressure_term_alone(setup, term):
    s = setup
    rho = _rho(s)
    n = _normals(s, rho)
    zero = np.zeros(len(s["xb"]))
    walls = s["walls"]._replace(
        adhesion=s["adh"] if term == "adhesion" else zero,
        friction=s["fric"] if term == "friction" else zero,
    )
    got = _nonpressure(
        s,
        rho,
        n,
        0.01 if term == "viscosity" else 0.0,
        1.5 if term == "cohesion" else 0.0,
        0.7 if term == "curvature" else 0.0,
        walls,
        coh_density=1.2 if term == "cohesion_density" else 0.0,
    )
    want = TERMS[term](s, rho, n)
    assert np.abs(want).max() > 1e-3  # the term acts on this setup
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_nonpressure_all_terms(setup):
    s = setup
    rho = _rho(s)
    n = _normals(s, rho)
    args = (0.01, 1.5, 0.7)
    got = _nonpressure(s, rho, n, *args, s["walls"], gravity=(0.0, 0.0, -9.81))
    want = ref.nonpressure(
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
        [0.0, 0.0, -9.81],
    )
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def _pair(rng, lo, hi):
    """Two particles at a random distance in (lo h, hi h), random direction and velocities."""
    u = rng.normal(size=3)
    xi = rng.uniform(0, 1, 3)
    xj = xi - rng.uniform(lo, hi) * H * u / np.linalg.norm(u)
    return xi, xj, rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3)


def test_pair_functions_equal_their_formulas():
    """Each pair function against the all-pairs NumPy formula on two particles (row 0: j on i)."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        xi, xj, vi, vj = _pair(rng, 0.05, 1.0)
        x, v = np.array([xi, xj]), np.array([vi, vj])
        xij, vij = tuple(xi - xj), tuple(vi - vj)
        r = float(np.linalg.norm(xi - xj))
        rho = rng.uniform(900, 1100, 2)
        n = rng.normal(0, 1, (2, 3))
        grad = tuple(ref.grad(x, x, H)[0, 1])
        k_ij = 2 * RHO0 / rho.sum()
        psi, nu_b, gamma = rng.uniform(0.05, 0.2), rng.uniform(0.001, 0.02), rng.uniform(0.1, 3)
        checks = [
            (
                passes.viscosity_standard_sph(0.01, 2 * M / rho.sum(), xij, vij, grad, H),
                ref.viscosity(x, v, rho, M, H, 0.01)[0],
            ),
            (
                passes.cohesion_akinci2013(1.5, k_ij, M, xij, r, H),
                ref.cohesion(x, rho, M, RHO0, H, 1.5)[0],
            ),
            (
                passes.cohesion_density_slope(1.2, k_ij, M, xij, r, H),
                ref.cohesion(x, rho, M, RHO0, H, 1.2, "density")[0],
            ),
            (
                passes.curvature_akinci2013(0.7, k_ij, tuple(n[0]), tuple(n[1])),
                ref.curvature(x, rho, n, RHO0, H, 0.7)[0],
            ),
            (
                passes.friction_standard_sph(nu_b, psi, RHO0, xij, tuple(vi), grad, H),
                ref.friction(x[:1], v[:1], x[1:], np.array([psi]), np.array([nu_b]), RHO0, H)[0],
            ),
            (
                passes.adhesion_liu(gamma, psi, xij, r, H),
                ref.adhesion(x[:1], x[1:], np.array([psi]), np.array([gamma]), H)[0],
            ),
        ]
        for got, want in checks:
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_pair_terms_act_as_their_papers_say():
    """Cohesion repels below and attracts above its zero; adhesion only acts beyond h/2 and
    attracts; viscosity is antisymmetric in the pair, so it conserves momentum."""
    u = np.array([0.6, 0.0, 0.8])  # x_ij direction, |u| = 1
    # C(r) = 0 at r = 0.276 h: 2 (h - r)^3 r^3 = h^6 / 64.
    for q, sign in ((0.1, 1.0), (0.25, 1.0), (0.3, -1.0), (0.7, -1.0), (0.9, -1.0)):
        a = np.array(passes.cohesion_akinci2013(1.0, 1.0, M, tuple(q * H * u), q * H, H))
        assert np.sign(a @ u) == sign, q  # + pushes i away from j
    for q in (0.1, 0.3, 0.5, 0.7, 0.95):  # the density spline attracts everywhere
        a = np.array(passes.cohesion_density_slope(1.0, 1.0, M, tuple(q * H * u), q * H, H))
        assert a @ u < 0, q
    at_half = [
        passes.cohesion_density_slope(1.0, 1.0, M, tuple(0.5 * H * u), 0.5 * H, H),
        passes.cohesion_akinci2013(1.0, 1.0, M, tuple(0.5 * H * u), 0.5 * H, H),
    ]
    np.testing.assert_allclose(*at_half, rtol=1e-12)  # the two splines meet at h / 2
    assert passes.adhesion_liu(1.0, 0.1, tuple(0.4 * H * u), 0.4 * H, H) == (0.0, 0.0, 0.0)
    a = np.array(passes.adhesion_liu(1.0, 0.1, tuple(0.75 * H * u), 0.75 * H, H))
    assert a @ u < 0  # towards the boundary particle
    rng = np.random.default_rng(5)
    xi, xj, vi, vj = _pair(rng, 0.1, 0.9)
    g = tuple(ref.grad(np.array([xi, xj]), np.array([xi, xj]), H)[0, 1])
    a_ij = passes.viscosity_standard_sph(0.01, 1e-4, tuple(xi - xj), tuple(vi - vj), g, H)
    a_ji = passes.viscosity_standard_sph(
        0.01, 1e-4, tuple(xj - xi), tuple(vj - vi), tuple(-np.array(g)), H
    )
    np.testing.assert_allclose(a_ij, -np.array(a_ji), rtol=1e-14)


def test_iisph_passes(setup):
    s = setup
    nb, walls, x, xb, psi = s["nb"], s["walls"], s["x"], s["xb"], s["psi"]
    rho = _rho(s)
    a = np.tile([0.0, 0.0, -9.81], (len(x), 1))
    v_adv, d_ii, grad_sum, grad_sq = passes.predict_advection(s["v"], a, rho, walls, CONST, DT, nb)
    rho_adv, a_ii = passes.predict_density(v_adv, d_ii, rho, walls, CONST, DT, nb)
    r_v, r_d, r_rho, r_a = ref.iisph_setup(x, s["v"], a, rho, xb, psi, M, DT, H)
    np.testing.assert_allclose(v_adv, r_v, rtol=1e-12)
    np.testing.assert_allclose(d_ii, r_d, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rho_adv, r_rho, rtol=1e-10)
    np.testing.assert_allclose(a_ii, r_a, rtol=1e-9, atol=1e-15)
    g, gb = ref.grad(x, x, H), ref.grad(x, xb, H)
    np.testing.assert_allclose(
        grad_sum, (M * g).sum(1) + (psi[None, :, None] * gb).sum(1), rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(grad_sq, (g**2).sum((1, 2)), rtol=1e-12)

    p = np.random.default_rng(3).uniform(0, 2000, len(x))
    s_dij, c = passes.sum_dij_pj(M * p / rho**2, p, d_ii, DT, nb)
    np.testing.assert_allclose(s_dij, ref.dij_pj(p, rho, M, DT, x, H), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(c, d_ii * p[:, None] + s_dij, rtol=1e-12)
    # The regrouped Jacobi sum against Ihmsen's per-pair form in the NumPy reference.
    system = passes.PressureSystem(rho, rho_adv, a_ii, grad_sum, grad_sq)
    omega = 0.7  # not the default 0.5: the pass reads it from its constants
    p_new, err = passes.pressure_jacobi(
        p, s_dij, c, system, CONST._replace(relaxation=omega), DT, nb
    )
    r_p, r_err = ref.jacobi(p, rho, rho_adv, a_ii, d_ii, s_dij, xb, psi, M, RHO0, DT, omega, x, H)
    np.testing.assert_allclose(p_new, r_p, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(err, r_err, rtol=1e-8, atol=1e-12)
    assert (p_new > 0).any() and (p_new == 0).any()  # both branches of the clamp exercised

    ap = passes.pressure_acceleration(p, rho, walls, CONST, nb)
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


def test_density_spline_cohesion_is_a_uniform_negative_pressure(setup):
    """Why sigma uses the density spline: at rest density its pair force is, particle by
    particle, the pressure force of the uniform pressure -delta h rho0^2 / 48, which the pressure
    solve cancels by raising p, so in the bulk it adds no shear stiffness (Akinci's spline is
    not of this form: its forces differ from every uniform pressure's)."""
    s = setup
    rho = np.full(len(s["x"]), RHO0)
    walls = s["walls"]._replace(psi=np.zeros(len(s["xb"])))
    zero = np.zeros(len(s["xb"]))
    walls = walls._replace(adhesion=zero, friction=zero)
    n = np.zeros_like(s["x"])
    delta = 1.3
    got = _nonpressure(s, rho, n, 0.0, 0.0, 0.0, walls, coh_density=delta)
    p = np.full(len(s["x"]), -delta * H * RHO0**2 / 48)
    want = passes.pressure_acceleration(p, rho, walls, CONST, s["nb"])
    assert np.abs(want).max() > 1e-3
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    akinci = _nonpressure(s, rho, n, 0.0, delta, 0.0, walls)
    best = (akinci * want).sum() / (want * want).sum()  # the closest uniform pressure's forces
    assert np.abs(akinci - best * want).max() > 0.1 * np.abs(akinci).max()


def test_wetting_passes(setup):
    """The wetting passes (baker/wetting.py) against their NumPy forms, on solids with and
    without contact angles, moving, with normals given and (open meshes) not."""
    s = setup
    bnd, x, xb, nb = s["wetting"], s["x"], s["xb"], s["nb"]
    rng = np.random.default_rng(3)
    bnd = bnd._replace(normal=np.where(rng.uniform(0, 1, (len(xb), 1)) < 0.5, bnd.normal, 0.0))
    rho = _rho(s)
    got = passes.wall_normal_share(rho, bnd, CONST, nb)
    want = ref.wall_normal_share(x, xb, bnd.psi, bnd.colour, bnd.angle, H, RHO0, H)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    near, wall, first = passes.wall_layer(x, bnd, CONST, nb)
    r_near, r_wall, r_first = ref.wall_layer(x, xb, bnd.psi, bnd.normal, bnd.angle, H)
    np.testing.assert_array_equal(near, r_near)
    np.testing.assert_array_equal(first, r_first)
    np.testing.assert_allclose(wall, r_wall, rtol=1e-10, atol=1e-12)
    assert first.sum() > 20 and (near >= 0).sum() > first.sum()  # the cases are there
    const = CONST._replace(line_area=3e-4)
    line = passes.contact_line(rho, first, wall, const, nb)
    np.testing.assert_allclose(
        line, ref.contact_line(x, rho, first, wall, M, H, 3e-4), rtol=1e-10, atol=1e-14
    )
    layer = passes.WallLayer(near, first, wall, line)
    slip, cap, held = passes.wall_slip(x, s["v"], layer, bnd, const, nb)
    want = ref.wall_slip(x, s["v"], near, first, wall, line, xb, bnd.psi, bnd.v, bnd.pinning, H)
    np.testing.assert_allclose(slip, want[0], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(cap, want[1], rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(held, want[2])
    assert 0 < held.sum() < first.sum()  # some on pinning solids, some not
    const = const._replace(sheet_sigma=0.072, upper_colour=0.15, sheet_line_tension=2e7)
    force, wsum = passes.thin_sheet_edge(x, rho, layer, bnd, const, nb)
    r_force, r_wsum = ref.thin_sheet_edge(
        x, rho, first, near, wall, bnd.angle, M, H, 0.072, 0.15, 2e7
    )
    np.testing.assert_allclose(wsum, r_wsum, rtol=1e-10)
    np.testing.assert_allclose(force, r_force, rtol=1e-9, atol=1e-12 * np.abs(r_force).max())
    assert np.abs(force).max() > 0  # some of the first layer is thin
    a = passes.sheet_edge_share(x, force, wsum, const, nb)
    np.testing.assert_allclose(
        a, ref.sheet_edge_share(x, force, wsum, M, H), rtol=1e-9, atol=1e-12 * np.abs(a).max()
    )
    # The shares of each force sum to it: the sheet's tension moves no momentum in or out.
    np.testing.assert_allclose(M * a.sum(0), force.sum(0), atol=1e-9 * np.abs(force).sum())
