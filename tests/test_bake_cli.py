"""End-to-end `capilla bake`: the cache contract, bad scenes, existing caches, resume."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from conftest import run_capilla as capilla
from harness import tank_scene

from baker import cache as cache_io
from baker import scene_io
from baker.errors import SceneError
from plugin.cli import main

SMALL = tank_scene("small", 5)


@pytest.fixture
def small_scene(tmp_path: Path) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(SMALL)
    return path


@pytest.mark.slow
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
    assert manifest["scene_sha256"] == scene_io.scene_sha256(
        scene_io.validate(scene_io.read_document(cache / "scene.toml"))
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


@pytest.mark.slow
def test_resume_after_sigkill_is_bitwise_identical(small_scene: Path, tmp_path: Path):
    """Killed after its first and after its third frame (not after a delay, which on a slow or
    busy machine can fall before the first frame and compare two fresh bakes)."""
    ref = tmp_path / "ref"
    assert capilla("bake", str(small_scene), "--cache", str(ref), "--threads", "2").returncode == 0
    for after in (1, 3):
        cache = tmp_path / f"killed{after}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "plugin.cli", "bake", str(small_scene)]
            + ["--cache", str(cache), "--threads", "2"],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 120
        while len(cache_io.baked_frames(cache)) < after and proc.poll() is None:
            assert time.monotonic() < deadline, "the bake wrote no frame in 120 s"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if proc.returncode != -signal.SIGKILL:
            pytest.fail(f"the bake ended ({proc.returncode}) before the kill after frame {after}")
        baked = cache_io.baked_frames(cache)
        assert after <= len(baked) < 5, baked
        for f in baked:
            cache_io.read_frame(cache, f)  # every frame present loads
        cache_io.read_manifest(cache)
        res = capilla("bake", str(small_scene), "--cache", str(cache), "--resume", "--threads", "2")
        assert res.returncode == 0, res.stderr
        for f in range(1, 6):
            a = cache_io.particles_path(ref, f).read_bytes()
            b = cache_io.particles_path(cache, f).read_bytes()
            assert a == b, f"frame {f} differs after a kill after frame {after}"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.slow
def test_stop_signal_checkpoints_and_exits_130(small_scene: Path, tmp_path: Path, signum):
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
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.fail("the bake finished before the signal arrived; make the scene longer")
    assert proc.returncode == 130, err
    assert "resume" in err
    res = capilla("bake", str(small_scene), "--cache", str(cache), "--resume")
    assert res.returncode == 0, res.stderr
    assert cache_io.baked_frames(cache) == [1, 2, 3, 4, 5]


TANK_BOX = 'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.4, 0.4, 0.6]'
FLUID_BOX = 'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.2, 0.4, 0.3]'
MESH_TANK = SMALL.replace(TANK_BOX, 'shape = "mesh"\npath = "tank.obj"')
MESH_FLUID = SMALL.replace(FLUID_BOX, 'shape = "mesh"\npath = "fluid.obj"')
NO_FLUID = SMALL.replace("[[fluid.source]]\n" + FLUID_BOX, "").replace(
    "particle_radius = 0.025", "particle_radius = 0.025\nsource = []"
)


def write_inputs(folder: Path) -> None:
    """Meshes the bad scenes point at: good ones, an open one, garbage, text, a folder."""
    import trimesh

    tank = trimesh.creation.box(extents=[0.4, 0.4, 0.6])
    tank.apply_translation([0.2, 0.2, 0.3])
    tank.export(folder / "tank.obj")
    block = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    block.apply_translation([0.15, 0.15, 0.15])
    block.export(folder / "fluid.obj")
    trimesh.Trimesh(block.vertices, block.faces[2:]).export(folder / "open.obj")
    (folder / "garbage.stl").write_bytes(np.random.default_rng(0).bytes(3000))
    (folder / "text.obj").write_text("these are my notes, not a mesh\n")
    (folder / "folder.obj").mkdir()
    (folder / "a_file").write_text("")


def _sub(old: str, new: str, text: str = SMALL) -> str:
    assert old in text, old
    return text.replace(old, new)


# (label, scene text, scene file name, extra arguments, what the message must say)
BAD = [
    ("toml syntax", "[scene\nname = 1", "", [], "TOML syntax error"),
    ("json syntax", '{"scene": {"name": "x",}', "scene.json", [], "JSON syntax error"),
    ("unknown key", _sub("[fluid]", "[fluid]\ncolour = 3"), "", [], "fluid.colour: unknown key"),
    ("missing section", "[scene]\nname = 'x'\n", "", [], "fluid: required key is missing"),
    (
        "wrong type",
        _sub("particle_radius = 0.025", 'particle_radius = "big"'),
        "",
        [],
        "fluid.particle_radius",
    ),
    (
        "negative radius",
        _sub("particle_radius = 0.025", "particle_radius = -1.0"),
        "",
        [],
        "fluid.particle_radius",
    ),
    (
        "zero radius",
        _sub("particle_radius = 0.025", "particle_radius = 0"),
        "",
        [],
        "fluid.particle_radius",
    ),
    ("frames reversed", _sub("frames = [1, 5]", "frames = [5, 1]"), "", [], "scene.frames"),
    ("fps 0", _sub("fps = 24", "fps = 0"), "", [], "scene.fps"),
    ("bool as number", _sub("inside = true", "inside = 3"), "", [], "boundary[0].inside"),
    (
        "unknown shape",
        _sub(
            'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.2',
            'shape = "cone"\nmin = [0.0, 0.0, 0.0]\nmax = [0.2',
        ),
        "",
        [],
        "fluid.source[0]",
    ),
    (
        "dt floor above ceiling",
        SMALL + "\n[time_step]\ndt_min = 0.01\n",
        "",
        [],
        "time_step: dt_min must be below dt_max",
    ),
    (
        "capillary bound under dt_min",
        _sub("cohesion = 1.0, curvature = 1.0", "cohesion = 100.0, curvature = 100.0")
        + "\n[time_step]\ndt_min = 0.001\n",
        "",
        [],
        "time_step.capillary: the capillary bound",
    ),
    ("missing mesh", _sub("tank.obj", "nope.obj", MESH_TANK), "", [], "boundary[0].path"),
    (
        "mesh is a folder",
        _sub("tank.obj", "folder.obj", MESH_TANK),
        "",
        [],
        "is a folder, not a regular file",
    ),
    (
        "unreadable mesh",
        _sub("tank.obj", "garbage.stl", MESH_TANK),
        "",
        [],
        "is not a valid .stl mesh",
    ),
    ("not a mesh", _sub("tank.obj", "text.obj", MESH_TANK), "", [], "holds no triangles"),
    (
        "open fluid mesh",
        _sub("fluid.obj", "open.obj", MESH_FLUID),
        "",
        [],
        "is not watertight",
    ),
    ("empty fluid", NO_FLUID, "", [], "fluid.source: the scene has no fluid"),
    (
        "source smaller than a particle",
        _sub("max = [0.2, 0.4, 0.3]", "max = [0.01, 0.01, 0.01]"),
        "",
        [],
        "fluid.source[0]: this source holds no fluid particle",
    ),
    (
        "fluid outside",
        _sub(FLUID_BOX, 'shape = "box"\nmin = [5.0, 5.0, 5.0]\nmax = [6.0, 6.0, 6.0]'),
        "",
        [],
        "fluid.source[0]: this fluid lies entirely outside scene.domain",
    ),
    ("swallowed", _sub("inside = true", "inside = false"), "", [], "swallow"),
    ("unwritable cache", SMALL, "", ["--cache", "{dir}/a_file/cache"], "output.cache"),
    ("unknown --set key", SMALL, "", ["--set", "fluid.viscosty=1"], "fluid.viscosty"),
    ("bad --set value", SMALL, "", ["--set", "fluid.viscosity=-1"], "fluid.viscosity"),
    ("--frames outside", SMALL, "", ["--frames", "3:9"], "outside the scene's frames"),
    (
        "--set through a value",
        "fluid = 3\n[scene]\nname = 'x'\n",
        "",
        ["--set", "fluid.viscosity=1"],
        "fluid.viscosity: --set: fluid is 3 in the scene, not a table",
    ),
]
# These also run end to end, in a subprocess as a user runs them: syntax, model validation,
# --set, a mesh on disk, the cache folder, the sources' placement.
END_TO_END = {
    "toml syntax",
    "unknown key",
    "--set through a value",
    "missing mesh",
    "unwritable cache",
    "fluid outside",
}


assert END_TO_END <= {b[0] for b in BAD}


def _bad_case(tmp_path: Path, text: str, name: str, extra: list[str]) -> tuple[Path, list[str]]:
    write_inputs(tmp_path)
    path = tmp_path / (name or "scene.toml")
    path.write_text(text)
    args = [a.replace("{dir}", str(tmp_path)) for a in extra]
    if "--cache" not in args:
        args += ["--cache", str(tmp_path / "c")]
    return path, args


@pytest.mark.parametrize("label,text,name,extra,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_scenes_exit_2_with_key_path(tmp_path: Path, capsys, label, text, name, extra, needle):
    """In-process through the CLI's main: the status, and the one-line message on stderr. An
    error that is not a known one would propagate here (as a traceback would end a process)."""
    path, args = _bad_case(tmp_path, text, name, extra)
    capsys.readouterr()
    assert main(["bake", str(path), *args]) == 2, label
    captured = capsys.readouterr()
    message = captured.err.strip()
    assert needle in message and str(path) in message, message
    assert message.startswith("capilla: error: ") and "\n\n" not in message, message
    assert captured.out == ""
    assert not (tmp_path / "c").exists(), "a bad scene must leave no cache folder"


@pytest.mark.parametrize(
    "label,text,name,extra,needle",
    [b for b in BAD if b[0] in END_TO_END],
    ids=[b[0] for b in BAD if b[0] in END_TO_END],
)
@pytest.mark.slow
def test_bad_scenes_exit_2_end_to_end(tmp_path: Path, label, text, name, extra, needle):
    path, args = _bad_case(tmp_path, text, name, extra)
    res = capilla("bake", str(path), *args)
    assert res.returncode == 2, (label, res.stderr)
    assert needle in res.stderr and str(path) in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    message = res.stderr.strip()
    assert message.startswith("capilla: error: ") and "\n\n" not in message, message
    assert not (tmp_path / "c").exists(), "a bad scene must leave no cache folder"


def test_scene_docs_are_current():
    committed = (ROOT / "docs/scene.md").read_text()
    assert committed == scene_io.docs_markdown(), "run `make docs` to regenerate docs/scene.md"


def test_json_scene_and_overrides(tmp_path: Path):
    import tomllib

    doc = tomllib.loads(SMALL)
    (tmp_path / "s.json").write_text(json.dumps(doc))
    (tmp_path / "s.toml").write_text(SMALL)
    overrides = ["fluid.viscosity=0.02", "boundary[0].adhesion=2.5"]
    scene, _ = scene_io.load(tmp_path / "s.json", overrides)
    assert scene.fluid.viscosity == 0.02 and scene.boundary[0].adhesion == 2.5
    # The same keys in JSON and TOML are the same scene, down to the cache's hash.
    as_toml, _ = scene_io.load(tmp_path / "s.toml", overrides)
    assert scene == as_toml and scene_io.scene_sha256(scene) == scene_io.scene_sha256(as_toml)
    # A mistake in the JSON scene names the JSON file and the key.
    doc["fluid"]["viscosity"] = "thick"
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(SceneError) as err:
        scene_io.load(tmp_path / "bad.json")
    assert str(err.value).startswith(f"{tmp_path / 'bad.json'}: fluid.viscosity: ")


FALLS_OUT = """
[scene]
name = "falls_out"
fps = 24
frames = [1, 12]
domain = { min = [-1.0, -1.0, 0.0], max = [1.0, 1.0, 1.0] }

