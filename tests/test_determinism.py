"""Bit-for-bit bakes (docs/method.md: repeatable for a given thread count, and the same for any
thread count): 1 and 2 threads, and a SIGKILLed bake with checkpoints every
third frame resumed from its last checkpoint."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT
from conftest import run_capilla as capilla
from test_bake_cli import SMALL

from baker import cache as cache_io

pytestmark = pytest.mark.slow


def _frames_bytes(cache: Path) -> dict[int, bytes]:
    return {f: cache_io.particles_path(cache, f).read_bytes() for f in cache_io.baked_frames(cache)}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict[int, bytes]]:
    """SMALL baked once with 2 threads."""
    folder = tmp_path_factory.mktemp("ref")
    scene = folder / "scene.toml"
    scene.write_text(SMALL)
    res = capilla("bake", str(scene), "--cache", str(folder / "cache"), "--threads", "2")
    assert res.returncode == 0, res.stderr
    frames = _frames_bytes(folder / "cache")
    assert sorted(frames) == [1, 2, 3, 4, 5]
    return scene, frames


def test_one_and_two_threads_bake_the_same_bits(reference, tmp_path):
    scene, ref = reference
    res = capilla("bake", str(scene), "--cache", str(tmp_path / "one"), "--threads", "1")
    assert res.returncode == 0, res.stderr
    assert _frames_bytes(tmp_path / "one") == ref
    stats1 = (tmp_path / "one" / "stats.jsonl").read_text().splitlines()
    assert len(stats1) > 5  # many steps, each of which had to agree


def test_one_and_two_threads_agree_on_the_drop_on_board(tmp_path):
    """The demo scene, coarse (r = 8 cm, 16 frames): a mesh board with adhesion and friction,
    cohesion and curvature; the coarse drop starts just above the board and lands on it."""
    scene = ROOT / "examples/drop_on_board/scene.toml"
    args = ["--set", "fluid.particle_radius=0.08", "--set", "scene.frames=[1, 16]"]
    for n in (1, 2):
        res = capilla(
            "bake", str(scene), "--cache", str(tmp_path / f"t{n}"), "--threads", str(n), *args
        )
        assert res.returncode == 0, res.stderr
    one, two = _frames_bytes(tmp_path / "t1"), _frames_bytes(tmp_path / "t2")
    assert sorted(one) == list(range(1, 17)) and one == two
    lowest = [cache_io.read_frame(tmp_path / "t2", f)["position"][:, 2].min() for f in one]
    top, diameter = 1.1, 0.16  # the board's top (z, m) and a particle's diameter
    assert lowest[0] > top + diameter  # it starts clear of the board,
    assert min(lowest) < top + diameter  # lands on it (centres within a diameter of its top)
    assert min(lowest) > top  # and never passes through it


def test_resume_from_an_older_checkpoint_redoes_frames_bitwise(reference, tmp_path):
    """Killed (SIGKILL, no chance to checkpoint) after frame 3 with checkpoint_every = 2, and the
    latest checkpoint replaced by the one kept after frame 2 (as if the kill had come before
    frame 3's was written): the resume redoes frame 3 (and 4 when it was baked) and must write
    the same bits, and the steps' stats of the redone frames once."""
    scene, ref = reference
    cache = tmp_path / "every2"
    proc = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "bake", str(scene), "--cache", str(cache)]
        + ["--threads", "2", "--set", "output.checkpoint_every=2"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while len(cache_io.baked_frames(cache)) < 3 and proc.poll() is None:
        assert time.monotonic() < deadline, "the bake wrote no third frame in 120 s"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.returncode != -signal.SIGKILL:
        pytest.fail(f"the bake ended ({proc.returncode}) before the kill after frame 3")
    baked = cache_io.baked_frames(cache)
    assert 3 <= len(baked) < 5, baked
    for f in baked:
        assert cache_io.particles_path(cache, f).read_bytes() == ref[f]
    c = cache_io.Cache(cache)
    # Unlinked first: the latest may still be the kept one itself (a hard link to it).
    c.checkpoint_path.unlink()
    shutil.copy(c.kept_checkpoint_path(2), c.checkpoint_path)
    res = capilla(
        "bake",
        str(scene),
        "--cache",
        str(cache),
        "--resume",
        "--threads",
        "2",
        "--set",
        "output.checkpoint_every=2",
    )
    assert res.returncode == 0, res.stderr
    assert _frames_bytes(cache) == ref
    manifest = cache_io.read_manifest(cache)
    assert manifest["complete"] and sorted(manifest["frame_stats"]) == [
        f"{f:04d}" for f in range(1, 6)
    ]
    steps = sum(s["steps"] for s in manifest["frame_stats"].values())
    assert len((cache / "stats.jsonl").read_text().splitlines()) == steps
