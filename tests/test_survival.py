"""Bakes that survive: kills inside a frame or checkpoint write, a full disk, instability, locks
and scenes too big for the machine, each on a real `capilla bake` process.

Kills land inside a write deterministically: the test puts a pipe (FIFO) where the bake will write
its temporary file, with a one-page buffer that the test never reads, so the writer blocks after
4 KiB of the file and is killed there. A full disk is the kernel's own ENOSPC from /dev/full,
linked in at the temporary's name.
"""

from __future__ import annotations

import array
import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from conftest import run_capilla as capilla
from test_bake_cli import SMALL

from baker import bake as bake_module
from baker import cache as cache_io
from baker import memory, scene_io
from baker.solver import Simulation

# A taller block than test_bake_cli's: its frame files (~6 KB) must exceed one pipe page, or the
# kernel writes them atomically and nothing is ever half-written.
SCENE = SMALL.replace("max = [0.2, 0.4, 0.3]", "max = [0.2, 0.4, 0.5]")
PIPE_PAGE = 4096


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    assert SCENE != SMALL
    path.write_text(SCENE)
    return path


@pytest.fixture(scope="module")
def reference(scene_file: Path, tmp_path_factory) -> Path:
    """An uninterrupted bake of the scene, for bitwise comparisons."""
    cache = tmp_path_factory.mktemp("ref") / "cache"
    res = capilla("bake", str(scene_file), "--cache", str(cache), "--threads", "2")
    assert res.returncode == 0, res.stderr
    return cache


