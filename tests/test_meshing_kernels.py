"""Each Numba pass of meshing/sdf.py, meshing/band.py and meshing/smooth.py against its plain
NumPy version (tests/reference_meshing.py) on a few hundred particles."""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest
import reference_meshing as ref

from meshing import anisotropic, band, sdf

DX = 0.025
R_KERNEL = 8.0  # voxels (4 r at r = 0.05, dx = r / 2)
RBAR = 2.36  # voxels
CLAMP = 0.999 * 3 * DX
ZB = sdf.ZbConstants(radius_v=R_KERNEL, rbar_v=RBAR, dx=DX, clamp=CLAMP, reach=1)


@pytest.fixture(scope="module")
def blob():
    """~300 particles: a jittered lattice blob (spacing 2r) with a few strays, and velocities."""
    rng = np.random.default_rng(7)
    g = np.arange(-3, 4) * 0.1
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    p = p[np.linalg.norm(p, axis=1) < 0.33]
    p = p + rng.uniform(-0.02, 0.02, p.shape) + (0.31, -0.17, 0.52)
    strays = rng.uniform(-0.6, 0.6, (12, 3)) + (0.31, -0.17, 0.52)
    pos = np.concatenate([p, strays]).astype(np.float32)
    vel = rng.normal(size=pos.shape).astype(np.float32)
    bins = sdf.ParticleBins(pos, DX)
    return pos, vel, bins


def _occ(bins):
    return bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos


def _zb(bins, vel, keys):
    vs = np.ascontiguousarray(vel[bins.order], dtype=np.float64)
    return sdf.zb_bricks(keys, _occ(bins), vs, ZB)


@pytest.fixture(scope="module")
def surface_bricks(blob):
    """The blob's bricks with a sign change near them, Zhu-Bridson's phi on them, and every
    third one left out, so that missing neighbours are exercised."""
    pos, vel, bins = blob
    cand = bins.candidate_bricks(1)
    phi, _, flags = _zb(bins, vel, cand)
    keep = sdf.band_bricks(cand, flags)
    return cand[keep][::3], np.ascontiguousarray(phi[keep][::3])


def _voxels(keys):
    """Voxel-centre coordinates (M*512, 3) of bricks, in the kernels' (i, j, k) order."""
    b = sdf.unpack_keys(keys) * sdf.BRICK
    r = np.arange(sdf.BRICK)
    local = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    return (b[:, None, :] + local[None]).reshape(-1, 3).astype(np.float64)


def test_keys_round_trip_and_order():
    b = np.array([[0, 0, 0], [-5, 3, 1], [1000, -1000, 7], [-1, -1, -1], [0, 0, 1]])
    keys = sdf.pack_keys(b)
    assert np.array_equal(sdf.unpack_keys(keys), b)
    lex = np.lexsort((b[:, 2], b[:, 1], b[:, 0]))
    assert np.array_equal(np.argsort(keys), lex)


def test_bins_sorted_and_candidates(blob):
    pos, _, bins = blob
    assert len(bins.pos) == len(pos)
    assert np.allclose(bins.pos * DX, pos[bins.order], atol=1e-6)
    key_of = sdf.pack_keys(np.floor(bins.pos / sdf.BRICK).astype(np.int64))
    assert np.all(np.diff(key_of) >= 0)
    for k, s, c in zip(bins.occ_keys, bins.occ_start, bins.occ_count, strict=True):
        assert np.all(key_of[s : s + c] == k)
    cand = bins.candidate_bricks(1)
    occ = {tuple(x) for x in sdf.unpack_keys(bins.occ_keys)}
    expect = {
        (a + i, b + j, c + k)
        for (a, b, c) in occ
        for i, j, k in itertools.product((-1, 0, 1), repeat=3)
    }
    assert {tuple(x) for x in sdf.unpack_keys(cand)} == expect
    assert np.all(np.diff(cand) > 0)
    two = {
        (a + i, b + j, c + k)
        for (a, b, c) in occ
        for i, j, k in itertools.product(range(-2, 3), repeat=3)
    }
    assert {tuple(x) for x in sdf.unpack_keys(bins.candidate_bricks(2))} == two


