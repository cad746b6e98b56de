"""Re-baking from any frame (`capilla bake --from-frame N`), the kept checkpoints, the changes a
plain --resume accepts, and the manifest's scene ranges and blend file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_capilla as capilla

from baker import scene_io
from baker.bake import read_checkpoint
from baker.cache import Cache
from baker.solver import Simulation

# A small box of fluid falling onto a board: 20 frames, a kept checkpoint every 10.
SCENE = """
[scene]
name = "rebake"
fps = 24
frames = [1, 20]
[fluid]
particle_radius = 0.05
[[fluid.source]]
shape = "box"
min = [-0.3, -0.25, 0.1]
max = [0.3, 0.25, 0.4]
[[boundary]]
name = "board"
shape = "box"
min = [-1.0, -1.0, -0.2]
max = [1.0, 1.0, 0.0]
"""


@pytest.fixture
def baked(tmp_path: Path) -> tuple[Path, Path]:
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--cache", str(cache), "--blend-file", "shot.blend")
    assert res.returncode == 0, res.stderr
    return scene, cache


def _frames(cache: Path, frames) -> dict[int, bytes]:
    return {f: Cache(cache).particles(f).read_bytes() for f in frames}


def test_from_frame_keeps_earlier_frames_and_continues_from_the_kept_checkpoint(baked, tmp_path):
    scene, cache = baked
    c = Cache(cache)
    assert list(c.kept_checkpoints()) == [10, 20]  # checkpoint_every's default, 10
    before = _frames(cache, range(1, 21))
    kept = tmp_path / "state_0010.npz"
    shutil.copy(c.kept_checkpoint_path(10), kept)
    old_sha = c.manifest().scene_sha256

    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "11", "--set",
                  "fluid.viscosity=0.02")  # fmt: skip
    assert res.returncode == 0, res.stderr
    after = _frames(cache, range(1, 21))
    assert all(after[f] == before[f] for f in range(1, 11))  # bitwise unchanged
    assert all(after[f] != before[f] for f in range(11, 21))

    # The reference: the state after frame 10 stepped on with the new viscosity.
    shutil.copy(kept, c.checkpoint_path.with_name("reference.npz"))
    state, next_frame, _, _ = read_checkpoint(c, 0, c.checkpoint_path.with_name("reference.npz"))
    assert next_frame == 11
    new, _ = scene_io.load(cache / "scene.toml")
    assert new.fluid.viscosity == 0.02
    sim = Simulation(new, cache, state)
    for f in range(11, 21):
        while sim.state.t < new.frame_time(f):
            sim.step(new.frame_time(f))
        got = c.read_frame(f)
        assert sorted(got["id"].tolist()) == sorted(sim.state.ids.tolist())
        mine = dict(zip(sim.state.ids.tolist(), sim.state.x.astype(np.float32), strict=True))
        theirs = np.array([mine[i] for i in got["id"].tolist()])
        assert np.array_equal(theirs, got["position"]), f

    m = c.manifest()
    new_sha = m.scene_sha256
    assert new_sha != old_sha
    assert m.scene_ranges == [
        {"frames": [1, 10], "scene_sha256": old_sha},
        {"frames": [11, 20], "scene_sha256": new_sha},
    ]
    assert m.complete and sorted(m.frame_stats) == [f"{f:04d}" for f in range(1, 21)]
    assert Path(m.blend_file).is_absolute() and m.blend_file.endswith("/shot.blend")


def test_a_resume_refuses_a_changed_scene_naming_it_but_takes_more_frames(baked):
    scene, cache = baked
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--set",
                  "fluid.viscosity=0.02")  # fmt: skip
    assert res.returncode == 2
    assert "fluid.viscosity: 0.01 -> 0.02" in res.stderr and "--from-frame" in res.stderr
    before = _frames(cache, range(1, 21))
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--set",
                  "scene.frames=[1, 24]")  # fmt: skip
    assert res.returncode == 0, res.stderr
    c = Cache(cache)
    assert c.frames() == list(range(1, 25))
    assert _frames(cache, range(1, 21)) == before
    m = c.manifest()
    assert m.frames == [1, 24] and m.complete
    assert [r["frames"] for r in m.scene_ranges] == [[1, 20], [21, 24]]
    # Frames kept their first frame: a changed first frame is another simulation.
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--set",
                  "scene.frames=[2, 24]")  # fmt: skip
    assert res.returncode == 2 and "scene.frames" in res.stderr


def test_from_frame_needs_a_cache_and_a_frame_it_can_reach(baked, tmp_path):
    scene, cache = baked
    res = capilla("bake", str(scene), "--cache", str(tmp_path / "none"), "--from-frame", "3")
    assert res.returncode == 2 and "not a baked cache" in res.stderr
    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "30")
    assert res.returncode == 2 and "--from-frame 30" in res.stderr
    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "3", "--frames",
                  "3:5")  # fmt: skip
    assert res.returncode == 2 and "exclude each other" in res.stderr
    # Before the first kept checkpoint: from the scene's start, frames 1-2 untouched.
    before = _frames(cache, (1, 2))
    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "3", "--set",
                  "fluid.viscosity=0.02")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert _frames(cache, (1, 2)) == before
    assert list(Cache(cache).kept_checkpoints()) == [10, 20]  # the new scene's


def test_info_states_the_checkpoints_and_the_blend_file(baked):
    _, cache = baked
    res = capilla("info", str(cache), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["checkpoints"]["kept"] == [10, 20] and d["checkpoints"]["every"] == 10
    assert d["checkpoints"]["bytes_per_particle"] > 90
    assert d["blend_file"].endswith("shot.blend")
    assert "speed" in d["attributes"]["particles"]


def test_free_from_a_frame_takes_the_kept_checkpoints_and_ranges_past_it(baked):
    scene, cache = baked
    res = capilla("free", str(cache), "--from-frame", "15")
    assert res.returncode == 0, res.stderr
    c = Cache(cache)
    assert list(c.kept_checkpoints()) == [10]
    assert c.frames("wetness") == list(range(1, 15))
    assert [r["frames"] for r in c.manifest().scene_ranges] == [[1, 14]]
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume")
    assert res.returncode == 0, res.stderr
    assert list(c.kept_checkpoints()) == [10, 20] and c.frames("wetness") == list(range(1, 21))
    assert [r["frames"] for r in c.manifest().scene_ranges] == [[1, 20]]


def test_from_frame_refuses_a_checkpoint_the_new_scene_does_not_fit(baked):
    scene, cache = baked
    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "15", "--set",
                  "fluid.particle_radius=0.04")  # fmt: skip
    assert res.returncode == 2
    assert "fluid.particle_radius" in res.stderr and "first frame" in res.stderr
    res = capilla("bake", str(scene), "--cache", str(cache), "--from-frame", "1", "--set",
                  "fluid.particle_radius=0.04")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert [r["frames"] for r in Cache(cache).manifest().scene_ranges] == [[1, 20]]


def test_a_cache_resolved_with_another_checkpoint_interval_resumes(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.replace("frames = [1, 20]", "frames = [1, 4]"))
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--cache", str(cache), "--set", "output.checkpoint_every=1")
    assert res.returncode == 0, res.stderr
    assert list(Cache(cache).kept_checkpoints()) == [1, 2, 3, 4]
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--set",
                  "scene.frames=[1, 6]")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert Cache(cache).frames() == list(range(1, 7))
