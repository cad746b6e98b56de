"""A damaged file never crashes a command: each cache file type in turn is truncated,
overwritten with random bytes or emptied, then every command runs on the cache. Each ends with
status 0 or 2, and 2 comes with a message naming the damaged file; none raises (in-process, an
unexpected exception would fail the test with its traceback); no other baked file is lost or
changed.

The commands run in this process through `plugin.cli.main` (a subprocess per command would
take minutes); `test_damaged_frame_end_to_end` checks a few through the real `capilla`.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_capilla as capilla

from plugin.cli import main

try:
    from tests.test_cache_safety import write_scene
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_safety import write_scene

FILES = {
    "manifest": "manifest.json",
    "particles": "particles/fluid_0002.npz",
    "boundary": "boundary.npz",
    "checkpoint": "checkpoint/state.npz",
    "stats": "stats.jsonl",
    "ply": "mesh/fluid_0002.ply",
    "vdb": "surface/fluid_0002.vdb",
}
# The commands that read the damaged file and so must end with status 2 (the others may
# succeed): a mesh run skips frames already meshed, info reads counts from the manifest.
MUST_FAIL = {
    "particles": {"preview", "export"},
    "checkpoint": {"bake"},
    "ply": {"preview", "export"},
    "vdb": {"export"},
    "stats": {"plot"},
}
DAMAGES = {
    "truncated": lambda data: data[: len(data) // 2],
    "random": lambda data: np.random.default_rng(len(data)).bytes(max(len(data), 64)),
    "empty": lambda data: b"",
}


@pytest.fixture(scope="module")
def baked(tmp_path_factory) -> Path:
    """Frames 1-2 of a 3-frame tank scene (a mesh collider in input/), meshed and exported."""
    folder = tmp_path_factory.mktemp("damaged")
    scene = write_scene(folder, last=3)
    cache = folder / "cache"
    for args in (
        ["bake", str(scene), "--frames", "1:2", "--threads", "2"],
        ["mesh", str(cache)],
        ["export", str(cache)],
    ):
        res = capilla(*args, "--progress", "none")
        assert res.returncode == 0, res.stderr
    return cache


def commands(cache: Path, out: Path) -> list[list[str]]:
    return [
        ["info", str(cache)],
        ["info", str(cache), "--json"],
        ["plot", str(cache), "-o", str(out / "stats.png"), "--size", "320x200"],
        ["preview", str(cache), "--frame", "2", "-o", str(out / "p.png"), "--size", "160x90"],
        ["export", str(cache), "--usd", str(out / "x.usdc"), "--progress", "none"],
        ["mesh", str(cache), "--progress", "none"],
        ["bake", str(cache / "scene.toml"), "--resume", "--threads", "2", "--progress", "none"],
        ["free", str(cache), "--meshes"],
    ]


def _baked_files(cache: Path) -> dict[str, bytes]:
    """The bake's own products, which no reading command may lose or change."""
    names = ["particles/fluid_0001.npz", "particles/fluid_0002.npz", "input/tank.obj"]
    names += ["boundary.npz", "scene.toml"]
    return {n: (cache / n).read_bytes() for n in names}


@pytest.mark.slow
@pytest.mark.parametrize("damage", list(DAMAGES))
@pytest.mark.parametrize("kind", list(FILES))
def test_every_command_survives_a_damaged_file(baked, tmp_path, capsys, kind, damage):
    cache = tmp_path / "cache"
    shutil.copytree(baked, cache)
    target = cache / FILES[kind]
    target.write_bytes(DAMAGES[damage](target.read_bytes()))
    before = {n: b for n, b in _baked_files(cache).items() if n != FILES[kind]}
    statuses = []
    failed = set()
    for args in commands(cache, tmp_path):
        capsys.readouterr()
        status = main(args)
        err = capsys.readouterr().err
        statuses.append(status)
        assert status in (0, 2), (args, status, err)
        assert "Traceback" not in err
        if status == 2:
            failed.add(args[0])
            assert target.name in err, (args, err)
            assert len(err) < 2000, "a library's message quoted in full"
        if args[0] != "free":  # free removes what it is asked to, by design
            for name, data in before.items():
                assert (cache / name).read_bytes() == data, (args, name)
    if kind == "manifest":
        assert set(statuses) == {2}  # nothing can be read without it
    else:
        assert 0 in statuses
    must = MUST_FAIL.get(kind, set())
    if kind == "stats" and damage == "truncated":
        must = set()  # a cut last line is the torn line of a killed bake: skipped, not damage
    assert must <= failed, (must, failed)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["particles", "manifest"])
def test_damaged_frame_end_to_end(baked, tmp_path, kind):
    """The real `capilla` (a subprocess): exit 2, the file named, no traceback."""
    cache = tmp_path / "cache"
    shutil.copytree(baked, cache)
    target = cache / FILES[kind]
    target.write_bytes(target.read_bytes()[:100])
    for args in (["export", str(cache)], ["preview", str(cache), "--frame", "2"]):
        res = capilla(*args)
        assert res.returncode == 2, res.stderr
        assert str(target) in res.stderr and "Traceback" not in res.stderr