def test_zb_bricks_matches_reference(blob):
    pos, vel, bins = blob
    cand = bins.candidate_bricks(1)
    rng = np.random.default_rng(1)
    pick = np.sort(rng.choice(len(cand), size=min(24, len(cand)), replace=False))
    keys = cand[pick]
    phi, mean, flags = _zb(bins, vel, keys)
    x = _voxels(keys)
    pv = pos.astype(np.float64) / DX
    expect = ref.zb_reference(x, pv, R_KERNEL, RBAR) * DX
    expect = np.clip(np.where(np.isfinite(expect), expect, CLAMP), -CLAMP, CLAMP)
    assert np.abs(phi.reshape(-1) - expect).max() < 1e-5
    assert (expect < 0).any() and (expect > 0).any()
    mref = ref.shepard_reference(x, pv, vel.astype(np.float64), R_KERNEL)
    raw = ref.zb_reference(x, pv, R_KERNEL, RBAR) * DX
    reached = np.isfinite(raw)  # the mean wherever a particle's kernel reaches
    assert reached.sum() > 1000 and (~reached).sum() > 100
    got = mean.reshape(-1, 3)
    assert np.abs(got[reached] - mref[reached]).max() < 1e-4
    assert np.all(got[~reached] == 0)
    p = phi.reshape(len(keys), -1)
    assert np.array_equal(flags[:, 0], (p < 0).any(1))
    assert np.array_equal(flags[:, 1], (p >= 0).any(1))


def test_zb_bricks_thread_count_independent(blob):
    pos, vel, bins = blob
    cand = bins.candidate_bricks(1)
    vs = np.ascontiguousarray(vel[bins.order], dtype=np.float64)
    args = (cand, _occ(bins), vs, ZB)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = sdf.zb_bricks(*args)
        numba.set_num_threads(before)
        b = sdf.zb_bricks(*args)
    finally:
        numba.set_num_threads(before)
    for u, v in zip(a, b, strict=True):
        assert np.array_equal(u, v)


def test_particle_weights_matches_reference(blob):
    pos, _, bins = blob
    got = sdf.particle_weights(*_occ(bins), R_KERNEL)
    p = bins.pos
    d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
    w = np.clip(1 - d2 / R_KERNEL**2, 0, None) ** 3
    sw = w.sum(1)
    off = np.linalg.norm((w @ p) / sw[:, None] - p, axis=1)
    assert np.allclose(got[:, 0], sw, rtol=1e-9)
    assert np.allclose(got[:, 1], off, atol=1e-9)
    # In a full lattice of spacing 4 voxels the sum equals lattice_weight_sum.
    full = sdf.lattice_weight_sum(4.0, R_KERNEL)
    assert got[:, 0].max() < 1.2 * full and full > 1.0


def test_deep_and_band_bricks_match_reference(blob):
    _, _, bins = blob
    cand = bins.candidate_bricks(1)
    rng = np.random.default_rng(3)
    occ_surface = rng.random(len(bins.occ_keys)) < 0.3
    deep = sdf.deep_bricks(cand, bins.occ_keys, occ_surface, 1)
    occ = {tuple(b): s for b, s in zip(sdf.unpack_keys(bins.occ_keys), occ_surface, strict=True)}
    cb = [tuple(b) for b in sdf.unpack_keys(cand)]
    nbh = list(itertools.product((-1, 0, 1), repeat=3))
    for q, (a, b, c) in enumerate(cb):
        cells = [(a + i, b + j, c + k) for i, j, k in nbh]
        expect = all(x in occ and not occ[x] for x in cells)
        assert deep[q] == expect
    flags = rng.random((len(cand), 2)) < 0.2
    keep = sdf.band_bricks(cand, flags)
    index = {x: q for q, x in enumerate(cb)}
    for q, (a, b, c) in enumerate(cb):
        cells = [index.get((a + i, b + j, c + k)) for i, j, k in nbh]
        neg = any(flags[o, 0] for o in cells if o is not None)
        pos_ = any(o is None or flags[o, 1] for o in cells)
        assert keep[q] == (neg and pos_)


