"""USD export (plugin/export/usd.py): reopen the stage with usd-core and check prims, attributes,
samples, counts, extents, metadata, relative VDB paths, and that the value-clip stage matches the
single file at every frame."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from harness import tmpfs
from pxr import Sdf, Usd, UsdGeom, UsdVol

from baker import deform_file
from baker.cache import Cache, read_frame, read_manifest, write_manifest
from plugin.cli import main
from plugin.export.usd import export_usd
from plugin.tools.cachetools import read_surface_mesh

try:
    from tests.test_cache_synthetic import FPS, RADIUS_M, build_cache
    from tests.test_meshing import folder_bytes, grow
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import FPS, RADIUS_M, build_cache
    from test_meshing import folder_bytes, grow

N_FRAMES = 4
MESHED = (1, 2, 3)  # frame 4 is particles only


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    cache = build_cache(tmp_path_factory.mktemp("usd") / "cache", n_frames=N_FRAMES, meshed=MESHED)
    single = export_usd(cache)
    clips = export_usd(cache, cache / "clips.usda", per_frame=True)
    return cache, single, clips


def _samples(prim, name):
    return prim.GetAttribute(name).GetTimeSamples()


def test_stage_metadata(exported):
    cache, summary, _ = exported
    assert Path(summary["usd"]) == cache / "fluid.usdc"
    stage = Usd.Stage.Open(summary["usd"])
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert stage.GetFramesPerSecond() == 24.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, N_FRAMES)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Fluid")


def test_particles_match_the_particle_files(exported):
    cache, summary, _ = exported
    stage = Usd.Stage.Open(summary["usd"])
    prim = stage.GetPrimAtPath("/Fluid/Particles")
    assert prim.IsA(UsdGeom.Points)
    pts = UsdGeom.Points(prim)
    for name in ("points", "velocities", "widths", "ids", "extent", "primvars:id"):
        assert _samples(prim, name) == [float(f) for f in range(1, N_FRAMES + 1)], name
    counts = []
    for f in range(1, N_FRAMES + 1):
        data = read_frame(cache, f)
        p = np.array(pts.GetPointsAttr().Get(f))
        counts.append(len(p))
        assert len(p) == len(data["position"])
        np.testing.assert_array_equal(p, data["position"])
        np.testing.assert_array_equal(np.array(pts.GetVelocitiesAttr().Get(f)), data["velocity"])
        np.testing.assert_array_equal(np.array(pts.GetIdsAttr().Get(f)), data["id"])
        primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("id")
        assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
        np.testing.assert_array_equal(np.array(primvar.Get(f)), data["id"])
        widths = np.array(pts.GetWidthsAttr().Get(f))
        assert widths.shape == (len(p),) and np.allclose(widths, 2 * RADIUS_M)
        lo, hi = np.array(pts.GetExtentAttr().Get(f))
        assert np.all(p >= lo) and np.all(p <= hi)
    assert len(set(counts)) == N_FRAMES  # the count changes every frame, and each frame has it


def test_surface_mesh_matches_the_ply_files(exported):
    cache, summary, _ = exported
    stage = Usd.Stage.Open(summary["usd"])
    prim = stage.GetPrimAtPath("/Fluid/Surface")
    assert prim.IsA(UsdGeom.Mesh)
    mesh = UsdGeom.Mesh(prim)
    for name in ("points", "faceVertexCounts", "faceVertexIndices", "velocities", "extent"):
        assert len(_samples(prim, name)) == N_FRAMES, name
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    for f in MESHED:
        ply = read_surface_mesh(Cache(cache), f)
        p = np.array(mesh.GetPointsAttr().Get(f))
        assert len(p) == len(ply["vertices"])
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get(f))
        assert len(counts) == len(ply["faces"]) and np.all(counts == 3)
        idx = np.array(mesh.GetFaceVertexIndicesAttr().Get(f))
        np.testing.assert_array_equal(idx, ply["faces"].reshape(-1))
        np.testing.assert_allclose(np.array(mesh.GetVelocitiesAttr().Get(f)), ply["velocity"])
        lo, hi = np.array(mesh.GetExtentAttr().Get(f))
        assert np.all(p >= lo) and np.all(p <= hi)
    # The particles-only frame shows no surface instead of holding the last one.
    assert len(mesh.GetPointsAttr().Get(4)) == 0
    assert len(mesh.GetFaceVertexCountsAttr().Get(4)) == 0


def _volume_paths(stage_path: Path):
    stage = Usd.Stage.Open(str(stage_path))
    vol = UsdVol.Volume(stage.GetPrimAtPath("/Fluid/Volume"))
    assert vol.GetPrim().IsA(UsdVol.Volume)
    fields = vol.GetFieldPaths()
    assert set(fields) == {"surface", "vel"}
    asset = UsdVol.OpenVDBAsset(stage.GetPrimAtPath(fields["surface"]))
    assert asset.GetFieldNameAttr().Get() == "surface"
    assert asset.GetFieldClassAttr().Get() == "levelSet"
    vel = UsdVol.OpenVDBAsset(stage.GetPrimAtPath(fields["vel"]))
    assert vel.GetFieldNameAttr().Get() == "vel" and vel.GetFieldDataTypeAttr().Get() == "float3"
    assert vel.GetVectorDataRoleHintAttr().Get() == "Vector"
    out = {}
    attr = asset.GetFilePathAttr()
    assert len(attr.GetTimeSamples()) == N_FRAMES
    for f in range(1, N_FRAMES + 1):
        value = attr.Get(f)
        out[f] = (value.path, value.resolvedPath)
    return out


@pytest.mark.parametrize("name", ["fluid.usdc", "clips.usda"])
def test_vdb_paths_are_relative_and_resolve(exported, name, tmp_path):
    cache, _, _ = exported
    # Move the whole cache: relative paths must still find the VDBs.
    moved = tmp_path / "moved_cache"
    shutil.copytree(cache, moved)
    for f, (authored, resolved) in _volume_paths(moved / name).items():
        if f in MESHED:
            assert authored.startswith(("./", "../")), authored
            assert os.path.isfile(resolved), (authored, resolved)
            assert Path(resolved).resolve() == (moved / "surface" / f"fluid_{f:04d}.vdb").resolve()
        else:
            assert authored == "" and resolved == ""


def test_colliders_are_static_meshes(exported):
    _, summary, _ = exported
    stage = Usd.Stage.Open(summary["usd"])
    board = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/board"))
    post = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/post"))
    assert board and post
    assert len(board.GetPointsAttr().Get()) == 8
    assert len(board.GetFaceVertexCountsAttr().Get()) == 12
    assert len(post.GetPointsAttr().Get()) > 8
    lo, hi = np.array(board.GetExtentAttr().Get())
    np.testing.assert_allclose(lo, [-1, -1, -0.1], atol=1e-6)
    np.testing.assert_allclose(hi, [1, 1, 0], atol=1e-6)
    assert board.GetPointsAttr().GetNumTimeSamples() == 0


def _values(stage, t, root="/Fluid"):
    out = {}
    for prim in stage.Traverse():
        if not str(prim.GetPath()).startswith(root):
            continue
        for attr in prim.GetAttributes():
            v = attr.Get(t)
            if isinstance(v, Sdf.AssetPath):
                v = v.path
            elif hasattr(v, "__len__") and not isinstance(v, str):
                v = np.array(v).tolist()
            out[str(attr.GetPath())] = v
    return out


def test_value_clips_resolve_like_the_single_file(exported):
    cache, single, clips = exported
    assert clips["per_frame"] and len(clips["layers"]) == N_FRAMES
    for rel in clips["layers"]:
        assert (cache / rel).is_file()
    a = Usd.Stage.Open(single["usd"])
    b = Usd.Stage.Open(clips["usd"])
    assert (b.GetStartTimeCode(), b.GetEndTimeCode()) == (1.0, N_FRAMES)
    assert UsdGeom.GetStageUpAxis(b) == UsdGeom.Tokens.z
    assert b.GetTimeCodesPerSecond() == 24.0
    assert b.GetPrimAtPath("/Colliders/board").IsA(UsdGeom.Mesh)
    for f in range(1, N_FRAMES + 1):
        va, vb = _values(a, f), _values(b, f)
        # VDB paths differ in spelling (./surface vs ../surface, each relative to its own layer)
        # and are compared as resolved files by the test above.
        va = {k: v for k, v in va.items() if not k.endswith(".filePath")}
        vb = {k: v for k, v in vb.items() if not k.endswith(".filePath")}
        assert va.keys() == vb.keys()
        for k in va:
            assert va[k] == vb[k], (f, k)
        assert _values(a, f, "/Colliders") == _values(b, f, "/Colliders")


def test_frame_subset_and_manifest_record(exported, tmp_path):
    cache, _, _ = exported
    out = tmp_path / "part.usda"
    summary = export_usd(cache, out, frames=(2, 3))
    assert out.read_text().startswith("#usda")
    stage = Usd.Stage.Open(str(out))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (2.0, 3.0)
    assert stage.GetPrimAtPath("/Fluid/Particles").GetAttribute("points").GetTimeSamples() == [2, 3]
    assert summary["frames"] == [2, 3]
    record = read_manifest(cache)["export"]
    assert record["frames"] == [2, 3] and Path(record["usd"]) == out.resolve()


def test_cli_export_and_bad_input(exported, tmp_path, capsys):
    cache, _, _ = exported
    assert main(["export", str(cache), "--usd", str(tmp_path / "cli.usdc"), "--frames", "1:2"]) == 0
    assert "frames 1-2" in capsys.readouterr().out
    assert (tmp_path / "cli.usdc").is_file()
    assert main(["export", str(tmp_path / "missing")]) == 2
    assert "no such cache folder" in capsys.readouterr().err
    assert main(["export", str(cache), "--frames", "9:12"]) == 2
    assert "no baked frames in 9:12" in capsys.readouterr().err
    assert main(["export", str(cache), "--usd", str(tmp_path / "x.abc")]) == 2
    assert ".usdc, .usda" in capsys.readouterr().err
    assert main(["export", str(cache), "--frames", "x"]) == 2


def _world_points(stage, path: str, t: float) -> np.ndarray:
    prim = stage.GetPrimAtPath(path)
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t))  # row vectors
    p = np.array(UsdGeom.PointBased(prim).GetPointsAttr().Get(t), dtype=np.float64)
    return p @ m[:3, :3] + m[3, :3]


@pytest.mark.parametrize("per_frame", [False, True])
def test_up_axis_y_turns_the_data_and_says_so(exported, tmp_path, per_frame):
    """--up-axis Y: the stage says Y, and every point seen in world space is the Z-up point
    turned so that Z becomes Y (x, y, z) -> (x, z, -y): gravity pulls along -Y."""
    cache, single, _ = exported
    out = tmp_path / "y.usda"
    assert (
        main(
            ["export", str(cache), "--usd", str(out), "--up-axis", "Y", "--progress", "none"]
            + (["--per-frame"] if per_frame else [])
        )
        == 0
    )
    y = Usd.Stage.Open(str(out))
    z = Usd.Stage.Open(single["usd"])
    assert UsdGeom.GetStageUpAxis(y) == UsdGeom.Tokens.y
    for f in (1, N_FRAMES):
        for path in ("/Fluid/Particles", "/Colliders/board"):
            pz = _world_points(z, path, f)
            py = _world_points(y, path, f)
            np.testing.assert_allclose(py, pz[:, [0, 2, 1]] * (1, 1, -1), atol=1e-6)
    # The drop falls: its mean height drops along world Y, not Z.
    a, b = (_world_points(y, "/Fluid/Particles", f).mean(0) for f in (1, N_FRAMES))
    assert b[1] < a[1] - 0.01 and abs(b[2] - a[2]) < abs(b[1] - a[1])
    assert read_manifest(cache)["export"]["up_axis"] == "Y"
    with pytest.raises(SystemExit) as exit_:
        main(["export", str(cache), "--up-axis", "X"])
    assert exit_.value.code == 2
    with pytest.raises(ValueError, match="up axis"):
        export_usd(cache, tmp_path / "x.usda", up_axis="x")


@pytest.mark.slow
def test_full_disk_while_exporting(exported, tmp_path):
    """`capilla export` on a small tmpfs: a second export that does not fit ends with exit 3
    and "the disk is full", and the first one's stage is left as it was; per-frame layers
    written before the disk filled open whole; with room again the export completes."""
    from conftest import run_capilla

    source, single, _ = exported
    usd_bytes = -(-Path(single["usd"]).stat().st_size // 4096) * 4096  # whole tmpfs pages
    disk = tmp_path / "disk"
    with tmpfs(disk, 64 * 2**20):
        cache = disk / "cache"
        shutil.copytree(
            source, cache, ignore=shutil.ignore_patterns("fluid.usdc", "clips*", "part.usda")
        )
        # Room for the cache and one and a half stages: one export fits, a second next to it
        # does not.
        grow(disk, folder_bytes(cache) + 3 * usd_bytes // 2)
        res = run_capilla("export", str(cache), "--progress", "none")
        assert res.returncode == 0, res.stderr
        first = (cache / "fluid.usdc").read_bytes()
        res = run_capilla("export", str(cache), "--up-axis", "Y", "--progress", "none")
        assert res.returncode == 3, res.stderr
        assert "the disk is full" in res.stderr and "Traceback" not in res.stderr
        assert len(res.stderr) < 1000
        assert (cache / "fluid.usdc").read_bytes() == first
        assert not [p for p in cache.rglob("*") if ".tmp-" in p.name]
        res = run_capilla(
            "export", str(cache), "--usd", str(cache / "big.usda"), "--per-frame",
            "--progress", "none",
        )  # fmt: skip
        assert res.returncode == 3 and "the disk is full" in res.stderr, res.stderr
        layers = sorted((cache / "big_frames").glob("*.usda"))
        assert len(layers) < N_FRAMES
        for layer in layers:
            assert Sdf.Layer.FindOrOpen(str(layer)) is not None
        assert not [p for p in cache.rglob("*") if ".tmp-" in p.name]
        grow(disk, 64 * 2**20)
        res = run_capilla("export", str(cache), "--up-axis", "Y", "--progress", "none")
        assert res.returncode == 0, res.stderr
        assert UsdGeom.GetStageUpAxis(Usd.Stage.Open(str(cache / "fluid.usdc"))) == "Y"


def _with_deforming_paddle(cache: Path) -> deform_file.VertexAnimation:
    """Add to a synthetic cache a boundary with a vertex animation, as the Blender extension
    exports a deforming obstacle: its first pose as input/paddle.ply, every pose in
    input/paddle.deform.npz. The paddle slides in x and stretches in z, so no rigid motion
    could give its poses; its times are the frames' (frame 1 at t = 0)."""
    import trimesh

    box = trimesh.creation.box(extents=[0.2, 0.05, 0.3])
    times = np.arange(N_FRAMES + 1) / FPS  # one pose past the last frame: it is not shown
    stretch = 1.0 + 0.5 * times[:, None, None] * np.array([0.0, 0.0, 1.0])
    points = box.vertices[None] * stretch + times[:, None, None] * np.array([0.6, 0.0, 0.0])
    deform_file.save(cache / "input" / "paddle.deform.npz", times, points, box.faces)
    trimesh.Trimesh(points[0], box.faces, process=False).export(cache / "input" / "paddle.ply")
    doc = read_manifest(cache)
    doc["scene"]["boundary"].append(
        {
            "shape": "mesh",
            "name": "paddle",
            "path": "input/paddle.ply",
            "deform": "input/paddle.deform.npz",
        }
    )
    write_manifest(cache, doc)
    return deform_file.load(cache / "input" / "paddle.deform.npz")


