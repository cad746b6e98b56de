"""Nothing outside the cache is ever touched, two writers at once lose nothing, and a cache that
travels works where it lands.

- `bake` refuses a folder of the user's; `free` (every mode) removes only the files the cache
  format owns, keeps a foreign file in each of the cache's folders and says so, and removes the
  cache folder only when nothing else is in it.
- `capilla mesh` (and `capilla export`) run in a loop while a bake runs (writers share the
  cache; only free waits for them): afterwards the manifest's meshing record, the VDB files on
  disk and `info` agree, the export's record is there, and the bake's frames and complete flag
  are intact.
- A cache moved elsewhere, its scene's meshes deleted, meshes, exports (with its collider),
  previews and resumes bitwise like an uninterrupted bake.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh
from conftest import ROOT
from conftest import run_capilla as capilla
from pxr import Usd, UsdGeom

from baker.cache import SURFACE, Cache
from plugin.cli import main
from plugin.export.usd import export_usd
from plugin.tools.cachetools import colliders

try:
    from tests.test_cache_synthetic import build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import build_cache

# A block of fluid in a tank given as a mesh, so the cache has an input/ copy to carry.
TANK_SCENE = """
[scene]
name = "tank"
fps = 24
frames = [1, {last}]
domain = {{ min = [-0.1, -0.1, -0.1], max = [0.5, 0.5, 0.7] }}

[fluid]
particle_radius = 0.025

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.2, 0.4, 0.3]