def test_normalise_band_matches_reference(surface_bricks):
    keys, phi = surface_bricks
    crossing = band.crossing_mask(sdf.neighbour_table(keys), phi, np.arange(len(keys)))
    got = sdf.normalise_band(sdf.neighbour_table(keys), phi, crossing, np.float32(CLAMP), DX)
    expect = ref.normalise_band_reference(keys, phi, crossing, CLAMP, DX)
    assert np.abs(got - expect).max() < 1e-6
    assert np.array_equal(got[~crossing], phi[~crossing])
    assert np.array_equal(np.sign(got), np.sign(phi))  # the zero set stays
    assert (got[crossing] != phi[crossing]).mean() > 0.5


def test_crossing_mask_matches_reference(surface_bricks):
    keys, phi = surface_bricks
    got = band.crossing_mask(sdf.neighbour_table(keys), phi, np.arange(len(keys)))
    assert np.array_equal(got, ref.crossing_reference(keys, phi))
    assert 0.005 < got.mean() < 0.5  # a surface's voxels, not none and not all
    # Exactly zero is inside, as OpenVDB reads it: a zero beside a positive voxel crosses.
    z = phi.copy()
    z[0, 4, 4, 4], z[0, 4, 4, 5] = 0.0, 0.01
    assert band.crossing_mask(sdf.neighbour_table(keys), z, np.arange(len(keys)))[0, 4, 4, 4]


def from_above(phi, crossing, k):
    """The redistancing's start: the crossing's values, the band's edge elsewhere."""
    return np.where(crossing, phi, np.where(phi > 0, np.float32(k.edge), np.float32(-k.edge)))


def test_redistance_pass_matches_reference(surface_bricks):
    keys, phi = surface_bricks
    k = band.constants(DX, 3 * DX)
    table = sdf.neighbour_table(keys)
    crossing = band.crossing_mask(table, phi, np.arange(len(keys)))
    start = from_above(phi, crossing, k)
    every = np.arange(len(keys))
    got, moves = band.redistance_pass(table, start, crossing, every, k)
    expect = ref.redistance_pass_reference(keys, start, crossing, k.edge, DX)
    assert np.abs(got - expect).max() < 1e-7
    assert np.array_equal(got[crossing], start[crossing])
    moved = np.abs(got - start).reshape(len(keys), -1).max(1)
    assert np.allclose(moves, moved, rtol=0, atol=1e-9) and (moves >= k.tol).any()
    assert not (moves >= k.tol).all()
    # A list of some bricks gives those bricks' rows.
    part, part_moves = band.redistance_pass(table, start, crossing, every[1::2], k)
    assert np.array_equal(part, got[1::2]) and np.array_equal(part_moves, moves[1::2])


def test_redistance_solves_the_upwind_eikonal_equation(surface_bricks):
    """After redistancing, every voxel off the crossing is the upwind distance of its
    neighbours (another pass moves it by less than the tolerance), so at most one voxel further
    from the surface than any neighbour on its side."""
    keys, phi = surface_bricks
    k = band.constants(DX, 3 * DX)
    crossing = band.crossing_mask(sdf.neighbour_table(keys), phi, np.arange(len(keys)))
    dist = from_above(phi, crossing, k)
    bricks = (keys, sdf.neighbour_table(keys))
    band.redistance(bricks, dist, crossing, k, np.ones(len(keys), dtype=np.bool_))
    again = ref.redistance_pass_reference(keys, dist, crossing, k.edge, DX)
    assert np.abs(again - dist).max() < k.tol
    assert np.array_equal(dist > 0, phi > 0)
    inner = ~crossing & (np.abs(dist) < k.edge)
    assert inner.sum() > 1000
    d, lo = ref.dense(keys, dist, 1)
    free, _ = ref.dense(keys, (~crossing).astype(np.float64), 1, fill=0.0)
    for axis in range(3):
        for step in (-1, 1):
            n = ref.shifted(d, axis, step)
            same = (free > 0) & (np.sign(n) == np.sign(d))
            assert np.nanmax(np.where(same, np.abs(d) - np.abs(n), 0)) <= DX * (1 + 1e-5)