def start_bake(scene: Path, cache: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "bake", str(scene), "--cache", str(cache)]
        + ["--threads", "2", "--progress", "none", *extra],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_until(condition, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the bake ended early ({proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("timed out waiting for the bake")
        time.sleep(0.005)


def plant_pipe(path: Path, proc: subprocess.Popen) -> tuple[int, int]:
    """A FIFO at `path` with a one-page buffer, opened for reading but never read: a writer of a
    longer file blocks after its first page. Returns the reading fd and the pipe's size."""
    deadline = time.monotonic() + 60
    while True:
        try:
            os.mkfifo(path)
            break
        except FileExistsError:  # the bake is writing that very file now: let it finish
            proc.send_signal(signal.SIGCONT)
            time.sleep(0.002)
            proc.send_signal(signal.SIGSTOP)
            assert time.monotonic() < deadline and proc.poll() is None
    reader = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    return reader, fcntl.fcntl(reader, fcntl.F_SETPIPE_SZ, PIPE_PAGE)


@contextlib.contextmanager
def frozen(proc: subprocess.Popen):
    """SIGSTOP the bake for the body of a `with`, so that a trap is laid for a write it has not
    begun (the test would race a running bake otherwise), then SIGCONT."""
    proc.send_signal(signal.SIGSTOP)
    try:
        yield
    finally:
        proc.send_signal(signal.SIGCONT)


def temporary(final: Path, proc: subprocess.Popen) -> Path:
    return final.with_name(f"{final.name}{cache_io.TMP_MARK}{proc.pid}")


def bytes_in_pipe(fd: int) -> int:
    buf = array.array("i", [0])
    fcntl.ioctl(fd, termios.FIONREAD, buf)
    return buf[0]


def assert_cache_readable(cache: Path, frames: list[int]) -> None:
    assert cache_io.baked_frames(cache) == frames
    for f in frames:
        cache_io.read_frame(cache, f)
    manifest = cache_io.read_manifest(cache)
    assert not manifest["complete"]


def assert_frames_identical(cache: Path, reference: Path) -> None:
    for f in range(1, 6):
        a = cache_io.particles_path(reference, f).read_bytes()
        assert a == cache_io.particles_path(cache, f).read_bytes(), f"frame {f} differs"


def resume_and_compare(scene: Path, cache: Path, reference: Path) -> str:
    res = capilla("bake", str(scene), "--cache", str(cache), "--resume", "--threads", "2")
    assert res.returncode == 0, res.stderr
    assert_frames_identical(cache, reference)
    assert not [p for p in cache.rglob(f"*{cache_io.TMP_MARK}*")], "temporaries left behind"
    assert cache_io.read_manifest(cache)["complete"]
    return res.stderr


@pytest.mark.parametrize("target", ["frame", "checkpoint"])
@pytest.mark.slow
def test_sigkill_inside_a_write_then_resume_is_bitwise(scene_file, reference, tmp_path, target):
    cache = tmp_path / "cache"
    proc = start_bake(scene_file, cache)
    # The first checkpoint is written after frame 1.
    wait_until(lambda: cache_io.Cache(cache).checkpoint_path.exists(), proc)
    with frozen(proc):
        # Two frames ahead: the next one may be in its write already.
        frame = cache_io.baked_frames(cache)[-1] + 2
        assert frame <= 5, "the bake ran ahead of the test"
        final = (
            cache_io.particles_path(cache, frame)
            if target == "frame"
            else cache_io.Cache(cache).checkpoint_path
        )
        reader, pipe_size = plant_pipe(temporary(final, proc), proc)
    try:
        size = cache_io.Cache(reference).checkpoint_path.stat().st_size
        if target == "frame":
            size = cache_io.particles_path(reference, frame).stat().st_size
        assert size > pipe_size, "the file would fit in the pipe: nothing half-written"
        wait_until(lambda: bytes_in_pipe(reader) >= pipe_size, proc)  # blocked mid-write
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        os.close(reader)
    done = cache_io.baked_frames(cache)
    assert done, "the kill came before any frame: the resume would compare two fresh bakes"
    if target == "frame":
        assert done == list(range(1, frame))
    assert_cache_readable(cache, done)
    # The last whole checkpoint loads.
    _, next_frame, _, _ = bake_module.read_checkpoint(cache_io.Cache(cache))
    assert next_frame <= done[-1] + 1
    resume_and_compare(scene_file, cache, reference)


@pytest.mark.slow
def test_full_disk_stops_with_status_3_and_resumes(scene_file, reference, tmp_path):
    cache = tmp_path / "cache"
    proc = start_bake(scene_file, cache)
    wait_until(lambda: cache_io.particles_path(cache, 1).exists(), proc)
    with frozen(proc):
        frame = cache_io.baked_frames(cache)[-1] + 2
        assert frame <= 5, "the bake ran ahead of the test"
        temporary(cache_io.particles_path(cache, frame), proc).symlink_to("/dev/full")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err
    assert "disk is full" in err and f"frame {frame}" in err and "--resume" in err
    assert "Traceback" not in err
    assert_cache_readable(cache, list(range(1, frame)))
    resume_and_compare(scene_file, cache, reference)


UNSTABLE = [
    (
        "runaway speed",
        ["scene.gravity=[0, 0, -1e6]", 'time_step.mode="fixed"', "time_step.dt=0.04"],
        "m/s (more than 1000 m/s)",
    ),
    (
        "dt below its floor",
        ["scene.gravity=[0, 0, -1000]", "time_step.dt_min=0.004"],
        "below time_step.dt_min",
    ),
    (
        "solver stuck",
        ["solver.max_iterations=2", "solver.max_density_error=1e-9", "scene.frames=[1, 12]"],
        "hit solver.max_iterations for 50 steps in a row",
    ),
]


@pytest.mark.parametrize("label,overrides,cause", UNSTABLE, ids=[u[0] for u in UNSTABLE])
@pytest.mark.slow
def test_instability_stops_with_status_3(scene_file, tmp_path, label, overrides, cause):
    cache = tmp_path / "cache"
    args = [x for o in overrides for x in ("--set", o)]
    res = capilla("bake", str(scene_file), "--cache", str(cache), *args)
    assert res.returncode == 3, (label, res.stderr)
    assert cause in res.stderr and "Traceback" not in res.stderr
    frame = int(res.stderr.split("unstable at frame ")[1].split()[0])
    assert "(t = " in res.stderr and "time_step.dt_max" in res.stderr
    assert_cache_readable(cache, list(range(1, frame)))


def test_nan_state_is_caught(scene_file):
    scene, _ = scene_io.load(scene_file)
    sim = Simulation(scene, scene_file.parent)
    st = sim.step(scene.frame_time(2))
    acc = bake_module.FrameAccumulator()
    bake_module._check_state(sim, st, acc, 2)  # a sane state passes
    sim.state.v[7, 1] = np.nan
    with pytest.raises(bake_module.BakeError, match="NaN or infinite"):
        bake_module._check_state(sim, st, acc, 2)


@pytest.mark.slow
def test_scene_too_big_for_the_machine_is_refused(scene_file, tmp_path):
    cache = tmp_path / "cache"
    res = capilla(
        "bake", str(scene_file), "--cache", str(cache), "--set", "fluid.particle_radius=2e-4"
    )
    assert res.returncode == 2, res.stderr
    need = float(res.stderr.split("needs about ")[1].split()[0])
    have = float(res.stderr.split("this machine has ")[1].split()[0])
    assert need > have > 0 and "GiB" in res.stderr and "fluid.particle_radius" in res.stderr
    assert not cache.exists(), "a refused scene must not create its cache"


def test_memory_estimate_counts_particles(scene_file):
    scene, _ = scene_io.load(scene_file)
    est = memory.estimate(scene, scene_file.parent)
    sim = Simulation(scene, scene_file.parent)
    # Sources are counted before the wall gap removes their outer layer; boundaries from area.
    assert len(sim.state.x) <= est.fluid_particles <= 2.0 * len(sim.state.x)
    assert 0.8 < est.boundary_particles / sim.boundary.count < 1.5
    finer, _ = scene_io.load(scene_file, ["fluid.particle_radius=0.0125"])
    finer = memory.estimate(finer, scene_file.parent)
    assert 7.0 < finer.fluid_particles / est.fluid_particles < 9.0  # (2x finer)^3


@pytest.mark.slow
def test_live_lock_refuses_a_second_bake(scene_file, tmp_path):
    cache = tmp_path / "cache"
    long_bake = ["--set", "scene.frames=[1, 500]"]
    proc = start_bake(scene_file, cache, *long_bake)
    try:
        wait_until(lambda: cache_io.particles_path(cache, 1).exists(), proc)
        second = capilla("bake", str(scene_file), "--cache", str(cache), "--resume", *long_bake)
        assert proc.poll() is None, "the first bake ended too soon"
    finally:
        proc.kill()
        proc.wait()
    assert second.returncode == 2, second.stderr
    assert f"process {proc.pid}" in second.stderr and "Traceback" not in second.stderr


@pytest.mark.slow
def test_lock_of_a_dead_bake_is_taken_over(scene_file, reference, tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead_pid = int(dead.stdout)
    (cache / "lock").write_text(str(dead_pid))
    res = capilla("bake", str(scene_file), "--cache", str(cache), "--threads", "2")
    assert res.returncode == 0, res.stderr
    assert f"taking over the lock of {cache} left by dead process {dead_pid}" in res.stderr
    assert not (cache / "lock").exists()
    assert_frames_identical(cache, reference)


def test_checkpoint_meta_round_trips(scene_file, tmp_path):
    scene, _ = scene_io.load(scene_file)
    sim = Simulation(scene, scene_file.parent)
    sim.step(scene.frame_time(2))
    acc = bake_module.FrameAccumulator(steps=3, dt_min=1e-3, dt_max=2e-3, stuck=4)
    cache = cache_io.Cache(tmp_path)
    bake_module.write_checkpoint(cache, sim.state, 2, acc, "abc")
    state, next_frame, acc2, sha = bake_module.read_checkpoint(cache)
    assert (next_frame, sha, acc2) == (2, "abc", acc)
    for name, arr in sim.state.arrays().items():
        assert np.array_equal(getattr(state, name), arr) and getattr(state, name).dtype == arr.dtype
    assert (state.t, state.steps, state.removed) == (
        sim.state.t,
        sim.state.steps,
        sim.state.removed,
    )
    assert json.loads(json.dumps(acc2.to_meta())) == acc.to_meta()