[[boundary]]
name = "tank"
shape = "mesh"
path = "meshes/tank.obj"
inside = true
"""


def write_scene(folder: Path, last: int) -> Path:
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    tank = trimesh.creation.box(extents=[0.4, 0.4, 0.6])
    tank.apply_translation([0.2, 0.2, 0.3])
    tank.export(folder / "meshes" / "tank.obj")
    scene = folder / "scene.toml"
    scene.write_text(TANK_SCENE.format(last=last))
    return scene


def files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


# ---------------------------------------------------------------------------------------------
# Nothing outside the cache


def test_bake_refuses_a_folder_that_is_not_a_cache(tmp_path, capsys):
    scene = write_scene(tmp_path / "project", last=2)
    desk = tmp_path / "Desktop"
    desk.mkdir()
    (desk / "notes.txt").write_text("mine")
    (desk / "renders").mkdir()
    capsys.readouterr()
    assert main(["bake", str(scene), "--cache", str(desk), "--progress", "none"]) == 2
    err = capsys.readouterr().err
    assert str(desk) in err and "notes.txt" in err and "renders/" in err
    assert "not a capilla cache" in err
    assert sorted(p.name for p in desk.iterdir()) == ["notes.txt", "renders"]
    assert (desk / "notes.txt").read_text() == "mine"

    # A project folder whose manifest.json is another tool's: refused, even with --resume.
    web = tmp_path / "webapp"
    web.mkdir()
    (web / "manifest.json").write_text('{"name": "my-app"}')
    for extra in ([], ["--resume"]):
        assert main(["bake", str(scene), "--cache", str(web), *extra]) == 2
        err = capsys.readouterr().err
        assert str(web / "manifest.json") in err and "not a capilla cache" in err
    assert [p.name for p in web.iterdir()] == ["manifest.json"]
    assert (web / "manifest.json").read_text() == '{"name": "my-app"}'


FOLDERS = ("particles", "surface", "mesh", "checkpoint", "input", "preview", "fluid_frames")


def test_free_keeps_a_foreign_file_in_every_folder(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=4)
    export_usd(cache, per_frame=True)  # fluid.usdc with its clip layers in fluid_frames/
    assert main(["preview", str(cache), "--size", "160x90"]) == 0  # preview/fluid_0004.png
    foreign = {"notes.txt", *(f"{d}/notes.txt" for d in FOLDERS)}
    for rel in foreign:
        (cache / rel).write_text(f"the user's {rel}")
    ours = files_under(cache) - foreign
    assert {"fluid_frames/fluid_0001.usdc", "preview/fluid_0004.png"} <= ours

    capsys.readouterr()
    assert main(["free", str(cache), "--from-frame", "3"]) == 0
    out = capsys.readouterr().out
    assert f"kept {len(foreign)} file(s) that capilla did not write" in out
    assert Cache(cache).frames() == [1, 2] and foreign <= files_under(cache)

    assert main(["free", str(cache), "--meshes"]) == 0
    assert foreign <= files_under(cache)
    assert [p.name for p in (cache / "mesh").iterdir()] == ["notes.txt"]

    assert main(["free", str(cache), "--all"]) == 0
    out = capsys.readouterr().out
    assert "the folder stays" in out and "particles/notes.txt" in out
    assert files_under(cache) == foreign  # every file of ours gone, every file of theirs kept
    for rel in foreign:
        assert (cache / rel).read_text() == f"the user's {rel}"
    assert not (cache / "manifest.json").exists() and main(["info", str(cache)]) == 2

    # With nothing foreign, --all removes the folder itself.
    clean = build_cache(tmp_path / "clean", n_frames=2)
    assert main(["free", str(clean), "--all"]) == 0
    assert not clean.exists()


def test_bake_accepts_a_folder_holding_only_its_scene_and_inputs(tmp_path):
    """What the Blender extension writes before it bakes: CACHE/scene.toml and CACHE/input/."""
    scene = write_scene(tmp_path / "prep", last=1)
    (tmp_path / "prep" / "meshes").rename(tmp_path / "prep" / "input")
    scene.write_text(scene.read_text().replace("meshes/tank.obj", "input/tank.obj"))
    res = capilla("bake", str(scene), "--cache", str(scene.parent), "--progress", "none")
    assert res.returncode == 0, res.stderr
    c = Cache(scene.parent)
    assert c.frames() == [1] and c.manifest().complete
    assert c.foreign(c.manifest()) == []


# ---------------------------------------------------------------------------------------------
# Two writers at once


@pytest.mark.slow
def test_mesh_in_a_loop_while_baking_loses_nothing(tmp_path):
    scene = write_scene(tmp_path, last=120)
    cache = tmp_path / "cache"
    bake = subprocess.Popen(  # finer particles: a bake of several mesh runs' length
        [sys.executable, "-m", "plugin.cli", "bake", str(scene), "--cache", str(cache)]
        + ["--threads", "1", "--progress", "none", "--set", "fluid.particle_radius=0.0125"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    c = Cache(cache)

    def bake_writes_again() -> bool:  # frames are left, so their manifest updates are to come
        return len(c.frames()) < 120

    # Coarse voxels (2 r): each run meshes the new frames quicker than the bake writes them.
    mesh = ("mesh", str(cache), "--voxel-size", "0.025", "--progress", "none")
    overlapping = exports = 0
    try:
        while bake.poll() is None:  # an artist's loop: `capilla mesh` again and again
            res = capilla(*mesh)
            if res.returncode == 2 and "not a capilla cache" in res.stderr:
                continue  # the bake has not written its manifest yet
            assert res.returncode == 0, res.stderr
            if "meshed 0 frame" not in res.stdout and bake_writes_again():
                overlapping += 1
            # An export records itself in the same manifest (a Blender Load does this).
            res = capilla("export", str(cache), "--progress", "none")
            if res.returncode == 2 and "no baked frames" in res.stderr:
                continue
            assert res.returncode == 0, res.stderr
            exports += bake_writes_again()
    finally:
        _, err = bake.communicate(timeout=600)
    assert bake.returncode == 0, err
    # A record written while the bake had frames to go: the bake's later updates must keep it.
    assert overlapping >= 1 and exports >= 1, "the mesher and export never ran alongside the bake"

    m = c.manifest()
    assert sorted(m.frame_stats) == [f"{f:04d}" for f in range(1, 121)] and m.complete
    assert c.frames() == list(range(1, 121))
    recorded = sorted(int(k) for k in m.meshed())
    res = capilla("info", str(cache), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert recorded == c.frames(SURFACE) == d["frames"]["surface"] == d["frames"]["meshed"]
    assert 0 < len(recorded) and d["problems"] == [] and d["complete"]
    assert d["export"]["exists"] and d["export"]["frames"][0] == 1  # the last export's record
    # And the next mesh run has only the frames the loop had not reached to do.
    res = capilla(*mesh)
    assert res.returncode == 0, res.stderr
    assert f"skipped {len(recorded)} already meshed" in res.stdout


# ---------------------------------------------------------------------------------------------
# Caches that travel


@pytest.mark.slow
def test_a_moved_cache_meshes_exports_previews_and_resumes(tmp_path):
    project = tmp_path / "project"
    scene = write_scene(project, last=4)
    reference = tmp_path / "reference"
    res = capilla("bake", str(scene), "--cache", str(reference), "--threads", "2")
    assert res.returncode == 0, res.stderr
    res = capilla("bake", str(scene), "--frames", "1:2", "--threads", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr

    baked = project / "cache"
    copy = baked / "input" / "tank.obj"
    assert copy.read_bytes() == (project / "meshes" / "tank.obj").read_bytes()
    assert 'path = "input/tank.obj"' in (baked / "scene.toml").read_text()
    assert str(project) not in (baked / "scene.toml").read_text()

    moved = tmp_path / "elsewhere" / "shot"
    moved.parent.mkdir()
    shutil.move(baked, moved)
    shutil.rmtree(project)  # the scene and its meshes are gone

    res = capilla("mesh", str(moved), "--progress", "none")
    assert res.returncode == 0, res.stderr
    res = capilla("export", str(moved), "--progress", "none")
    assert res.returncode == 0 and "left out" not in res.stderr, res.stderr
    stage = Usd.Stage.Open(str(moved / "fluid.usdc"))
    tank = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/tank"))
    assert len(tank.GetPointsAttr().Get()) >= 8
    assert [c["name"] for c in colliders(Cache(moved)) if "skipped" not in c] == ["tank"]
    res = capilla("preview", str(moved), "-o", str(tmp_path / "p.png"), "--size", "160x90")
    assert res.returncode == 0 and "left out" not in res.stderr, res.stderr

    res = capilla("bake", str(moved / "scene.toml"), "--resume", "--threads", "2")
    assert res.returncode == 0, res.stderr
    c = Cache(moved)
    assert c.frames() == [1, 2, 3, 4] and c.manifest().complete
    for f in range(1, 5):
        assert c.particles(f).read_bytes() == Cache(reference).particles(f).read_bytes(), f