def test_spread_matches_reference(surface_bricks):
    keys, _ = surface_bricks
    flags = np.zeros(len(keys), dtype=np.bool_)
    flags[[0, len(keys) // 2]] = True
    got = band.spread(sdf.neighbour_table(keys), flags)
    assert np.array_equal(got, ref.spread_reference(keys, flags))
    assert got[flags].all() and 2 < got.sum() < len(keys)


def test_eikonal_step_matches_reference(surface_bricks):
    keys, phi = surface_bricks
    k = band.constants(DX, 3 * DX)
    crossing = band.crossing_mask(sdf.neighbour_table(keys), phi, np.arange(len(keys)))
    # Zhu-Bridson's raw phi (|grad phi| about 0.8, clamped off the surface) fails the check
    # in places, so both branches of the step run.
    every = np.arange(len(keys))
    got, counts = band.eikonal_step(sdf.neighbour_table(keys), phi, crossing, every, k)
    expect, expect_counts = ref.eikonal_reference(keys, phi, crossing, k)
    assert tuple(counts.sum(0)) == expect_counts
    assert 0 < expect_counts[0] <= expect_counts[1] < crossing.sum()
    assert np.abs(got - expect).max() < 1e-6 * DX
    # A list of some bricks gives those bricks' rows.
    part, part_counts = band.eikonal_step(sdf.neighbour_table(keys), phi, crossing, every[1::2], k)
    assert np.array_equal(part, got[1::2]) and np.array_equal(part_counts, counts[1::2])


def test_weno_norm_of_a_plane_is_one():
    """OpenVDB's WENO5 + Godunov norm of an exact planar distance is 1 wherever its stencil
    lies inside the band (the WENO weights reproduce a linear function exactly)."""
    n = np.array([0.3, -0.5, 0.8])
    n /= np.linalg.norm(n)
    ijk = np.stack(np.meshgrid(*[np.arange(20)] * 3, indexing="ij"), -1)
    u = ((ijk - 9.7) @ n * DX).astype(np.float32)
    g2 = ref.norm_sq_grad_dense(u, DX)[3:-3, 3:-3, 3:-3]
    assert np.abs(g2 - 1).max() < 1e-4


def test_fill_off_band_matches_numpy():
    rng = np.random.default_rng(5)
    values = rng.normal(size=(7, 512, 3)).astype(np.float32)
    band = rng.random((7, 512)) < 0.3
    expect = np.where(band[..., None], values, np.float32(-2.5))
    sdf.fill_off_band(values, band, np.float32(-2.5))
    assert np.array_equal(values, expect)


def test_trilinear_bricks_matches_reference(blob):
    _, _, bins = blob
    keys = bins.candidate_bricks(1)
    x = _voxels(keys)
    lin = np.stack([2 * x[:, 0] - x[:, 1], x[:, 2] + 1.5, 0.25 * x.sum(1)], 1)
    values = lin.reshape(len(keys), 8, 8, 8, 3).astype(np.float32)
    rng = np.random.default_rng(5)
    lo, hi = x.min(0), x.max(0)
    pts = rng.uniform(lo + 1, hi - 1, (400, 3))
    got = sdf.trilinear_bricks(pts, keys, values)
    # NumPy reference over the voxels present (missing corners dropped, weights renormalised).
    have = {tuple(v) for v in x.astype(np.int64)}
    lookup = {tuple(v): lin[q] for q, v in enumerate(x.astype(np.int64))}
    for p, g in zip(pts, got, strict=True):
        base = np.floor(p).astype(np.int64)
        f = p - base
        acc, ws = np.zeros(3), 0.0
        for c in itertools.product((0, 1), repeat=3):
            corner = tuple(base + c)
            w = np.prod(np.where(c, f, 1 - f))
            if corner in have and w > 0:
                acc += w * lookup[corner]
                ws += w
        ref = acc / ws if ws > 0 else np.zeros(3)
        assert np.allclose(g, ref, atol=1e-3)


def test_mesh_volume_matches_reference():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.7)
    v = (m.vertices + (0.3, -2.0, 5.0)).astype(np.float32)
    f = m.faces.astype(np.int64)
    assert abs(sdf.mesh_volume(v, f) - ref.mesh_volume_reference(v, f)) < 1e-6
    assert abs(sdf.mesh_volume(v, f) - m.volume) < 1e-5


def test_taubin_steps_match_reference():
    import trimesh

    from meshing import smooth

    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    rng = np.random.default_rng(0)
    x = m.vertices + rng.normal(scale=0.02, size=m.vertices.shape)
    f = m.faces.astype(np.int64)
    indptr, indices = smooth.vertex_neighbours(f, len(x))
    assert np.all(np.diff(indptr) >= 5)
    for factor in (smooth.LAMBDA, smooth.MU):
        got = smooth.umbrella_step(x, indptr, indices, factor)
        assert np.allclose(got, ref.umbrella_reference(x, f, factor), atol=1e-12)


def test_point_means_matches_reference(blob):
    """The kernel-weighted mean of per-particle values at points (mesh vertices' age and
    colour): the points are random, near the blob and far from it (0 there)."""
    pos, _, bins = blob
    rng = np.random.default_rng(11)
    values = rng.uniform(size=(len(pos), 4))
    points = rng.uniform(-0.7, 0.7, (200, 3)) + (0.31, -0.17, 0.52)
    got = sdf.point_means(
        points / DX,
        bins.occ_keys,
        bins.occ_start,
        bins.occ_count,
        bins.pos,
        np.ascontiguousarray(values[bins.order]),
        R_KERNEL,
    )
    want = ref.point_means(points / DX, pos.astype(np.float64) / DX, values, R_KERNEL)
    # float32 output of a mean of values in [0, 1]; fastmath reorders the sums.
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert (want == 0).all(axis=1).any() and (want > 0).all(axis=1).any()


# ---------------------------------------------------------------- anisotropic kernels (Yu & Turk)


def moments_reference(pos, radius):
    """neighbour_moments by brute force: (N, 10) weighted mean offset, covariance, count."""
    d = pos[None, :, :] - pos[:, None, :]  # d[i, j] = x_j - x_i
    s = np.linalg.norm(d, axis=2) / radius
    w = np.where(s < 1.0, 1.0 - s**3, 0.0)  # the paper's W(r) = 1 - (r / r_i)^3
    sw = w.sum(1)
    mean = (w[:, :, None] * d).sum(1) / sw[:, None]
    e = d - mean[:, None, :]
    cov = np.einsum("ij,ija,ijb->iab", w, e, e) / sw[:, None, None]
    out = np.empty((len(pos), 10))
    out[:, :3] = mean
    out[:, 3:6] = cov[:, [0, 1, 2], [0, 1, 2]]
    out[:, 6:9] = np.stack([cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]], 1)
    out[:, 9] = (w > 0).sum(1) - 1
    return out