@pytest.mark.parametrize("per_frame", [False, True], ids=["single", "clips"])
def test_deforming_collider_has_time_sampled_points(tmp_path, per_frame):
    cache = build_cache(tmp_path / "cache", n_frames=N_FRAMES, meshed=())
    anim = _with_deforming_paddle(cache)
    stage_path = cache / ("clips.usda" if per_frame else "fluid.usda")
    summary = export_usd(cache, stage_path, per_frame=per_frame)
    assert summary["colliders"] == 3 and summary["skipped"] == []
    stage = Usd.Stage.Open(str(stage_path))
    paddle = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/paddle"))
    frames = [float(f) for f in range(1, N_FRAMES + 1)]
    for name in ("points", "velocities", "extent"):
        assert _samples(paddle.GetPrim(), name) == frames, name
    np.testing.assert_array_equal(
        np.array(paddle.GetFaceVertexIndicesAttr().Get()), anim.faces.reshape(-1)
    )
    manifest = Cache(cache).manifest()
    for f in range(1, N_FRAMES + 1):
        t = manifest.frame_time(f)
        points = np.array(paddle.GetPointsAttr().Get(f))
        # float32 in the stage, float64 in the file: equal to float32 rounding.
        np.testing.assert_allclose(points, anim.pose(t), rtol=0, atol=1e-6)
        np.testing.assert_allclose(
            np.array(paddle.GetVelocitiesAttr().Get(f)), anim.velocity(t), atol=1e-6
        )
        lo, hi = np.array(paddle.GetExtentAttr().Get(f))
        np.testing.assert_allclose(lo, points.min(axis=0))
        np.testing.assert_allclose(hi, points.max(axis=0))
    # It deforms in place: no transform op on it (a keyframed collider has one).
    assert not UsdGeom.Xformable(paddle).GetOrderedXformOps()
    # A deform file that cannot be read leaves the collider out, saying why.
    (cache / "input" / "paddle.deform.npz").write_bytes(b"not a zip")
    summary = export_usd(cache, stage_path, per_frame=per_frame)
    assert summary["colliders"] == 2
    (reason,) = summary["skipped"]
    assert "boundary[2].deform" in reason and "paddle.deform.npz" in reason


def test_wetness_subdivision_carries_a_pose(tmp_path):
    """The wetness map's subdivided collider follows a deforming one: each new vertex is the
    midpoint of its edge in every pose (subdivision is linear in the positions)."""
    import trimesh

    from plugin.export.wetness import ColliderWetness

    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    rest = np.asarray(box.vertices)
    wet = ColliderWetness(rest, box.faces, rest[:2], particle_radius=0.05)
    assert len(wet.vertices) > 8 * len(rest)  # it was subdivided
    np.testing.assert_allclose(wet.posed(rest), wet.vertices, atol=1e-6)
    twisted = rest @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]).T
    np.testing.assert_allclose(
        wet.posed(twisted),
        wet.vertices @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]).T,
        atol=1e-6,
    )
