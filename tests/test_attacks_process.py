"""Attacks by the machine and by other processes: a bake killed (SIGKILL) and resumed, stopped
(SIGTERM, SIGINT), two writers at one cache (a bake and a second bake, a mesher and free), a
mesher with worker processes killed, a mesher interrupted.

Deeper runs elsewhere: tests/test_survival.py (SIGKILL inside a frame's and a checkpoint's
write, each resumed bitwise; a full disk at a frame; a live and a dead bake's lock),
tests/test_bake_cli.py (SIGKILL after frames 1 and 3, SIGTERM and SIGINT, each resumed),
tests/test_cache_safety.py (mesh and export in a loop beside a bake), tests/test_farm.py (a
wedge whose worker is killed resumes from its checkpoint, bitwise).
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from attacks import (
    SILENT,
    Attack,
    baked,  # noqa: F401 - the session's cache, a fixture
    descendants,
    end_group,
    frames_equal_reference,
    no_temporaries,
    params,
    run_attack,
    start_capilla,
    wait_for,
)

BAKE = ("bake", "{scene}", "--cache", "{cache}", "--threads", "1", "--progress", "none")
LONG = ("--set", "scene.frames=[1, 60]")  # a bake that is still running when the signal comes
# Fine voxels (the finest meshing allows, 1/16 of the particle radius is 0.0016 m): a frame
# takes seconds, so the attack lands while the mesher works.
FINE_MESH = ("mesh", "{cache}", "--force", "--voxel-size", "0.002", "--progress", "none")
# Finer still, so that the frames after the first take long enough for a signal sent once the
# first is recorded to arrive mid-run: at 0.002 m a fast meshing run finished all three first.
FINER_MESH = FINE_MESH[:4] + ("0.0016", "--kernel", "anisotropic", "--smooth", "20") + FINE_MESH[5:]


def frame_written(case, frame: int = 1):
    return lambda: (case.cache / "particles" / f"fluid_{frame:04d}.npz").exists()


def killed_after_frame_1(case) -> None:
    """Start a bake of the scene into the case's cache, SIGKILL it once frame 1 is written."""
    proc = start_capilla(case, [case.fill(a) for a in BAKE])
    wait_for(frame_written(case), proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the bake ended before the kill"
    assert not (case.cache / "particles" / "fluid_0003.npz").exists(), "nothing left to resume"


def signal_after_frame_1(signum: int):
    def during(case, proc) -> None:
        wait_for(frame_written(case), proc)
        proc.send_signal(signum)

    return during


def resumable(case, result) -> None:
    """What a stopped bake leaves: whole frames, a checkpoint, no temporaries, no lock."""
    no_temporaries(case, result)
    assert (case.cache / "checkpoint" / "state.npz").is_file()
    assert not (case.cache / "lock").exists()
    for p in (case.cache / "particles").glob("fluid_*.npz"):
        with np.load(p) as d:
            assert len(d["id"]) == len(d["position"]) > 0


def second_bake_running(case) -> None:
    """A long bake into the case's cache, running (its lock taken) while the command runs."""
    proc = start_capilla(case, [case.fill(a) for a in BAKE + LONG])
    wait_for(frame_written(case), proc)
    case.values["holder"] = str(proc.pid)


def mesher_stopped_mid_run(case) -> None:
    """`capilla mesh` on the case's cache, frozen (SIGSTOP) once it works on the cache: its lock
    taken, a temporary of its own in the cache, or its first frame recorded."""
    manifest = case.cache / "manifest.json"
    before = manifest.stat().st_mtime_ns
    proc = start_capilla(case, [case.fill(a) for a in FINE_MESH])
    case.cleanups.append(lambda: proc.send_signal(signal.SIGCONT))

    def working() -> bool:
        return (
            (case.cache / "lock").exists()
            or any(case.cache.rglob(f"*.tmp-{proc.pid}*"))
            or manifest.stat().st_mtime_ns != before
        )

    wait_for(working, proc)
    proc.send_signal(signal.SIGSTOP)
    case.values["holder"] = str(proc.pid)


def particles_intact(case, result) -> None:
    for f in (1, 2, 3):
        name = f"particles/fluid_{f:04d}.npz"
        assert (case.cache / name).read_bytes() == (case.reference / name).read_bytes(), name


def kill_parent_of_workers(case, proc) -> None:
    """Wait until the mesher has two workers at work, SIGKILL the mesher alone, and give its
    workers 15 s to follow; those still alive then are noted for the check and ended (they
    hold the command's output pipes open, which the harness reads to their end)."""

    def workers() -> set[int]:
        return {p for p in descendants(proc.pid) if _is_worker(p)}

    wait_for(lambda: len(workers()) >= 2, proc)
    time.sleep(2.0)  # into their first frames (each takes seconds at these voxels)
    found = workers()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 15
    while any(_alive(p) for p in found) and time.monotonic() < deadline:
        time.sleep(0.1)
    case.values["survivors"] = " ".join(str(p) for p in sorted(found) if _alive(p))
    end_group(proc)


def _is_worker(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"spawn_main" in f.read()  # multiprocessing's spawned workers
    except OSError:
        return False


def workers_gone(case, result) -> None:
    survivors = case.values["survivors"]
    assert not survivors, f"mesh workers {survivors} outlived their killed parent by 15 s"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def interrupt_mesher(case, proc) -> None:
    """SIGINT once this run has rewritten frame 1's mesh (its file newer than the process), with
    frames 2 and 3 still to come. Waiting for the manifest to change after reading it raced: on
    a loaded machine frame 1 could be recorded before the first read, and the next change was
    the run's last."""
    import psutil

    started = psutil.Process(proc.pid).create_time()
    first = case.cache / "mesh" / "fluid_0001.ply"

    def rewritten() -> bool:
        try:
            return first.stat().st_mtime >= started
        except FileNotFoundError:  # between the writer's unlink and rename
            return False

    wait_for(rewritten, proc)
    proc.send_signal(signal.SIGINT)


TABLE = [
    Attack(
        "sigkill-bake-after-frame-1-then-resume-bitwise",
        BAKE + ("--resume",),
        0,
        r"taking over the lock of {cache} left by dead process \d+",
        cache=None,
        setup=killed_after_frame_1,
        check=frames_equal_reference,
        slow=True,
    ),
    Attack(
        "sigterm-bake-checkpoints-and-exits-130",
        BAKE + LONG,
        130,
        r"interrupted at frame \d+.*--resume",
        cache=None,
        process=True,
        during=signal_after_frame_1(signal.SIGTERM),
        check=resumable,
        slow=True,
    ),
    Attack(
        "sigint-bake-checkpoints-and-exits-130",
        BAKE + LONG,
        130,
        r"interrupted at frame \d+.*--resume",
        cache=None,
        process=True,
        during=signal_after_frame_1(signal.SIGINT),
        check=resumable,
        slow=True,
    ),
    Attack(
        "second-bake-while-a-bake-runs",
        BAKE + LONG + ("--resume",),
        2,
        r"being baked by process {holder}",
        cache=None,
        setup=second_bake_running,
        slow=True,
    ),
    Attack(
        "free-all-while-mesh-runs",
        ("free", "{cache}", "--all"),
        2,
        r"{holder}",
        setup=mesher_stopped_mid_run,
        check=particles_intact,
        fails_on_main="free --all is not refused while `capilla mesh` runs (free does not take "
        "the writers' lock)",
    ),
    Attack(
        "free-from-frame-while-mesh-runs",
        ("free", "{cache}", "--from-frame", "2"),
        2,
        r"{holder}",
        setup=mesher_stopped_mid_run,
        check=particles_intact,
        slow=True,
        fails_on_main="as free --all: free does not take the writers' lock",
    ),
    Attack(
        "sigkill-mesh-with-2-workers",
        FINE_MESH + ("--workers", "2"),
        -signal.SIGKILL,
        SILENT,
        process=True,
        during=kill_parent_of_workers,
        check=workers_gone,
        timeout=90,
        fails_on_main="killing `capilla mesh --workers 2` leaves its worker processes running",
        slow=True,
    ),
    Attack(
        "sigint-mesh-exits-130-clean",
        FINER_MESH,
        130,
        r"interrupted",
        process=True,
        during=interrupt_mesher,
        check=no_temporaries,
        timeout=90,
        slow=True,
    ),
]


@pytest.mark.parametrize("attack", params(TABLE))
def test_process(attack, tmp_path, baked, capsys):  # noqa: F811 - the fixture
    run_attack(attack, tmp_path, baked, capsys)