def density_reference(points, centres, g):
    """rho(x) = sum_j det(G_j) P(|G_j (x - xbar_j)|^2), P(q) = max(0, 1 - q)^3, brute force."""
    d = points[:, None, :] - centres[None, :, :]
    y = np.einsum("jab,pjb->pja", g, d)
    q = (y**2).sum(2)
    return (np.linalg.det(g)[None, :] * np.clip(1.0 - q, 0.0, None) ** 3).sum(1)


@pytest.fixture(scope="module")
def aniso(blob):
    pos, vel, _ = blob
    pv = pos.astype(np.float64) / DX
    kn = anisotropic.kernels_for(2 * RBAR / 1.18, R_KERNEL)
    a = anisotropic.particle_kernels(pv, kn, 0.5)
    return pv, vel, kn, a


def test_neighbour_moments_matches_reference(blob):
    pos, _, _ = blob
    pv = pos.astype(np.float64) / DX
    bins = sdf.ParticleBins(pv, 1.0)
    radius = anisotropic.NEIGHBOURHOOD * R_KERNEL
    got = anisotropic.neighbour_moments(*_occ(bins), radius)
    want = moments_reference(bins.pos, radius)
    assert np.abs(got[:, :9] - want[:, :9]).max() < 1e-9
    assert np.array_equal(got[:, 9], want[:, 9])
    assert (got[:, 9] > anisotropic.N_EPS).any() and (got[:, 9] <= anisotropic.N_EPS).any()