[fluid]
particle_radius = 0.025
viscosity = 0.0

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.3]
max = [0.2, 0.2, 0.5]
"""


@pytest.mark.slow
def test_particles_leaving_the_domain_are_removed_and_counted(tmp_path: Path):
    scene = tmp_path / "scene.toml"
    scene.write_text(FALLS_OUT)
    cache = tmp_path / "cache"
    assert capilla("bake", str(scene), "--cache", str(cache)).returncode == 0
    manifest = cache_io.read_manifest(cache)
    stats = manifest["frame_stats"]
    n0 = stats["0001"]["particles"]
    assert manifest["removed_particles"] == n0 == 64
    # Free fall from z = 0.3 m (lowest layer) and 0.45 m (highest) to the domain floor at z = 0:
    # the first particle leaves at t = sqrt(2 * 0.3 / g) = 0.247 s (frame 6.9), the last at
    # 0.303 s (frame 8.3).
    g = 9.81
    first_out = 1 + int(np.ceil(24 * np.sqrt(2 * 0.3 / g)))
    last_out = 1 + int(np.ceil(24 * np.sqrt(2 * 0.45 / g)))
    removed = {int(k): v["removed_total"] for k, v in stats.items()}
    assert all(removed[f] == 0 for f in range(1, first_out))
    assert 0 < removed[first_out] < n0 and removed[last_out] == n0
    for f in range(1, 13):
        d = cache_io.read_frame(cache, f)
        assert len(d["id"]) == n0 - removed[f] == stats[f"{f:04d}"]["particles"]
        assert set(d["id"]) <= set(range(n0))


MESH_SOURCE = """
[scene]
name = "mesh_drop"
fps = 24
frames = [1, 7]
domain = { min = [-1.0, -1.0, -1.0], max = [1.0, 1.0, 1.5] }

