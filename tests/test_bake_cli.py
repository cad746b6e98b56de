"""End-to-end `capilla bake`: the cache contract, bad scenes, existing caches, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from conftest import run_capilla as capilla

from baker import cache as cache_io
from baker import scene as scene_model

SMALL = """
[scene]
name = "small"
fps = 24
frames = [1, 5]
domain = { min = [-0.1, -0.1, -0.1], max = [0.5, 0.5, 0.7] }

[fluid]
particle_radius = 0.025
surface_tension = { cohesion = 1.0, curvature = 1.0 }

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.2, 0.4, 0.3]

[[boundary]]
name = "tank"
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.4, 0.4, 0.6]
inside = true
"""


@pytest.fixture
def small_scene(tmp_path: Path) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(SMALL)
    return path


def test_bake_writes_the_cache_contract(small_scene: Path):
    cache = small_scene.parent / "cache"
    res = capilla("bake", str(small_scene), "--progress", "json", "--threads", "2")
    assert res.returncode == 0, res.stderr
    events = [json.loads(line) for line in res.stdout.splitlines()]
    assert [e["frame"] for e in events if e["event"] == "frame"] == [1, 2, 3, 4, 5]
    assert events[-1]["event"] == "done"
    assert all("eta_s" in e and "sim_time" in e for e in events if e["event"] == "frame")
    manifest = cache_io.read_manifest(cache)
    assert manifest["complete"] and manifest["frames"] == [1, 5]
    assert manifest["particle_radius"] == 0.025 and manifest["fps"] == 24
    assert sorted(manifest["frame_stats"]) == ["0001", "0002", "0003", "0004", "0005"]
    assert manifest["scene_sha256"] == scene_model.scene_sha256(
        scene_model.validate(scene_model.read_document(cache / "scene.toml"))
    )
    assert cache_io.baked_frames(cache) == [1, 2, 3, 4, 5]
    for f in range(1, 6):
        d = cache_io.read_frame(cache, f)
        assert d["position"].dtype == np.float32 and d["position"].shape[1] == 3
        assert d["velocity"].dtype == np.float32 and d["id"].dtype == np.uint32
        assert (
            len(np.unique(d["id"]))
            == len(d["id"])
            == manifest["frame_stats"][f"{f:04d}"]["particles"]
        )
    first, last = cache_io.read_frame(cache, 1), cache_io.read_frame(cache, 5)
    assert set(first["id"]) == set(last["id"])  # stable ids, nothing removed
    b = cache_io.read_boundary(cache)
    assert b["position"].dtype == np.float32 and len(b["volume"]) == len(b["position"]) > 500
    lines = [json.loads(x) for x in (cache / "stats.jsonl").read_text().splitlines()]
    assert {"t", "dt", "iterations", "density_error", "v_max", "a_max", "n"} <= set(lines[0])
    assert sum(manifest["frame_stats"][k]["steps"] for k in manifest["frame_stats"]) == len(lines)
    assert (cache / "checkpoint" / "state.npz").exists()
    assert not list(cache.rglob("*.tmp-*")) and not (cache / "lock").exists()

    # an existing cache is never overwritten without --resume
    again = capilla("bake", str(small_scene))
    assert again.returncode == 2 and "--resume" in again.stderr and "Traceback" not in again.stderr
    done = capilla("bake", str(small_scene), "--resume")
    assert done.returncode == 0 and "complete" in done.stderr


def test_resume_after_sigkill_is_bitwise_identical(small_scene: Path, tmp_path: Path):
    ref = tmp_path / "ref"
    assert capilla("bake", str(small_scene), "--cache", str(ref), "--threads", "2").returncode == 0
    for delay in (1.5, 2.2, 2.9):
        cache = tmp_path / f"killed{delay}"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "plugin.cli",
                "bake",
                str(small_scene),
                "--cache",
                str(cache),
                "--threads",
                "2",
            ],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        for f in cache_io.baked_frames(cache):
            cache_io.read_frame(cache, f)  # every frame present loads
        if (cache / "manifest.json").exists():
            cache_io.read_manifest(cache)
            res = capilla(
                "bake", str(small_scene), "--cache", str(cache), "--resume", "--threads", "2"
            )
            assert res.returncode == 0, res.stderr
        else:
            assert (
                capilla(
                    "bake", str(small_scene), "--cache", str(cache), "--threads", "2"
                ).returncode
                == 0
            )
        for f in range(1, 6):
            a = cache_io.particles_path(ref, f).read_bytes()
            b = cache_io.particles_path(cache, f).read_bytes()
            assert a == b, f"frame {f} differs after a kill at {delay} s"


def test_sigterm_checkpoints_and_exits_130(small_scene: Path, tmp_path: Path):
    cache = tmp_path / "term"
    proc = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "bake", str(small_scene), "--cache", str(cache)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while not cache_io.baked_frames(cache) and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.fail("the bake finished before SIGTERM arrived; make the scene longer")
    assert proc.returncode == 130, err
    assert "resume" in err
    res = capilla("bake", str(small_scene), "--cache", str(cache), "--resume")
    assert res.returncode == 0, res.stderr
    assert cache_io.baked_frames(cache) == [1, 2, 3, 4, 5]


BAD = [
    ("syntax", "[scene\nname = 1", "TOML syntax error"),
    ("unknown key", SMALL.replace("[fluid]", "[fluid]\ncolour = 3"), "fluid.colour: unknown key"),
    (
        "wrong type",
        SMALL.replace("particle_radius = 0.025", 'particle_radius = "big"'),
        "fluid.particle_radius",
    ),
    (
        "negative radius",
        SMALL.replace("particle_radius = 0.025", "particle_radius = -1.0"),
        "fluid.particle_radius",
    ),
    ("frames reversed", SMALL.replace("frames = [1, 5]", "frames = [5, 1]"), "scene.frames"),
    ("fps 0", SMALL.replace("fps = 24", "fps = 0"), "scene.fps"),
    (
        "missing mesh",
        SMALL.replace(
            'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.4, 0.4, 0.6]',
            'shape = "mesh"\npath = "nope.obj"',
        ),
        "boundary[0].path",
    ),
    (
        "fluid outside",
        SMALL.replace(
            "min = [0.0, 0.0, 0.0]\nmax = [0.2, 0.4, 0.3]",
            "min = [5.0, 5.0, 5.0]\nmax = [6.0, 6.0, 6.0]",
        ),
        "fluid.source[0]",
    ),
    ("swallowed", SMALL.replace("inside = true", "inside = false"), "swallow"),
]


@pytest.mark.parametrize("label,text,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_scenes_exit_2_with_key_path(tmp_path: Path, label: str, text: str, needle: str):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    res = capilla("bake", str(path), "--cache", str(tmp_path / "c"))
    assert res.returncode == 2, (label, res.stderr)
    assert needle in res.stderr and str(path) in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def test_bad_set_and_frames(small_scene: Path):
    res = capilla("bake", str(small_scene), "--set", "fluid.viscosty=1")
    assert res.returncode == 2 and "fluid.viscosty" in res.stderr
    res = capilla("bake", str(small_scene), "--frames", "3:9")
    assert res.returncode == 2 and "outside the scene's frames" in res.stderr


def test_scene_docs_are_current():
    committed = (ROOT / "docs/scene.md").read_text()
    assert committed == scene_model.docs_markdown(), "run `make docs` to regenerate docs/scene.md"


def test_json_scene_and_overrides(tmp_path: Path):
    import tomllib

    doc = tomllib.loads(SMALL)
    (tmp_path / "s.json").write_text(json.dumps(doc))
    scene, _ = scene_model.load(
        tmp_path / "s.json", ["fluid.viscosity=0.02", "boundary[0].adhesion=2.5"]
    )
    assert scene.fluid.viscosity == 0.02 and scene.boundary[0].adhesion == 2.5
    assert os.path.basename(str(tmp_path / "s.json")) == "s.json"