def kernel_matrices_reference(moments, kn):
    """G (N, 3, 3) from the moments as the paper writes it: C = R diag(s) R^T, S~ = k_s diag(s1,
    max(s2, s1/k_r), max(s3, s1/k_r)) (here clipped to [S_MIN, S_MAX]), or k_n I with N_eps
    neighbours or fewer; G = (1/h) R S~^-1 R^T."""
    c = moments[:, 3:9]
    cov = np.empty((len(moments), 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = c[:, 0], c[:, 1], c[:, 2]
    cov[:, 0, 1] = cov[:, 1, 0] = c[:, 3]
    cov[:, 0, 2] = cov[:, 2, 0] = c[:, 4]
    cov[:, 1, 2] = cov[:, 2, 1] = c[:, 5]
    s, rot = np.linalg.eigh(cov)
    s1 = s[:, 2:3]
    sigma = np.clip(kn.k_s * np.maximum(s, s1 / kn.k_r), kn.s_min, kn.s_max)
    sigma[(moments[:, 9] <= kn.n_eps) | (s1[:, 0] <= 0)] = kn.k_n
    return np.einsum("nij,nj,nkj->nik", rot, 1.0 / (kn.h * sigma), rot)


def test_kernel_ellipsoids_match_reference(blob):
    pos, _, _ = blob
    pv = pos.astype(np.float64) / DX
    bins = sdf.ParticleBins(pv, 1.0)
    kn = anisotropic.kernels_for(2 * RBAR / 1.18, R_KERNEL)
    mom = anisotropic.neighbour_moments(*_occ(bins), anisotropic.NEIGHBOURHOOD * R_KERNEL)
    got = anisotropic.kernel_ellipsoids(mom, kn)
    g = kernel_matrices_reference(mom, kn)
    m = np.einsum("nki,nkj->nij", g, g)
    want = np.column_stack(
        [m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], m[:, 0, 1], m[:, 0, 2], m[:, 1, 2]]
        + [np.linalg.det(g), *np.sqrt((np.linalg.inv(g) ** 2).sum(2)).T]
    )
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)


def test_kernel_ellipsoids_clamp_as_the_paper_says():
    """A full lattice neighbourhood gives the isotropic kernel I / h (k_s is calibrated so),
    a lone particle k_n's, and a flat neighbourhood's axes stay within [S_MIN, S_MAX] h."""
    kn = anisotropic.kernels_for(4.0, 8.0)
    s_lat = 1.0 / kn.k_s
    rows = np.zeros((3, 10))
    rows[0, 3:6] = s_lat  # the rest lattice
    rows[0, 9] = 200
    rows[1, 3:6] = s_lat  # the same covariance, too few neighbours
    rows[1, 9] = anisotropic.N_EPS
    rows[2, 3:6] = (1.5 * s_lat, 1.5 * s_lat, 0.05 * s_lat)  # a sheet in the xy plane
    rows[2, 9] = 100
    g = _g_from_ell(anisotropic.kernel_ellipsoids(rows, kn))
    assert np.allclose(g[0], np.eye(3) / kn.h)
    assert np.allclose(g[1], np.eye(3) / (kn.k_n * kn.h))
    axes = 1.0 / np.linalg.eigvalsh(g[2]) / kn.h
    assert np.allclose(sorted(axes), [anisotropic.S_MIN, 1.5, 1.5])


def test_density_bricks_match_reference(aniso):
    pv, vel, kn, a = aniso
    b = a.bins
    rho0 = 0.01
    k = anisotropic.AnisoConstants(iso=0.2, rho0=rho0, length=DX, clamp=CLAMP, reach=a.reach)
    cand = b.candidate_bricks(a.reach)
    pick = np.sort(np.random.default_rng(2).choice(len(cand), size=24, replace=False))
    keys = cand[pick]
    vs = np.ascontiguousarray(vel[b.order], dtype=np.float64)
    phi, mean, flags = anisotropic.density_bricks(keys, _aocc(a), a.ell, vs, k)
    x = _voxels(keys)
    g = _g_from_ell(a.ell)
    rho = density_reference(x, b.pos, g)
    expect = np.clip((0.2 - rho / rho0) * DX, -CLAMP, CLAMP)
    assert np.abs(phi.reshape(-1) - expect).max() < 1e-5
    assert (expect < 0).any() and (expect > 0).any()
    reached = rho > 0
    w = _weights(x, b.pos, g)
    mref = (w @ vs)[reached] / rho[reached, None]
    assert np.abs(mean.reshape(-1, 3)[reached] - mref).max() < 1e-4
    assert np.all(mean.reshape(-1, 3)[~reached] == 0)
    assert np.array_equal(flags[:, 0], (phi.reshape(len(keys), -1) < 0).any(1))
    at = anisotropic.density_at(x, *_occ(b), a.ell, a.reach)
    assert np.abs(at - rho).max() < 1e-9 * max(rho.max(), 1.0)


