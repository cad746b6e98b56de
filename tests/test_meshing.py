"""Meshing: shapes mesh to closed surfaces of the right size; VDB and PLY files; `capilla mesh`."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import reference_meshing as ref
import trimesh
from harness import tmpfs

from baker.cache import (
    mesh_path,
    particles_path,
    read_frame,
    read_manifest,
    surface_path,
    temporary,
    write_manifest,
    write_npz_atomic,
)
from meshing import vdb
from meshing.ply import read_ply
from meshing.run import mesh_cache
from meshing.surface import SURFACE_RADIUS, Settings, mesh_volume, surface_from_particles
from plugin.cli import main

R = 0.05  # particle radius
D = 2 * R  # lattice spacing
DX = R / 2  # default voxel size


def lattice_sphere(radius, center=(0.013, 0.031, 0.007)):
    n = int(np.ceil(radius / D)) + 1
    g = np.arange(-n, n + 1) * D
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return (p[np.linalg.norm(p, axis=1) < radius] + center).astype(np.float32)


def lattice_box(lo, hi):
    axes = [np.arange(a + D / 2, b, D) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def resting_drop(seed=0):
    """A resting-drop-like set: lattice (spacing 2r) filling a flattened ellipsoid on z = 0
    (semi-axes 0.6, 0.5, 0.3 m), jittered by 0.1 spacing."""
    a = np.array([0.6, 0.5, 0.3])
    axes = [np.arange(-x, x + 1e-9, D) for x in a]
    axes[2] = np.arange(R, a[2] + 1e-9, D)
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p = p[(((p - (0, 0, 0)) / a) ** 2).sum(1) < 1]
    p = p + np.random.default_rng(seed).uniform(-0.1 * D, 0.1 * D, p.shape)
    p[:, 2] = np.maximum(p[:, 2], 0.5 * R)
    return p.astype(np.float32)


def make_cache(path, frames, r=R):
    """A synthetic cache: `frames` maps frame -> (position, velocity)."""
    for f, (pos, vel) in frames.items():
        write_npz_atomic(
            particles_path(path, f),
            position=np.asarray(pos, np.float32).reshape(-1, 3),
            velocity=np.asarray(vel, np.float32).reshape(-1, 3),
            id=np.arange(len(pos), dtype=np.uint32),
        )
    write_manifest(
        path,
        {
            "format": "capilla-cache",
            "version": 1,
            "scene_name": "t",
            "fps": 24.0,
            "frames": [min(frames), max(frames)],
            "particle_radius": r,
            "frame_stats": {"0001": {"steps": 3}},
        },
    )
    return path


def tmesh(fs):
    return trimesh.Trimesh(fs.vertices, fs.faces, process=False)


# ---------------------------------------------------------------- shapes


@pytest.mark.parametrize("voxel", [DX, R])
def test_sphere_closed_right_volume_and_radius(voxel):
    c = np.array([0.013, 0.031, 0.007])
    big = 0.6
    p = lattice_sphere(big, c)
    fs = surface_from_particles(p, np.zeros_like(p), Settings(R, voxel))
    m = tmesh(fs)
    assert m.is_watertight and m.euler_number == 2
    assert m.volume > 0 and abs(m.volume - fs.stats["volume"]) < 1e-6
    assert abs(m.volume / (4 / 3 * np.pi * big**3) - 1) < 0.05
    rad = np.linalg.norm(fs.vertices - c, axis=1)
    rms = np.sqrt(np.mean((rad - big) ** 2))
    assert rms < voxel
    if voxel == R:
        # At voxel size r every vertex lies within one voxel of the sphere.
        assert np.abs(rad - big).max() < voxel
    else:
        # At r / 2 the lattice's own staircase (half a spacing, 2 voxels) dominates.
        assert np.abs(rad - big).max() < D / 2


def test_box_within_bounds():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.8, 0.6])
    p = lattice_box(lo, hi)
    fs = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
    m = tmesh(fs)
    assert m.is_watertight and m.euler_number == 2
    assert abs(m.volume / np.prod(hi - lo) - 1) < 0.05
    assert np.abs(fs.vertices.min(0) - lo).max() < DX
    assert np.abs(fs.vertices.max(0) - hi).max() < DX


def test_resting_drop_volume_matches_particle_volume():
    """Stand-in for a frame of examples/drop_on_board: a flattened drop resting on z = 0."""
    p = resting_drop()
    fs = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
    m = tmesh(fs)
    assert m.is_watertight and m.euler_number == 2
    assert abs(m.volume / (len(p) * D**3) - 1) < 0.10
    assert fs.vertices[:, 2].min() > -DX


def test_two_drops_two_components():
    a = lattice_sphere(0.3, (0, 0, 0))
    b = lattice_sphere(0.3, (1.5, 0, 0))
    p = np.concatenate([a, b])
    fs = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
    m = tmesh(fs)
    assert m.is_watertight and m.euler_number == 4
    assert len(m.split(only_watertight=True)) == 2


def test_mesh_volume_of_unit_cube():
    v = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
    )
    f = trimesh.creation.box().faces  # outward, for the unit box centred at the origin
    assert abs(mesh_volume(trimesh.creation.box().vertices, f) - 1.0) < 1e-12
    assert mesh_volume(v.astype(np.float32), np.zeros((0, 3), np.int32)) == 0.0


# ---------------------------------------------------------------- a true narrow band


def level_set_problems(grid) -> list[str]:
    """OpenVDB's tools::checkLevelSet (tests 1 to 8, what Houdini's VDB diagnostics also test)
    on a FloatGrid: float values, level-set class, uniform voxels, a background of at least
    three voxels, no active tiles, finite active values within [-background, background], and
    every inactive value (voxel or tile) at +background or -background."""
    ov = vdb.openvdb()
    out = []
    if grid.valueTypeName != "float":
        out.append(f"value type {grid.valueTypeName}")
    if grid.gridClass != ov.GridClass.LEVEL_SET:
        out.append("not of class level set")
    size = np.array(grid.transform.voxelSize())
    if np.ptp(size) > 1e-9 * size[0]:
        out.append(f"voxels not cubic: {size}")
    bg = grid.background
    if bg < vdb.HALF_WIDTH * size[0]:  # in double precision, as OpenVDB compares
        out.append(f"background {bg} is under {vdb.HALF_WIDTH} voxels")
    on = [(it.value, it.count) for it in grid.iterOnValues()]
    tiles = sum(c > 1 for _, c in on)
    if tiles:
        out.append(f"{tiles} active tiles")
    values = np.array([v for v, _ in on])
    if not np.isfinite(values).all():
        out.append("active values that are not finite")
    if (np.abs(values) > bg).any():
        out.append(f"{int((np.abs(values) > bg).sum())} active values beyond the background")
    off = np.array([it.value for it in grid.iterOffValues()])
    bad = np.abs(np.abs(off) - bg) > 1e-6 * bg
    if bad.any():
        out.append(f"{int(bad.sum())} inactive values not at +-background")
    return out


def crossing_gradient_norms(grid) -> np.ndarray:
    """|grad phi| at the active voxels on the zero crossing (a 6-neighbour of the other
    sign), with Godunov's upwind differences as OpenVDB's GradStencil computes them."""
    ijk = np.array([it.min for it in grid.iterOnValues() if it.count == 1])
    lo = ijk.min(0) - 1
    dense = np.zeros(tuple(ijk.max(0) + 2 - lo), np.float32)
    grid.copyToArray(dense, ijk=tuple(int(x) for x in lo))
    c = ijk - lo
    v0 = dense[tuple(c.T)].astype(np.float64)
    nb = np.array(
        [dense[tuple((c + s * np.eye(3, dtype=int)[a]).T)] for a in range(3) for s in (-1, 1)],
        dtype=np.float64,
    )
    outside = v0 > 0
    cross = np.where(outside, (nb < 0).any(0), (nb > 0).any(0))
    g2 = np.zeros(len(v0))
    for a in range(3):
        back, fwd = v0 - nb[2 * a], nb[2 * a + 1] - v0
        g2 += np.where(
            outside,
            np.maximum(np.maximum(back, 0) ** 2, np.minimum(fwd, 0) ** 2),
            np.maximum(np.minimum(back, 0) ** 2, np.maximum(fwd, 0) ** 2),
        )
    return np.sqrt(g2[cross]) / grid.transform.voxelSize()[0]


def active_dense(grid, pad: int = 4):
    """(values over the active voxels' bounding box with `pad` around it, active mask)."""
    ijk = np.array([it.min for it in grid.iterOnValues() if it.count == 1])
    lo = ijk.min(0) - pad
    values = np.zeros(tuple(ijk.max(0) + pad + 1 - lo), np.float32)
    grid.copyToArray(values, ijk=tuple(int(x) for x in lo))
    active = np.zeros(values.shape, dtype=bool)
    active[tuple((ijk - lo).T)] = True
    return values, active


def eikonal_failures(grid) -> int:
    """checkLevelSet's ninth test in NumPy (tests/reference_meshing.py): active voxels on the
    zero crossing whose WENO |grad phi|^2 is outside [0.5, 1.5]."""
    values, active = active_dense(grid)
    out = values > 0
    crossing = np.zeros(values.shape, dtype=bool)
    for axis in range(3):
        for step in (-1, 1):
            n = ref.shifted(values, axis, step)
            crossing |= np.where(out, n < 0, n > 0)
    g2 = ref.norm_sq_grad_dense(values, grid.transform.voxelSize()[0])
    return int((active & crossing & ((g2 < 0.5) | (g2 > 1.5))).sum())


def clamped_share(grid) -> float:
    """The share of active voxels at 0.99 of the background or more: values a clamp left, not
    distances. The band's rule is at most 1 %."""
    values = np.array([it.value for it in grid.iterOnValues()])
    return float((np.abs(values) >= 0.99 * grid.background).mean()) if len(values) else 0.0


@pytest.fixture(scope="module")
def check_level_set(tmp_path_factory):
    """tests/check_level_set.cc built once: a function from .vdb paths to OpenVDB's verdict on
    each ("ok" or the failed test's message). Skips where OpenVDB's headers are missing."""
    header = Path("/usr/include/openvdb/tools/Diagnostics.h")
    compiler = shutil.which("c++")
    if not header.is_file() or compiler is None:
        pytest.skip("no OpenVDB headers or C++ compiler (Debian: libopenvdb-dev, libboost-dev)")
    exe = tmp_path_factory.mktemp("check") / "check_level_set"
    source = Path(__file__).with_name("check_level_set.cc")
    build = subprocess.run(
        [compiler, "-std=c++17", str(source), "-o", str(exe), "-lopenvdb", "-ltbb"],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        pytest.skip(f"check_level_set.cc does not build here: {build.stderr[-300:]}")

    def check(paths) -> dict[str, str]:
        res = subprocess.run([str(exe), *map(str, paths)], capture_output=True, text=True)
        lines = [x for x in res.stdout.splitlines() if x.strip()]
        return dict(line.rsplit(": ", 1) for line in lines)

    return check


def rotation(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ]
    )


def thin_shapes():
    """Liquid one particle thick, turned at random: a sheet of spacing 2r and one of 3r, a
    filament, and a crown (a ring of particles four high, as a splash throws up)."""
    g = np.arange(-8, 9)
    sheet = np.stack(np.meshgrid(g, g, [0], indexing="ij"), -1).reshape(-1, 3).astype(float)
    line = np.zeros((25, 3))
    line[:, 0] = np.arange(-12, 13)
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring, z = np.meshgrid(t, np.arange(4))
    crown = np.stack([6 * np.cos(ring), 6 * np.sin(ring), z], -1).reshape(-1, 3)
    shapes = {"sheet": sheet * D, "sparse sheet": sheet * 1.5 * D, "filament": line * D}
    out = {
        name: (p @ rotation(i).T + 0.013).astype(np.float32)
        for i, (name, p) in enumerate(shapes.items())
    }
    out["crown"] = (crown * D).astype(np.float32)
    return out


@pytest.mark.slow
def test_thin_sheets_are_exact_narrow_bands():
    """Sheets and filaments one particle thick keep a band of distances: no clamped values
    and no crossing voxel outside the eikonal test's range (its NumPy version here; the C++
    check in test_thin_sheets_pass_openvdb_check_level_set)."""
    for name, p in thin_shapes().items():
        fs = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
        assert level_set_problems(fs.surface) == [], name
        assert clamped_share(fs.surface) <= 0.01, name
        assert eikonal_failures(fs.surface) == 0 == fs.stats["eikonal_failures"], name
        assert tmesh(fs).is_watertight, name


@pytest.mark.slow
def test_thin_sheets_pass_openvdb_check_level_set(check_level_set, tmp_path):
    """OpenVDB's own nine tests pass on the thin shapes; and the NumPy eikonal test counts what
    OpenVDB counts, on a band it fails: the exact distance to the mesh
    (createLevelSetFromPolygons), whose voxel-scale ridges break the WENO norm."""
    ov = vdb.openvdb()
    paths, exact = [], []
    for name, p in thin_shapes().items():
        fs = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
        paths.append(tmp_path / f"{name}.vdb")
        vdb.write_vdb(paths[-1], [fs.surface])
        grid = ov.FloatGrid.createLevelSetFromPolygons(
            fs.vertices, triangles=fs.faces, transform=fs.surface.transform, halfWidth=3.0
        )
        grid.name = "surface"
        exact.append((tmp_path / f"{name} from the mesh.vdb", eikonal_failures(grid)))
        vdb.write_vdb(exact[-1][0], [grid])
    assert set(check_level_set(paths).values()) == {"ok"}
    verdicts = check_level_set([p for p, _ in exact])
    for path, count in exact:
        assert count > 0 and verdicts[str(path)].startswith(
            f"{count} voxels are outside the range of NormGrad"
        ), path


DROP = """
[scene]
name = "splash"
fps = 24
frames = [1, 6]
domain = {{ min = [-0.4, -0.4, -0.1], max = [0.4, 0.4, 0.5] }}

[fluid]
particle_radius = {r}

[[fluid.source]]
shape = "sphere"
center = [0.0, 0.0, 0.17]
radius = 0.09
velocity = [0.4, 0.0, -1.0]

[[boundary]]
name = "board"
shape = "box"
min = [-0.3, -0.3, -0.05]
max = [0.3, 0.3, 0.0]
"""


@pytest.fixture(scope="module")
def splash(tmp_path_factory):
    """A real bake: a drop of about 220 particles thrown onto a board, 6 frames, meshed."""
    from conftest import run_capilla

    folder = tmp_path_factory.mktemp("splash")
    (folder / "scene.toml").write_text(DROP.format(r=0.012))
    res = run_capilla("bake", str(folder / "scene.toml"), "--threads", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr
    cache = folder / "cache"
    result = mesh_cache(cache)
    assert result["meshed"] == [1, 2, 3, 4, 5, 6]
    return cache, result


@pytest.mark.slow
def test_real_frames_are_true_narrow_bands(splash):
    """Every meshed frame of a real bake passes checkLevelSet's rules, and its inactive values
    carry the right side: -background inside the liquid, +background outside."""
    cache, result = splash
    ov = vdb.openvdb()
    r = read_manifest(cache)["particle_radius"]
    dx = result["settings"]["voxel_size"]
    bg = vdb.HALF_WIDTH * dx
    for f in result["meshed"]:
        grid = ov.read(str(surface_path(cache, f)), "surface")
        assert level_set_problems(grid) == [], f
        assert clamped_share(grid) <= 0.01, f
        # A distance near the surface: |grad phi| (Godunov's upwind norm, as OpenVDB's eikonal
        # test takes it) at the zero crossing, about 0.8 before the band was normalised.
        norms = crossing_gradient_norms(grid)
        assert 0.9 < np.median(norms) < 1.1, f
        assert ((norms > 0.5) & (norms < 1.5)).mean() > 0.9, f
        # Active voxels hug the surface: far fewer than the evaluated bricks hold.
        assert grid.activeVoxelCount() < 0.5 * result["frames"][f]["bricks"] * 512
        # Signs against a brute-force Zhu-Bridson field on every voxel around the liquid.
        pos = read_frame(cache, f)["position"].astype(np.float64) / dx
        lo = np.floor(pos.min(0)).astype(int) - 12
        hi = np.ceil(pos.max(0)).astype(int) + 12
        dense = np.zeros(tuple(hi - lo + 1), np.float32)
        grid.copyToArray(dense, ijk=tuple(int(x) for x in lo))
        # 15,000 voxels drawn at random, and all that lie within 2 voxels of a particle.
        rng = np.random.default_rng(f)
        near = np.round(pos)[:, None, :] + np.stack(
            np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij"), -1
        ).reshape(1, -1, 3)
        x = np.unique(
            np.concatenate([rng.integers(lo, hi + 1, (15000, 3)), near.reshape(-1, 3)]), axis=0
        )
        zb = np.concatenate(
            [
                ref.zb_reference(x[i : i + 20000], pos, 4 * r / dx, SURFACE_RADIUS * r / dx)
                for i in range(0, len(x), 20000)
            ]
        )
        got = dense[tuple((x - lo).astype(int).T)]
        clear = np.abs(zb) > 1e-3  # voxels: leave values within float noise of zero
        assert (zb[clear] < 0).sum() > 100 and np.array_equal(got[clear] < 0, zb[clear] < 0), f
        # Beyond every kernel: +background, inactive, but for the odd voxel on a crossing that
        # the field makes there (between droplets the mean position can come near a voxel).
        far = ~np.isfinite(zb)
        assert far.sum() > 1000 and grid.background == pytest.approx(bg, rel=1e-6), f
        acc = grid.getConstAccessor()
        for ijk in x[far & (got != np.float32(grid.background))].astype(int):
            value, active = acc.probeValue(tuple(int(i) for i in ijk))
            assert active and 0 < value < grid.background, (f, ijk, value)


@pytest.mark.slow
def test_openvdb_check_level_set_passes(splash, check_level_set):
    """The same frames through OpenVDB's own tools::checkLevelSet, all nine tests (C++)."""
    cache, result = splash
    files = [str(surface_path(cache, f)) for f in result["meshed"]]
    assert check_level_set(files) == {f: "ok" for f in files}


DEMO = Path(__file__).resolve().parents[1] / "examples" / "drop_on_board"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The README's demo (examples/drop_on_board), baked and meshed by the commands: all 72
    frames, the fall, the splash with its thin sheet and the drop settling."""
    from conftest import run_capilla

    folder = tmp_path_factory.mktemp("demo")
    for name in ("scene.toml", "board.obj"):
        shutil.copy(DEMO / name, folder / name)
    cache = folder / "cache"
    res = run_capilla("bake", str(folder / "scene.toml"), "--cache", str(cache), "--threads", "1")
    assert res.returncode == 0, res.stderr
    res = run_capilla("mesh", str(cache), "--progress", "none")
    assert res.returncode == 0, res.stderr
    return cache


@pytest.mark.slow
def test_demo_frames_are_exact_narrow_bands(demo, check_level_set):
    """Every frame of the demo: at most 1 % of the active voxels at 0.99 of the background or
    more, and OpenVDB's checkLevelSet passes all nine tests, the eikonal one included."""
    ov = vdb.openvdb()
    frames = sorted(int(k) for k in read_manifest(demo)["meshing"]["frames"])
    assert frames == list(range(1, 73))
    for f in frames:
        share = clamped_share(ov.read(str(surface_path(demo, f)), "surface"))
        assert share <= 0.01, (f, share)
    files = [str(surface_path(demo, f)) for f in frames]
    assert check_level_set(files) == {f: "ok" for f in files}


@pytest.mark.slow
def test_narrow_band_keeps_the_mesh(splash):
    """The mesh is what the full bricks gave: closed, with the particles' volume to 25 %."""
    cache, result = splash
    for f in result["meshed"]:
        verts, faces, _ = read_ply(mesh_path(cache, f).read_bytes())
        m = trimesh.Trimesh(verts, faces, process=False)
        assert m.is_watertight and m.volume > 0, f
        n = len(read_frame(cache, f)["id"])
        r = read_manifest(cache)["particle_radius"]
        assert abs(m.volume / (n * (2 * r) ** 3) - 1) < 0.25, f


# ---------------------------------------------------------------- a full disk


def grow(folder, size: int) -> None:
    subprocess.run(["mount", "-o", f"remount,size={size}", str(folder)], check=True)


def folder_bytes(path) -> int:
    """What the files take on a tmpfs (whole 4 KiB pages)."""
    return sum(-(-p.stat().st_size // 4096) * 4096 for p in path.rglob("*") if p.is_file())


def assert_frames_whole(cache, baked: dict) -> list[int]:
    """Every surface and mesh file under its final name reads back in full, the particles are
    untouched, no temporary is left; returns the frames meshed."""
    ov = vdb.openvdb()
    assert not [p for p in cache.rglob("*") if ".tmp-" in p.name]
    for f, data in baked.items():
        assert particles_path(cache, f).read_bytes() == data
    meshed = []
    for f in baked:
        s, m = surface_path(cache, f), mesh_path(cache, f)
        if s.exists():
            grids = ov.readAll(str(s))[0]
            assert sorted(g.name for g in grids) == ["surface", "vel"]
        if m.exists():
            verts, faces, _ = read_ply(m.read_bytes())
            assert len(faces) > 0
        if s.exists() and m.exists():
            meshed.append(f)
    recorded = sorted(int(k) for k in read_manifest(cache).get("meshing", {}).get("frames", {}))
    assert set(recorded) <= set(meshed)
    return meshed


@pytest.mark.slow
def test_full_disk_while_meshing(splash, tmp_path):
    """`capilla mesh` on a small tmpfs that fills up: exit 3, "the disk is full", a short
    message, every file under its final name whole; with room again it finishes, the same
    files as on a roomy disk."""
    from conftest import run_capilla

    source, _ = splash
    reference = tmp_path / "reference"
    shutil.copytree(source, reference)
    need = folder_bytes(source / "surface") + folder_bytes(source / "mesh")
    disk = tmp_path / "disk"
    base = folder_bytes(source) - need
    with tmpfs(disk, (base + need // 2) // 4096 * 4096 + 4096):
        cache = disk / "cache"
        shutil.copytree(source, cache, ignore=shutil.ignore_patterns("surface", "mesh"))
        man = read_manifest(cache)
        del man["meshing"]
        write_manifest(cache, man)
        baked = {f: particles_path(cache, f).read_bytes() for f in range(1, 7)}
        res = run_capilla("mesh", str(cache), "--progress", "none")
        assert res.returncode == 3, res.stderr
        assert "the disk is full" in res.stderr and "Traceback" not in res.stderr
        assert len(res.stderr) < 1000
        meshed = assert_frames_whole(cache, baked)
        assert 0 < len(meshed) < 6
        grow(disk, 64 * 2**20)
        res = run_capilla("mesh", str(cache), "--progress", "none")
        assert res.returncode == 0, res.stderr
        assert assert_frames_whole(cache, baked) == list(range(1, 7))
        for f in range(1, 7):
            assert surface_path(cache, f).read_bytes() == surface_path(reference, f).read_bytes()
            assert mesh_path(cache, f).read_bytes() == mesh_path(reference, f).read_bytes()


def test_full_disk_at_a_vdb_is_disk_full(tmp_path, capsys):
    """The kernel's own ENOSPC (/dev/full linked in at the VDB's temporary name)."""
    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {1: (p, np.zeros_like(p)), 2: (p, np.zeros_like(p))})
    assert main(["mesh", str(cache), "--frames", "1", "--progress", "none"]) == 0
    temporary(surface_path(cache, 2)).symlink_to("/dev/full")
    assert main(["mesh", str(cache), "--progress", "none"]) == 3
    err = capsys.readouterr().err
    assert "the disk is full" in err and str(surface_path(cache, 2)) in err
    assert not surface_path(cache, 2).exists() and not temporary(surface_path(cache, 2)).exists()
    assert set(read_manifest(cache)["meshing"]["frames"]) == {"0001"}
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    assert set(read_manifest(cache)["meshing"]["frames"]) == {"0001", "0002"}


# ---------------------------------------------------------------- files from a cache


@pytest.fixture(scope="module")
def meshed(tmp_path_factory):
    """Two frames of a drop moving at constant velocity, meshed once."""
    cache = tmp_path_factory.mktemp("cache")
    p = lattice_sphere(0.5)
    v = np.tile(np.float32([0.5, -1.0, 2.0]), (len(p), 1))
    make_cache(cache, {1: (p, v), 2: (p + np.float32(0.1), v)})
    result = mesh_cache(cache)
    return cache, p, v, result


def test_vdb_reopens(meshed):
    cache, p, v, _ = meshed
    ov = vdb.openvdb()
    path = str(surface_path(cache, 1))
    grids = ov.readAll(path)[0]
    assert sorted(g.name for g in grids) == ["surface", "vel"]
    s = ov.read(path, "surface")
    assert s.gridClass == ov.GridClass.LEVEL_SET
    assert abs(s.transform.voxelSize()[0] - DX) < 1e-9
    assert abs(s.background - 3 * DX) < 1e-7
    assert abs(s["voxel_size"] - DX) < 1e-9
    acc = s.getConstAccessor()
    c = np.array([0.013, 0.031, 0.007])
    ijk = tuple(int(round(x)) for x in c / DX)
    assert acc.getValue(ijk) < 0  # centre of the drop: inside
    out = tuple(int(round(x)) for x in (c + (0.9, 0, 0)) / DX)
    assert acc.getValue(out) > 0  # beyond the surface
    far = tuple(int(round(x)) for x in (c + (5.0, 0, 0)) / DX)
    assert acc.getValue(far) == pytest.approx(3 * DX)
    vel = ov.read(path, "vel")
    # The velocity lives on the level set's narrow band: the same voxels, the drop's velocity.
    band = {it.min for it in s.iterOnValues()}
    on = [(it.min, it.value) for it in vel.iterOnValues()]
    assert len(on) > 0.9 * len(band) and all(ijk in band for ijk, _ in on)
    assert np.allclose([val for _, val in on], v[0], atol=1e-5)


def test_ply_reloads_with_velocity(meshed):
    cache, _, v, result = meshed
    path = mesh_path(cache, 1)
    m = trimesh.load(path, process=False)
    verts, faces, vel = read_ply(path.read_bytes())
    assert len(m.vertices) == len(verts) == result["frames"][1]["vertices"]
    assert len(m.faces) == len(faces) == result["frames"][1]["triangles"]
    assert m.is_watertight and m.volume > 0
    raw = m.metadata["_ply_raw"]["vertex"]["data"]
    assert np.allclose(raw["vx"], v[0, 0]) and np.allclose(raw["vz"], v[0, 2])
    assert np.allclose(vel, v[0], atol=1e-5)


def test_manifest_records_meshing(meshed):
    cache, p, _, result = meshed
    man = read_manifest(cache)
    assert man["frame_stats"] == {"0001": {"steps": 3}} and man["scene_name"] == "t"
    m = man["meshing"]
    assert m["voxel_size"] == DX and m["method"] == "zhu-bridson-2005"
    assert set(m["frames"]) == {"0001", "0002"}
    assert m["frames"]["0001"]["particles"] == len(p)
    assert m["frames"]["0002"]["triangles"] == result["frames"][2]["triangles"]
    assert result["meshed"] == [1, 2] and result["skipped"] == []


def test_skip_force_and_new_voxel_size(meshed):
    cache, *_ = meshed
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    r = mesh_cache(cache)
    assert r["meshed"] == [] and r["skipped"] == [1, 2]
    before = surface_path(cache, 2).read_bytes()
    r = mesh_cache(cache, frames=(2, 2), force=True)
    assert r["meshed"] == [2]
    assert surface_path(cache, 2).read_bytes() == before  # deterministic
    r = mesh_cache(cache, frames=(1, 1), voxel_size=0.04)
    assert r["meshed"] == [1] and read_manifest(cache)["meshing"]["voxel_size"] == 0.04
    assert mesh_cache(cache, voxel_size=0.04)["skipped"] == [1]


@pytest.mark.slow
def test_workers_two_same_files_as_one(tmp_path):
    p = resting_drop(1)
    v = np.random.default_rng(2).normal(size=p.shape).astype(np.float32)
    a = make_cache(tmp_path / "a", {1: (p, v), 2: (p[:-50] + np.float32(0.02), v[:-50])})
    b = tmp_path / "b"
    shutil.copytree(a, b)
    assert main(["mesh", str(a), "--workers", "1", "--progress", "none"]) == 0
    assert main(["mesh", str(b), "--workers", "2", "--progress", "none"]) == 0
    for f in (1, 2):
        assert surface_path(a, f).read_bytes() == surface_path(b, f).read_bytes()
        assert mesh_path(a, f).read_bytes() == mesh_path(b, f).read_bytes()


def test_empty_frame_gives_empty_mesh_and_grid(tmp_path):
    p = lattice_sphere(0.3)
    cache = make_cache(
        tmp_path, {1: (p, np.zeros_like(p)), 2: (np.zeros((0, 3)), np.zeros((0, 3)))}
    )
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    verts, faces, _ = read_ply(mesh_path(cache, 2).read_bytes())
    assert len(verts) == 0 and len(faces) == 0
    ov = vdb.openvdb()
    grids = ov.readAll(str(surface_path(cache, 2)))[0]
    assert sorted(g.name for g in grids) == ["surface", "vel"]
    assert all(g.activeVoxelCount() == 0 for g in grids)
    assert read_manifest(cache)["meshing"]["frames"]["0002"]["triangles"] == 0


def test_files_encoded_beside_the_vertices_are_the_same(tmp_path):
    """The .vdb bytes surface_from_particles encodes beside the vertex normals and attributes
    (vdb_metadata, as `capilla mesh` asks) are the ones write_frame encodes itself, every vertex
    value is the same, and bytes encoded with other metadata are not used."""
    from meshing.run import grid_metadata, write_frame

    p = resting_drop(3)
    v = np.random.default_rng(4).normal(size=p.shape).astype(np.float32)
    rng = np.random.default_rng(5)
    attributes = {
        "age": rng.uniform(0, 2, len(p)).astype(np.float32),
        "source": rng.integers(0, 3, len(p)).astype(np.int32),
        "color": rng.uniform(0, 1, (len(p), 3)).astype(np.float32),
    }
    s = Settings.default(R)
    plain = surface_from_particles(p, v, s, attributes)
    beside = surface_from_particles(p, v, s, attributes, grid_metadata(s))
    assert plain.encoded is None and beside.encoded[0] == grid_metadata(s)
    assert np.array_equal(plain.normals, beside.normals)
    for name in ("speed", "age", "color", "source"):
        assert np.array_equal(plain.attributes[name], beside.attributes[name])
    stale = surface_from_particles(p, v, s, attributes, {"voxel_size": 1.0})
    files = {}
    for name, fs in (("plain", plain), ("beside", beside), ("stale", stale)):
        write_frame(tmp_path / f"{name}.vdb", tmp_path / f"{name}.ply", fs, s)
        files[name] = [(tmp_path / f"{name}.{e}").read_bytes() for e in ("vdb", "ply")]
    assert files["beside"] == files["plain"] == files["stale"]
    assert files["beside"][0] == beside.encoded[1]


def test_progress_json_lines(tmp_path, capsys):
    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {3: (p, np.zeros_like(p)), 4: (p, np.zeros_like(p))})
    assert main(["mesh", str(cache), "--frames", "4:9", "--progress", "json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["event"] for x in lines] == ["frame", "done"]
    assert lines[0]["frame"] == 4 and lines[0]["of"] == 1 and lines[0]["triangles"] > 0
    assert not mesh_path(cache, 3).exists()


@pytest.mark.parametrize(
    "args, text",
    [
        (["--voxel-size", "0"], "voxel-size"),
        (["--voxel-size", "-0.1"], "voxel-size"),
        (["--voxel-size", "nan"], "voxel-size"),
        (["--voxel-size", "0.001"], "outside"),
        (["--voxel-size", "0.5"], "outside"),
        (["--workers", "0"], "workers"),
        (["--frames", "7:9"], "no baked frames"),
        (["--frames", "9:7"], "first frame is after"),
    ],
)
def test_bad_settings_exit_2(tmp_path, capsys, args, text):
    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {1: (p, np.zeros_like(p))})
    assert main(["mesh", str(cache), *args, "--progress", "none"]) == 2
    assert text in capsys.readouterr().err
    assert not mesh_path(cache, 1).exists()


def test_not_a_cache_exits_2(tmp_path, capsys):
    assert main(["mesh", str(tmp_path), "--progress", "none"]) == 2
    assert "not a capilla cache" in capsys.readouterr().err
    (tmp_path / "manifest.json").write_text('{"format": "something else"}')
    assert main(["mesh", str(tmp_path), "--progress", "none"]) == 2


def test_mesh_cache_rejects_bad_voxel_size(tmp_path):
    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {1: (p, np.zeros_like(p))})
    with pytest.raises(ValueError, match="voxel size"):
        mesh_cache(cache, voxel_size=0.0)


def test_smoothing_keeps_closed_and_volume_and_evens_the_surface():
    c = np.array([0.013, 0.031, 0.007])
    p = lattice_sphere(0.6, c)
    plain = surface_from_particles(p, np.zeros_like(p), Settings(R, DX))
    smooth = surface_from_particles(p, np.zeros_like(p), Settings(R, DX, smooth=10))
    m = tmesh(smooth)
    assert m.is_watertight and m.euler_number == 2
    assert len(smooth.faces) == len(plain.faces)
    assert abs(m.volume / plain.stats["volume"] - 1) < 0.02
    # Voxel-scale ridges flatten: the mean angle between neighbouring faces drops.
    bend = [tmesh(s).face_adjacency_angles.mean() for s in (plain, smooth)]
    assert bend[1] < 0.9 * bend[0]


def test_cli_smooth_recorded(tmp_path):
    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {1: (p, np.zeros_like(p))})
    assert main(["mesh", str(cache), "--smooth", "3", "--progress", "none"]) == 0
    assert read_manifest(cache)["meshing"]["smooth_iterations"] == 3
    assert main(["mesh", str(cache), "--smooth", "-1", "--progress", "none"]) == 2


def test_dask_scheduler_same_files(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    p = lattice_sphere(0.3)
    a = make_cache(tmp_path / "a", {1: (p, np.zeros_like(p)), 2: (p + np.float32(0.05), p)})
    b = tmp_path / "b"
    shutil.copytree(a, b)
    mesh_cache(a)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        assert (
            main(["mesh", str(b), "--scheduler", cluster.scheduler_address, "--progress", "none"])
            == 0
        )
    for f in (1, 2):
        assert surface_path(a, f).read_bytes() == surface_path(b, f).read_bytes()
        assert mesh_path(a, f).read_bytes() == mesh_path(b, f).read_bytes()
    assert set(read_manifest(b)["meshing"]["frames"]) == {"0001", "0002"}


def test_missing_openvdb_binding_says_how_to_install(tmp_path, monkeypatch, capsys):
    import sys

    p = lattice_sphere(0.3)
    cache = make_cache(tmp_path, {1: (p, np.zeros_like(p))})
    from meshing import openvdb_binding

    monkeypatch.setattr(openvdb_binding, "_module", None)
    monkeypatch.delenv(openvdb_binding.ENV, raising=False)
    monkeypatch.setitem(sys.modules, "openvdb", None)
    monkeypatch.setitem(sys.modules, "pyopenvdb", None)
    with pytest.raises(vdb.VdbUnavailable, match="apt-get install python3-openvdb"):
        vdb.openvdb()
    assert main(["mesh", str(cache), "--progress", "none"]) == 2
    assert "python3-openvdb" in capsys.readouterr().err
    assert not mesh_path(cache, 1).exists()
