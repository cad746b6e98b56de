"""How fast a bake on Blender's own Python starts: the extension zip installed into a fresh
Blender user folder, the test drop (tests/blender/scenes.py) baked once (the first bake, which
compiles the kernels) and then RUNS times more, each into a new cache.

Run it with a bpy venv's Python from the repository root (after `make blender-extension`):

    NUMBA_NUM_THREADS=2 .venv-bpy50/bin/python bench/portable_start.py [--runs 3] [--zip Z]

A bake's start is timed from the request (the Bake operator) to the child's first frame (the
scene's state at its first frame, written before any step) and to its `start` event (the first
step done), as the runner's reader thread saw the lines arrive (runner.BakeJob.first_frame_s,
start_s); cpu_s is the bake process's CPU time, all of it (4 frames), and cpu_to_frame,start
its CPU time up to those two events. A zip built before the
`start` event gives only the first frame, timed here by polling every 5 ms. The load average
and the CPU are printed: the wall times move with what else runs on the machine
(bench/RESULTS.md)."""

from __future__ import annotations

import argparse
import datetime
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULE = "bl_ext.user_default.capilla"


def _args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    found = sorted((ROOT / "dist").glob("capilla-*-linux_x64.zip"))
    p.add_argument("--zip", type=Path, default=found[-1] if found else None)
    p.add_argument("--runs", type=int, default=3, help="later bakes to time (default 3)")
    p.add_argument("--user-folder", type=Path, help="BLENDER_USER_RESOURCES (default: a new one)")
    return p.parse_args()


def _bake(ext, scene, cache: Path) -> dict:
    """A non-blocking bake polled to its end: its timings, compile count and console lines."""
    import bpy

    scene.capilla.cache_dir = str(cache)
    cpu0 = _children_cpu()
    t0 = time.monotonic()
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = ext.ops.session.jobs.get(cache)
    polled_frame = cpu_frame = cpu_start = None
    while job.poll():
        if polled_frame is None and job.frame is not None:
            polled_frame, cpu_frame = time.monotonic() - t0, _process_cpu(job.proc.pid)
        if cpu_start is None and getattr(job, "start_s", None) is not None:
            cpu_start = _process_cpu(job.proc.pid)
        time.sleep(0.005)
    assert job.state == "DONE", job.message
    return {
        "start_s": getattr(job, "start_s", None),
        "first_frame_s": getattr(job, "first_frame_s", None) or polled_frame,
        "total_s": time.monotonic() - t0,
        "cpu_s": _children_cpu() - cpu0,
        "cpu_frame_s": cpu_frame,
        "cpu_start_s": cpu_start,
        "compiled": job.compiled,
        "lines": list(getattr(job, "frame_lines", [])),
    }


def _process_cpu(pid: int) -> float | None:
    """The running process's user and system CPU s so far (/proc/PID/stat), at most 5 ms
    after the event it is read for."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children_cpu() -> float:
    """User and system CPU s of the ended children (poll() reaps the bake): a figure that moves
    less with the load than the wall times do."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _seconds(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def main() -> int:
    args = _args()
    if args.zip is None or not args.zip.is_file():
        sys.exit("portable_start: no extension zip: run `make blender-extension` or pass --zip")
    folder = args.user_folder or Path(tempfile.mkdtemp(prefix="capilla-bur-"))
    os.environ["BLENDER_USER_RESOURCES"] = str(folder)  # read when bpy is imported
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
    sys.path.insert(0, str(ROOT / "bench"))
    import bpy
    from common import cpu_model
    from scenes import drop_on_plane

    installed = folder / "extensions" / "user_default" / "capilla"
    if installed.is_dir():  # a reinstall would change the files' times: Numba compiles again
        print(f"# reusing the extension installed in {folder} (--zip is not installed)")
    else:
        bpy.ops.extensions.package_install_files(
            filepath=str(args.zip), repo="user_default", enable_on_install=True
        )
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_enable(module=MODULE)
    bpy.context.preferences.addons[MODULE].preferences.capilla_executable = ""
    ext = sys.modules[MODULE]
    work = Path(tempfile.mkdtemp(prefix="capilla-start-"))
    scene = drop_on_plane(work, frames=4)
    print(
        f"# {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, "
        f"{os.cpu_count()} cores, bpy {bpy.app.version_string}, {args.zip.name}, "
        f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '-')}"
    )
    # What a Blender session's first Bake runs before its bake: the executable's check and the
    # question whether its `bake` takes --blend-file (ops.py asks each once per session).
    cpu0, t0 = _children_cpu(), time.monotonic()
    ext.ops.session.check(bpy.context)
    ext.ops.session.accepts(ext.runner.BLENDER_PYTHON, "--blend-file")
    print(
        f"# the session's checks before its first bake: {time.monotonic() - t0:.2f} s, "
        f"{_children_cpu() - cpu0:.2f} s CPU"
    )
    print("bake    first_frame_s  start_s  total_s  cpu_s  cpu_to_frame,start  compiled  load")
    for run in range(args.runs + 1):
        load = os.getloadavg()[0]
        got = _bake(ext, scene, work / f"cache_{run}")
        name = "first" if run == 0 else f"later{run}"
        print(
            f"{name:7s} {_seconds(got['first_frame_s']):>13s}  {_seconds(got['start_s']):>7s}"
            f"  {got['total_s']:7.2f}  {got['cpu_s']:5.2f}  {_seconds(got['cpu_frame_s']):>12s}"
            f",{_seconds(got['cpu_start_s']):5s}  {got['compiled']:8d}  {load:.2f}",
            flush=True,
        )
        if run == 0:
            for line in got["lines"]:
                if "compiling" in line:
                    print(f"    console: {line}")
            # The meshing warm-up the first bake started beside it would share the cores with
            # the later bakes: they are timed after it.
            t0 = time.monotonic()
            ext.runner._wait_for_warmups()
            print(f"    (waited {time.monotonic() - t0:.1f} s for the meshing warm-up)")
    ext.ops.stop_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