def _aocc(a):
    return (*_occ(a.bins), anisotropic.occ_extents(a.bins, a.ell))


def _g_from_ell(ell):
    """G from an ellipsoid row's M = G^T G (G symmetric positive: the square root of M)."""
    m = np.empty((len(ell), 3, 3))
    m[:, 0, 0], m[:, 1, 1], m[:, 2, 2] = ell[:, 0], ell[:, 1], ell[:, 2]
    m[:, 0, 1] = m[:, 1, 0] = ell[:, 3]
    m[:, 0, 2] = m[:, 2, 0] = ell[:, 4]
    m[:, 1, 2] = m[:, 2, 1] = ell[:, 5]
    s, v = np.linalg.eigh(m)
    g = np.einsum("nij,nj,nkj->nik", v, np.sqrt(s), v)
    assert np.allclose(np.linalg.det(g), ell[:, 6])
    return g


def _weights(points, centres, g):
    d = points[:, None, :] - centres[None, :, :]
    q = (np.einsum("jab,pjb->pja", g, d) ** 2).sum(2)
    return np.linalg.det(g)[None, :] * np.clip(1.0 - q, 0.0, None) ** 3


def test_ellipsoid_extents_bound_the_support(aniso):
    """Every point with a weight lies inside its kernel's bounding box (the gather's loop)."""
    _, _, _, a = aniso
    g = _g_from_ell(a.ell)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(len(g), 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    edge = np.linalg.solve(g, u[..., None])[..., 0]  # |G d| = 1: on the support's boundary
    assert np.all(np.abs(edge) <= a.ell[:, 7:10] * (1 + 1e-9))


def test_density_bricks_thread_count_independent(aniso):
    _, vel, _, a = aniso
    b = a.bins
    k = anisotropic.AnisoConstants(iso=0.2, rho0=0.01, length=DX, clamp=CLAMP, reach=a.reach)
    args = (
        b.candidate_bricks(a.reach),
        _aocc(a),
        a.ell,
        np.ascontiguousarray(vel[b.order], float),
        k,
    )
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = anisotropic.density_bricks(*args)
        numba.set_num_threads(before)
        many = anisotropic.density_bricks(*args)
    finally:
        numba.set_num_threads(before)
    for u, v in zip(one, many, strict=True):
        assert np.array_equal(u, v)


def test_candidate_bricks_hold_every_kernel(aniso):
    """Random points inside every kernel's support (d = G^-1 u, |u| < 1) all lie in candidate
    bricks, and every candidate brick is touched by some kernel's bounding box."""
    _, _, _, a = aniso
    b = a.bins
    cand = anisotropic.candidate_bricks(b, a.ell)
    g = _g_from_ell(a.ell)
    rng = np.random.default_rng(9)
    u = rng.normal(size=(len(g), 16, 3))
    u *= (rng.uniform(size=(len(g), 16, 1)) ** (1 / 3)) / np.linalg.norm(u, axis=2, keepdims=True)
    pts = b.pos[:, None, :] + np.einsum("nab,nkb->nka", np.linalg.inv(g), u)
    keys = sdf.pack_keys(np.floor(pts.reshape(-1, 3) / sdf.BRICK).astype(np.int64))
    assert np.isin(keys, cand).all()
    lo = np.floor((b.pos - a.ell[:, 7:10]) / sdf.BRICK)
    hi = np.floor((b.pos + a.ell[:, 7:10]) / sdf.BRICK)
    c = sdf.unpack_keys(cand)
    touched = ((c[:, None, :] >= lo[None]) & (c[:, None, :] <= hi[None])).all(2).any(1)
    assert touched.all()


def test_vertex_normals_match_numpy():
    """meshing/normals.py's gather gives the bits of meshing/ply.py's np.add.at version, on a
    closed mesh, a mesh with an unused vertex, and no faces."""
    import trimesh

    from meshing import normals, ply

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.7)
    rng = np.random.default_rng(3)
    v = (m.vertices + rng.normal(0, 0.01, m.vertices.shape)).astype(np.float32)
    v = np.concatenate([v, [[9.0, 9.0, 9.0]]]).astype(np.float32)
    f = m.faces.astype(np.int32)
    got = normals.vertex_normals(v, f)
    assert got.dtype == np.float32
    assert np.array_equal(got, ply.vertex_normals(v, f))
    assert (got[-1] == 0).all()
    assert normals.vertex_normals(v, np.zeros((0, 3), np.int32)).shape == (len(v), 3)


