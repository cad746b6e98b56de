"""The cache commands on a real (tiny) bake, not only on synthetic caches: info matches, a tank
scene exports and previews, and free leaves a cache that info and `bake --resume` accept."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_capilla as capilla
from harness import tank_scene
from matplotlib.image import imread
from pxr import Usd, UsdGeom

from baker.cache import baked_frames, read_frame, read_manifest

TANK = tank_scene("tank", 4, tension=False)


@pytest.mark.slow
def test_real_bake_info_export_preview_free_resume(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(TANK)
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--frames", "1:2", "--threads", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr

    res = capilla("info", str(cache), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["frames"]["baked"] == [1, 2] and d["complete"] is False and d["problems"] == []
    assert d["particles"]["per_frame"]["0002"] == len(read_frame(cache, 2)["id"])

    res = capilla("export", str(cache))
    assert res.returncode == 0, res.stderr
    stage = Usd.Stage.Open(str(cache / "fluid.usdc"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/Fluid/Particles"))
    assert len(pts.GetPointsAttr().Get(2)) == len(read_frame(cache, 2)["id"])
    # The tank's box, subdivided to show the wetness map it carries (plugin/export/wetness.py).
    tank = UsdGeom.Mesh(stage.GetPrimAtPath("/Colliders/tank"))
    assert len(tank.GetPointsAttr().Get()) > 8
    wetness = UsdGeom.PrimvarsAPI(tank.GetPrim()).GetPrimvar("wetness")
    assert len(wetness.Get(2)) == len(tank.GetPointsAttr().Get()) and max(wetness.Get(2)) == 1

    out = tmp_path / "tank.png"
    res = capilla("preview", str(cache), "-o", str(out), "--size", "320x180")
    assert res.returncode == 0, res.stderr
    img = imread(out)[..., :3]
    assert img.shape == (180, 320, 3) and img.std() > 0.03

    res = capilla("free", str(cache), "--meshes")
    assert res.returncode == 0, res.stderr
    assert not (cache / "fluid.usdc").exists() and "export" not in read_manifest(cache)
    res = capilla("bake", str(scene), "--resume", "--threads", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr
    assert baked_frames(cache) == [1, 2, 3, 4]
    res = capilla("info", str(cache), "--json")
    d = json.loads(res.stdout)
    assert d["complete"] is True and d["problems"] == [] and d["steps"] > 0
    assert np.isfinite(d["dt_s"]["min"])
