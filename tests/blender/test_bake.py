"""Baking through the extension with the project's real capilla: the blocking path, the timer's
polling step on a live subprocess, cancel and resume (bitwise the uninterrupted bake), the bake
stopped when another file loads or Blender exits, and loading the results."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import MODULE, capilla_executable, poll_until
from scenes import ADHESION, RADIUS, drop_on_plane


def _particles(cache: Path, frame: int) -> dict[str, np.ndarray]:
    with np.load(cache / "particles" / f"fluid_{frame:04d}.npz") as data:
        return {k: data[k] for k in data.files}


def _ply_vertices(path: Path) -> int:
    with open(path, "rb") as f:
        for line in f:
            if line.startswith(b"element vertex"):
                return int(line.split()[2])
    raise AssertionError(f"{path}: no vertex element")


def _alive(pid: int) -> bool:
    """Running (a zombie that nobody reaped has exited: it counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _start(ext, scene) -> object:
    """A bake through the operator's non-blocking path; returns its job."""
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = ext.ops.session.jobs.get(ext.export.cache_folder(scene))
    assert job is not None and job.running
    return job


def test_blocking_bake_writes_a_complete_cache_with_blenders_settings(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=4)
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["complete"] is True
    assert manifest["frames"] == [1, 4] and len(manifest["frame_stats"]) == 4
    assert manifest["particle_radius"] == RADIUS
    assert manifest["fps"] == pytest.approx(24 / 1.001, rel=1e-12)
    # Frame 1 is the Water cube (0.2 m at z = 0.35) filled at spacing 2r, in world metres.
    first = _particles(cache, 1)["position"]
    assert len(first) == 4**3
    assert np.all(np.abs(first[:, :2]) < 0.1) and np.all(np.abs(first[:, 2] - 0.35) < 0.1)
    for frame in range(2, 5):
        assert len(_particles(cache, frame)["position"]) == len(first)
    doc = tomllib.loads((cache / "scene.toml").read_text())
    assert doc["fluid"]["particle_radius"] == RADIUS
    assert doc["scene"]["fps"] == pytest.approx(24 / 1.001, rel=1e-12)
    assert doc["scene"]["frames"] == [1, 4]
    (board,) = doc["boundary"]
    assert board["name"] == "Board" and board["adhesion"] == ADHESION
    assert not Path(board["path"]).is_absolute() and (cache / board["path"]).is_file()
    # The defaults the artist did not touch are the scene model's.
    assert doc["solver"]["max_density_error"] == 0.001
    assert scene.capilla.solver_max_density_error == pytest.approx(0.001)  # float32 in Blender
    # A second bake into the same cache is refused with a report: Resume or Free.
    with pytest.raises(RuntimeError, match="already holds a bake: Resume it, or Free it"):
        bpy.ops.capilla.bake(blocking=True)


def test_polling_step_reads_the_progress_of_a_running_bake(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=6)
    job = _start(ext, scene)
    # In Blender's UI this timer calls poll_jobs; the bpy module runs no timers, so the test does.
    assert bpy.app.timers.is_registered(ext.ops.poll_jobs)
    seen, intervals = [], []
    while True:
        intervals.append(ext.ops.poll_jobs())  # the timer's callback, called as the timer would
        if job.frame is not None and (not seen or seen[-1] != job.frame):
            seen.append(job.frame)
        if intervals[-1] is None:
            break
        assert job.running and intervals[-1] == ext.ops.POLL_INTERVAL
    assert job.state == "DONE" and job.returncode == 0
    assert seen == sorted(seen) and seen[-1] == 6
    assert job.frames_done == 6 and job.of == 6
    assert job.sim_time == pytest.approx(5 / (24 / 1.001), abs=1e-6)
    assert job.particles == 4**3
    frames = [e["frame"] for e in job.events if e["event"] == "frame"]
    assert frames == [1, 2, 3, 4, 5, 6] and job.events[-1]["event"] == "done"
    assert "baked 6 frames" in job.status_text


def test_cancel_then_resume_is_bitwise_the_uninterrupted_bake(ext, tmp_path):
    frames = 12
    scene = drop_on_plane(tmp_path, frames=frames)
    scene.capilla.cache_dir = str(tmp_path / "whole")
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}

    scene.capilla.cache_dir = str(tmp_path / "interrupted")
    job = _start(ext, scene)
    poll_until(lambda: not job.poll() or job.frames_done >= 2, interval=0.005)
    assert bpy.ops.capilla.cancel() == {"FINISHED"}
    poll_until(lambda: ext.ops.poll_jobs() is None)
    assert job.state == "CANCELLED" and job.returncode == 130, job.message
    assert "Resume continues" in job.message
    cache = tmp_path / "interrupted"
    assert len(list((cache / "particles").glob("fluid_*.npz"))) < frames
    assert (cache / "checkpoint").is_dir()
    assert bpy.ops.capilla.resume(blocking=True) == {"FINISHED"}
    assert json.loads((cache / "manifest.json").read_text())["complete"] is True
    for frame in range(1, frames + 1):
        a, b = _particles(tmp_path / "whole", frame), _particles(cache, frame)
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), (
                frame,
                key,
            )


