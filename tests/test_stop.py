"""Stops without signals (baker/stop.py), on a real `capilla bake`: the cache's stop-request file
and the death of the process CAPILLA_PARENT_PID names each make the bake checkpoint and exit with
130, and the resume is bitwise the uninterrupted bake. These are how the Blender extension
cancels and how a bake outlives no Blender on platforms without POSIX signals."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT
from conftest import run_capilla as capilla
from test_bake_cli import SMALL

from baker import cache as cache_io
from baker import stop

FRAMES = 5
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    path.write_text(SMALL)
    return path


@pytest.fixture(scope="module")
def reference(scene_file: Path, tmp_path_factory) -> Path:
    cache = tmp_path_factory.mktemp("ref") / "cache"
    res = capilla("bake", str(scene_file), "--cache", str(cache), "--threads", "1")
    assert res.returncode == 0, res.stderr
    return cache


def _start(scene: Path, cache: Path, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "bake", str(scene), "--cache", str(cache)]
        + ["--threads", "1", "--progress", "none"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        env={**os.environ, **(env or {})},
    )


def _wait_for_frame(cache: Path, proc: subprocess.Popen, frame: int) -> None:
    deadline = time.monotonic() + 120
    while not cache_io.particles_path(cache, frame).exists():
        assert proc.poll() is None, f"the bake ended early: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "timed out waiting for the bake"
        time.sleep(0.005)


def _interrupted_then_resumed(scene: Path, cache: Path, proc: subprocess.Popen, reference: Path):
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "checkpoint written" in err
    assert (cache / cache_io.CHECKPOINT / cache_io.CHECKPOINT_FILE).is_file()
    done = cache_io.baked_frames(cache)
    assert done and done[-1] < FRAMES, done
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--threads", "1")
    assert res.returncode == 0, res.stderr
    for f in range(1, FRAMES + 1):
        a = cache_io.particles_path(reference, f).read_bytes()
        assert a == cache_io.particles_path(cache, f).read_bytes(), f"frame {f} differs"


def test_stop_request_file_checkpoints_and_the_resume_is_bitwise(scene_file, reference, tmp_path):
    cache = tmp_path / "cache"
    proc = _start(scene_file, cache)
    _wait_for_frame(cache, proc, 1)
    (cache / cache_io.STOP_REQUEST).touch()
    _interrupted_then_resumed(scene_file, cache, proc, reference)
    # Honoured, the request is gone, so the resume above was not stopped by it too.
    assert not (cache / cache_io.STOP_REQUEST).exists()


def test_the_bake_stops_when_its_parent_is_gone(scene_file, reference, tmp_path):
    parent = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        cache = tmp_path / "cache"
        proc = _start(scene_file, cache, {stop.PARENT_ENV: str(parent.pid)})
        _wait_for_frame(cache, proc, 1)
        assert proc.poll() is None  # a live parent lets it run
    finally:
        parent.kill()
        parent.wait()
    _interrupted_then_resumed(scene_file, cache, proc, reference)


def test_a_request_is_read_once_and_an_unset_parent_is_not_watched(tmp_path, monkeypatch):
    monkeypatch.delenv(stop.PARENT_ENV, raising=False)
    monkeypatch.setattr(stop, "_watches", {})
    monkeypatch.setattr(stop, "POLL_S", 0.0)
    assert stop.requested(tmp_path) == ""
    (tmp_path / cache_io.STOP_REQUEST).touch()
    assert stop.requested(tmp_path) == "a stop was requested"
    assert not (tmp_path / cache_io.STOP_REQUEST).exists()
    assert stop.requested(tmp_path) == "a stop was requested"  # stays stopped