@numba.njit
def _lookups(keys, queries):
    index = sdf.dense_index(keys)
    out = np.empty((queries.shape[0], 2), dtype=np.int64)
    for q in range(queries.shape[0]):
        b = queries[q]
        out[q, 0] = sdf._lookup(index, keys, b[0], b[1], b[2])
        out[q, 1] = sdf._find(keys, sdf._key(b[0], b[1], b[2]))
    return out, index[2].shape[0]


def test_dense_index_answers_as_the_search():
    """sdf.dense_index's lookups give _find's answers, on a compact set of bricks (a dense table)
    and on two clusters far apart (too sparse: it falls back to the search)."""
    rng = np.random.default_rng(2)
    compact = rng.integers(-6, 6, (400, 3))
    spread = np.concatenate([compact, compact + 5000])
    for bricks, dense in ((compact, True), (spread, False)):
        keys = np.unique(sdf.pack_keys(bricks))
        queries = np.concatenate([bricks, rng.integers(-8, 8, (500, 3)), [[9999, 0, 0]]])
        got, size = _lookups(keys, queries)
        assert np.array_equal(got[:, 0], got[:, 1])
        assert (got[:, 0] >= 0).any() and (got[:, 0] < 0).any()
        assert (size > 0) == dense


def test_nearest_particles_match_a_tree(blob):
    """sdf.nearest_particles finds each point's nearest particle where it says it is certain,
    and surface._nearest (with the k-d tree for the rest) answers as scipy's tree everywhere,
    far points included."""
    from scipy.spatial import cKDTree

    from meshing import surface

    pos, _, bins = blob
    rng = np.random.default_rng(4)
    pts = np.concatenate([pos + rng.normal(0, 0.03, pos.shape), rng.uniform(-2, 2, (50, 3))])
    pts = pts.astype(np.float32)
    occ = (bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos)
    voxel = np.ascontiguousarray(pts, np.float64) / DX
    best, certain = sdf.nearest_particles(voxel, *occ)
    _, want = cKDTree(pos).query(pts.astype(np.float64))
    assert certain.sum() > len(pos) // 2 and (~certain).sum() >= 40
    assert np.array_equal(bins.order[best[certain]], want[certain])
    assert np.array_equal(surface._nearest(pts, pos, bins, (best, certain)), want)


def test_point_means_nearest_is_both_kernels(blob):
    """The one-pass kernel of the vertex attributes gives point_means' and nearest_particles'
    answers, bit for bit, at points near and far from the blob."""
    pos, _, bins = blob
    rng = np.random.default_rng(12)
    pts = np.concatenate([pos + rng.normal(0, 0.03, pos.shape), rng.uniform(-2, 2, (50, 3))])
    voxel = np.ascontiguousarray(pts, np.float64) / DX
    occ = (bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos)
    values = np.ascontiguousarray(rng.uniform(size=(len(pos), 4))[bins.order])
    means, best, certain = sdf.point_means_nearest(voxel, *occ, values, R_KERNEL)
    assert np.array_equal(means, sdf.point_means(voxel, *occ, values, R_KERNEL))
    want_best, want_certain = sdf.nearest_particles(voxel, *occ)
    assert np.array_equal(best, want_best) and np.array_equal(certain, want_certain)


def test_compact_rows_is_fancy_indexing():
    rng = np.random.default_rng(8)
    values = rng.normal(size=(40, 8, 8, 8, 3)).astype(np.float32)
    rows = np.sort(rng.choice(40, 23, replace=False))
    expect = values[rows]
    got = sdf.compact_rows(values, rows)
    assert np.array_equal(got, expect) and got.flags.c_contiguous