def test_loading_another_file_interrupts_the_bake(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=200)
    job = _start(ext, scene)
    poll_until(lambda: not job.poll() or job.frames_done >= 1, interval=0.005)
    other = tmp_path / "other.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(other), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(other))
    assert job.proc.poll() is not None, "the bake outlived the file it belonged to"
    assert job.state == "CANCELLED" and job.returncode == 130
    assert (tmp_path / "capilla_drop" / "checkpoint").is_dir()


@pytest.mark.parametrize("how", ["exits", "is_killed"])
def test_blender_going_away_interrupts_the_bake(tmp_path, installed, how):
    """A Blender that quits (here: a Python process with bpy that returns) stops its bake with a
    checkpoint; one that is killed outright (SIGKILL: no handler runs) takes it down too, through
    the kernel's parent-death signal. No capilla process is left behind."""
    script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import bpy
        bpy.ops.preferences.addon_enable(module={MODULE!r})
        prefs = bpy.context.preferences.addons[{MODULE!r}].preferences
        prefs.capilla_executable = {capilla_executable()!r}
        from pathlib import Path
        from scenes import drop_on_plane
        scene = drop_on_plane(Path({str(tmp_path)!r}), frames=200)
        bpy.ops.capilla.bake(blocking=False)
        job = sys.modules[{MODULE!r}].ops.session.jobs.running()[0]
        while job.poll() and job.frames_done < 1:
            time.sleep(0.01)
        print("PID", job.proc.pid, flush=True)
        if {how!r} == "is_killed":
            import os, signal
            os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == (0 if how == "exits" else -9), result.stderr[-3000:]
    pid = int(result.stdout.split("PID", 1)[1].split()[0])
    cache = tmp_path / "capilla_drop"
    if how == "is_killed":  # nobody waits for it: it checkpoints, exits and is reaped by init
        poll_until(lambda: not (cache / "lock").exists(), timeout=120, interval=0.1)
        poll_until(lambda: not _alive(pid), timeout=30, interval=0.1)
    assert not _alive(pid), "capilla outlived Blender"
    assert (cache / "checkpoint").is_dir()
    manifest = json.loads((tmp_path / "capilla_drop" / "manifest.json").read_text())
    assert manifest["complete"] is False


def test_load_brings_the_volume_the_mesh_and_the_particles(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=4)
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}
    assert bpy.ops.capilla.load() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    loaded = [o for o in bpy.data.objects if o.get("capilla_cache") == str(cache)]
    (volume,) = [o for o in loaded if o.type == "VOLUME"]
    assert volume.data.is_sequence
    assert volume.data.frame_start == 1 and volume.data.frame_duration == 4
    assert volume.data.velocity_unit == "SECOND"
    (cloud,) = [o for o in loaded if o.type == "POINTCLOUD"]
    meshes = [o for o in loaded if o.type == "MESH"]
    assert len(meshes) == 1
    for frame in (2, 4):
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        volume.data.grids.load()
        assert {"surface", "vel"} <= {g.name for g in volume.data.grids}
        assert volume.data.velocity_grid == "vel"  # motion blur reads it, in m/s
        level_set = volume.data.grids["surface"]
        assert level_set.data_type == "FLOAT"
        assert Path(bpy.path.abspath(volume.data.grids.frame_filepath)).name == (
            f"fluid_{frame:04d}.vdb"
        )
        n = len(_particles(cache, frame)["position"])
        assert len(cloud.evaluated_get(depsgraph).data.points) == n
        verts = len(meshes[0].evaluated_get(depsgraph).data.vertices)
        assert verts == _ply_vertices(cache / "mesh" / f"fluid_{frame:04d}.ply") > 0
    # Loading again replaces the objects instead of piling them up.
    assert bpy.ops.capilla.load() == {"FINISHED"}
    again = [o for o in bpy.data.objects if o.get("capilla_cache") == str(cache)]
    assert len(again) == len(loaded)
    # Free asks first in the UI; here it runs `capilla free --all`. The loaded objects stay for
    # the next bake (tests/blender/test_render_ready.py).
    assert bpy.ops.capilla.free() == {"FINISHED"}
    assert not cache.exists()


def test_loaded_results_follow_the_bake_as_it_goes_on(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=10)
    job = _start(ext, scene)
    poll_until(lambda: not job.poll() or job.frames_done >= 3, interval=0.005)
    bpy.ops.capilla.cancel()
    poll_until(lambda: ext.ops.poll_jobs() is None)
    assert job.state == "CANCELLED"
    baked = job.frames_done
    assert bpy.ops.capilla.load() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    (volume,) = [o for o in bpy.data.objects if o.type == "VOLUME"]
    assert volume.data.frame_duration == baked < 10
    assert bpy.ops.capilla.resume(blocking=True) == {"FINISHED"}
    (volume,) = [o for o in bpy.data.objects if o.type == "VOLUME"]
    assert volume.data.frame_duration == 10
    (cloud,) = [o for o in bpy.data.objects if o.type == "POINTCLOUD"]
    scene.frame_set(10)
    n = len(_particles(cache, 10)["position"])
    assert len(cloud.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.points) == n