[fluid]
particle_radius = 0.025

[[fluid.source]]
shape = "mesh"
path = "ball.obj"
"""


@pytest.mark.slow
def test_a_watertight_mesh_source_fills_with_fluid_that_falls_freely(tmp_path: Path):
    """An icosphere of radius 0.2 m (r = 25 mm): the lattice inside it, about its volume in
    particles, and a block in free fall (no boundary: its centre of mass falls g t^2 / 2)."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.2)
    ball.apply_translation([0.0, 0.0, 1.0])
    ball.export(tmp_path / "ball.obj")
    scene = tmp_path / "scene.toml"
    scene.write_text(MESH_SOURCE)
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--cache", str(cache), "--threads", "2")
    assert res.returncode == 0, res.stderr
    start, end = cache_io.read_frame(cache, 1), cache_io.read_frame(cache, 7)
    x0 = start["position"].astype(float)
    spacing = 0.05
    assert abs(len(x0) - ball.volume / spacing**3) < 0.1 * ball.volume / spacing**3
    assert ball.contains(x0).all()
    gaps = np.linalg.norm(x0[:, None] - x0[None], axis=-1) + np.eye(len(x0))
    assert abs(gaps.min() - spacing) < 1e-6  # on the particle lattice
    assert len(end["id"]) == len(x0) and set(end["id"]) == set(start["id"])
    t = 6 / 24
    fall = x0[:, 2].mean() - end["position"][:, 2].astype(float).mean()
    assert abs(fall - 9.81 * t**2 / 2) < 0.01, fall
