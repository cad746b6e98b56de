"""`capilla mesh` under crashes, kills, other writers and hostile particle files: a frame's two
files become current together (or the record says the frame is not meshed), workers die with
their parent, the run holds the cache's lock, and a lying array header is exit 2."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_meshing import R, lattice_sphere, make_cache

from baker.cache import Cache, mesh_path, particles_path, read_manifest, surface_path
from meshing import vdb
from meshing.run import mesh_cache
from plugin.cli import main
from plugin.tools.cachetools import info

ROOT = Path(__file__).resolve().parents[1]

# `capilla mesh ARGS` with os.replace (the rename every cache write ends with) wrapped: at the
# first rename of a mesh file, ACTION happens. argv[1] is a marker file the test watches.
WRAPPED = """
import os, sys, time
real = os.replace
mark = sys.argv[1]
def replace(src, dst, *args, **kwargs):
    if str(dst).endswith(".ply") and os.path.exists(mark):
        ACTION
    return real(src, dst, *args, **kwargs)
os.replace = replace
from plugin.cli import main
sys.exit(main(sys.argv[2:]))
"""
# The machine dies between a frame's two renames (the VDB's is done, the PLY's is not).
CRASH = "os._exit(137)"
# The run stops there until the test removes the marker.
PAUSE = """open(mark + ".reached", "w").close()
        while os.path.exists(mark):
            time.sleep(0.02)"""


def wrapped(action: str, mark: Path, *args: str) -> list[str]:
    return [sys.executable, "-c", WRAPPED.replace("ACTION", action), str(mark), *args]


def two_frames(path: Path) -> Path:
    p = lattice_sphere(0.3)
    return make_cache(path, {1: (p, np.zeros_like(p)), 2: (p + np.float32(0.05), p * 0)})


def voxel_size(path: Path) -> float:
    return vdb.openvdb().read(str(path), "surface").transform.voxelSize()[0]


def test_crash_between_a_frames_renames_is_remeshed(tmp_path):
    """A run at another voxel size dies after frame 1's VDB rename, before its PLY's: the
    record no longer calls frame 1 meshed, `info` says so, and the next run re-meshes it to the
    same files a clean run gives."""
    cache = two_frames(tmp_path / "cache")
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    clean = {
        f: (surface_path(cache, f).read_bytes(), mesh_path(cache, f).read_bytes()) for f in (1, 2)
    }
    mark = tmp_path / "crash"
    mark.touch()
    res = subprocess.run(
        wrapped(CRASH, mark, "mesh", str(cache), "--voxel-size", str(R), "--frames", "1"),
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 137, res.stderr
    assert voxel_size(surface_path(cache, 1)) == pytest.approx(R)  # the new VDB, the old PLY
    assert mesh_path(cache, 1).read_bytes() == clean[1][1]
    assert sorted(read_manifest(cache)["meshing"]["frames"]) == ["0002"]
    assert meshing_problems(cache) == [
        "meshing record (2) differs from the meshed files on disk (1-2); `capilla mesh` "
        "re-meshes the difference"
    ]
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    for f in (1, 2):
        assert (surface_path(cache, f).read_bytes(), mesh_path(cache, f).read_bytes()) == clean[f]
    assert meshing_problems(cache) == []


def test_a_level_set_that_is_not_the_recorded_one_is_remeshed(tmp_path):
    """Frame 2's VDB replaced by one of another meshing (as a crash of an older capilla, or a
    copy, leaves it) beside its record and mesh: the ids disagree, the frame is re-meshed."""
    cache = two_frames(tmp_path / "cache")
    other = two_frames(tmp_path / "other")
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    assert main(["mesh", str(other), "--voxel-size", str(R), "--progress", "none"]) == 0
    clean = surface_path(cache, 2).read_bytes()
    surface_path(cache, 2).write_bytes(surface_path(other, 2).read_bytes())
    result = mesh_cache(cache)
    assert result["meshed"] == [2] and result["skipped"] == [1]
    assert surface_path(cache, 2).read_bytes() == clean


def meshing_problems(cache: Path) -> list[str]:
    """What `info` says about the meshing record (the synthetic cache has no bake records)."""
    return [p for p in info(cache)["problems"] if "meshing" in p]


def children(pid: int) -> list[int]:
    """Live processes whose parent is `pid` (from /proc/*/stat)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and alive(int(d.name)):
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """A process that is not gone and not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_killed_mesh_leaves_no_worker(tmp_path):
    """SIGKILL `capilla mesh --workers 2` once its workers are up: none outlives it by more
    than a few seconds (they used to go on meshing frames nothing would record, then idle), and
    none writes to the terminal."""
    p = lattice_sphere(0.5)
    cache = make_cache(
        tmp_path / "cache", {f: (p + np.float32(0.01 * f), p * 0) for f in range(1, 31)}
    )
    err = (tmp_path / "stderr").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "mesh", str(cache), "--workers", "2"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=err,
    )
    workers: list[int] = []
    everyone: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and proc.poll() is None and time.monotonic() < deadline:
            workers = [w for w in children(proc.pid) if b"spawn_main" in cmdline(w)]
            time.sleep(0.02)
        assert len(workers) == 2, "the two workers never started"
        everyone = children(proc.pid)  # the workers and multiprocessing's resource tracker
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while any(alive(w) for w in everyone) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [w for w in everyone if alive(w)] == []
        err.close()
        # Nothing on the terminal: the resource tracker removes the pool's semaphores quietly.
        assert (tmp_path / "stderr").read_text() == ""
    finally:
        for w in set(workers) | set(everyone):
            if alive(w):
                os.kill(w, signal.SIGKILL)


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def test_mesh_holds_the_writers_lock(tmp_path, capsys):
    """While `capilla mesh` writes, `free --all` and a second mesher are refused naming its pid,
    and nothing is freed; afterwards it is registered as a writer no more."""
    cache = two_frames(tmp_path / "cache")
    mark = tmp_path / "pause"
    mark.touch()
    proc = subprocess.Popen(
        wrapped(PAUSE, mark, "mesh", str(cache), "--progress", "none"),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not mark.with_name("pause.reached").exists() and proc.poll() is None:
            assert time.monotonic() < deadline, "the mesher never reached its first mesh file"
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        assert Cache(cache).writers() == [(proc.pid, "meshed")]
        capsys.readouterr()
        assert main(["free", str(cache), "--all"]) == 2
        assert f"meshed by process {proc.pid}" in capsys.readouterr().err
        assert particles_path(cache, 1).is_file() and (cache / "manifest.json").is_file()
        assert main(["mesh", str(cache), "--progress", "none"]) == 2
        err = capsys.readouterr().err
        assert f"being meshed by process {proc.pid}" in err and "Traceback" not in err
    finally:
        mark.unlink()
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert Cache(cache).writers() == []
    assert sorted(read_manifest(cache)["meshing"]["frames"]) == ["0001", "0002"]


HOLD_WRITING = """
import sys, time
from baker.cache import Cache
with Cache(sys.argv[1]).writing("baked"):
    print("holding", flush=True)
    time.sleep(60)
"""


def test_mesh_runs_beside_a_bake_and_past_a_dead_meshers_mark(tmp_path):
    """A bake writing the cache (the writers' lock held shared) does not stop a mesh run; the
    mark a SIGKILLed mesher left (.writing-PID of a dead process) does not either."""
    cache = two_frames(tmp_path / "cache")
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_WRITING, str(cache)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "holding\n"
        assert main(["mesh", str(cache), "--frames", "1", "--progress", "none"]) == 0
        assert Cache(cache).writers() == [(holder.pid, "baked")]
    finally:
        holder.kill()
        holder.wait()
    (cache / f".writing-{holder.pid}").write_text("meshed")  # as a SIGKILL leaves it
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    assert sorted(read_manifest(cache)["meshing"]["frames"]) == ["0001", "0002"]


def npz_claiming(rows: int, data_rows: int) -> bytes:
    """A particle file whose arrays' headers claim `rows` rows over `data_rows` rows of data."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for name, dtype, cols in (
            ("position", "<f4", (3,)),
            ("velocity", "<f4", (3,)),
            ("id", "<u4", ()),
        ):
            member = io.BytesIO()
            header = {"descr": dtype, "fortran_order": False, "shape": (rows, *cols)}
            np.lib.format.write_array_header_1_0(member, header)
            member.write(np.zeros((data_rows, *cols), dtype=dtype).tobytes())
            z.writestr(f"{name}.npy", member.getvalue())
    return buf.getvalue()


@pytest.mark.parametrize("workers", ["1", "2"])
def test_particle_header_of_1e12_rows_is_exit_2(tmp_path, capsys, workers):
    """A header claiming 10^12 rows over a few bytes: exit 2 naming the file and the array (it
    was a MemoryError), and the frame before it is meshed and recorded (with two workers it
    was meshing alongside)."""
    cache = two_frames(tmp_path / "cache")
    particles_path(cache, 2).write_bytes(npz_claiming(10**12, 4))
    assert main(["mesh", str(cache), "--workers", workers, "--progress", "none"]) == 2
    err = capsys.readouterr().err
    assert str(particles_path(cache, 2)) in err and "position" in err and "Traceback" not in err
    assert sorted(read_manifest(cache)["meshing"]["frames"]) == ["0001"]
    assert mesh_path(cache, 1).is_file() and not mesh_path(cache, 2).exists()


def test_compressed_particle_file_still_meshes(tmp_path):
    """The size check reads a compressed archive's headers too: np.savez_compressed's frame, as
    another writer may leave it, meshes."""
    cache = two_frames(tmp_path / "cache")
    with np.load(particles_path(cache, 2)) as d:
        arrays = {k: d[k] for k in d.files}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    particles_path(cache, 2).write_bytes(buf.getvalue())
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    assert mesh_path(cache, 2).is_file()


@pytest.mark.parametrize("failing", ["vdb", "ply"])
def test_a_full_disk_in_either_write_names_its_file_and_renames_neither(
    tmp_path, monkeypatch, failing
):
    """write_frame writes the VDB in a thread beside the PLY: a full disk in either write is
    DiskFull naming that file, and neither file (nor a temporary) is left."""
    import errno

    from baker.errors import DiskFull
    from meshing import run
    from meshing.surface import Settings, surface_from_particles

    settings = Settings.default(R)
    p = lattice_sphere(0.2)
    fs = surface_from_particles(p, np.zeros_like(p), settings)
    full = OSError(errno.ENOSPC, "No space left on device")
    if failing == "vdb":
        monkeypatch.setattr(vdb, "write_checked", lambda tmp, data: (_ for _ in ()).throw(full))
    else:
        real_open = open

        def open_(path, mode="r", *args, **kwargs):
            if ".ply.tmp-" in str(path):  # the PLY's temporary (baker/cache.py's temporary)
                raise full
            return real_open(path, mode, *args, **kwargs)

        monkeypatch.setattr(run, "open", open_, raising=False)
    surface_file, mesh_file = tmp_path / "fluid_0001.vdb", tmp_path / "fluid_0001.ply"
    with pytest.raises(DiskFull, match=(surface_file if failing == "vdb" else mesh_file).name):
        run.write_frame(surface_file, mesh_file, fs, settings)
    assert list(tmp_path.iterdir()) == []
