"""The extension on its own: the zip for this platform, installed into the session's fresh user
folder, bakes on Blender's Python (no capilla executable set, none on PATH, no .venv on the
child's path, Debian's pyopenvdb out of reach), compiles its kernels once into Blender's user
folder, meshes through Blender's `openvdb`, exports through Blender's `pxr`, loads, cancels
through the stop-request file and resumes bitwise. The other platforms' zips pass Blender's
validation and carry compiled wheels for their platform only. The runner path here is the one
every platform takes (only the Popen flags differ on Windows)."""

from __future__ import annotations

import importlib
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import MODULE, ROOT, poll_until, this_platform
from scenes import drop_on_plane

PLATFORMS = ("linux_x64", "windows_x64", "macos_arm64", "macos_x64")
# A compiled wheel's platform tag must name the zip's platform (Blender's blender_ext.py reads
# wheel names the same way: manylinux/musllinux -> linux, win -> windows, macosx -> macos).
WHEEL_PLATFORM = {
    "linux_x64": re.compile(r"^(manylinux\w*_x86_64|linux_x86_64)$"),
    "windows_x64": re.compile(r"^win_amd64$"),
    "macos_arm64": re.compile(r"^macosx_\d+_\d+_(arm64|universal2)$"),
    "macos_x64": re.compile(r"^macosx_\d+_\d+_(x86_64|universal2)$"),
}


@pytest.fixture
def portable(ext, monkeypatch):
    """No capilla executable set and none on PATH: the bake must run on Blender's Python."""
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.capilla_executable = ""
    path = [p for p in os.environ.get("PATH", "").split(os.pathsep) if p]
    path = [p for p in path if not (Path(p) / "capilla").exists() and ".venv" not in p]
    monkeypatch.setenv("PATH", os.pathsep.join(path))
    monkeypatch.delenv("PYTHONPATH", raising=False)
    assert shutil.which("capilla") is None
    return ext


def _child(_ext):
    child = importlib.import_module(f"{MODULE}.portable").child(MODULE)
    folders = child.env["PYTHONPATH"].split(os.pathsep)
    assert not [f for f in folders if Path(f).resolve() in (ROOT, ROOT / ".venv")], folders
    assert not [f for f in folders if "/.venv/" in f + "/"], folders
    return child


def _in_child(ext, code: str) -> str:
    child = _child(ext)
    proc = subprocess.run(
        [child.argv[0], "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **child.env},
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout.strip()


def _vdb_library_version(path: Path) -> tuple[int, int]:
    """The OpenVDB library version a .vdb's header records (after magic and file version)."""
    return struct.unpack("<II", path.read_bytes()[12:20])


def _bake_watching(ext, scene) -> tuple[object, list[str], float | None]:
    """A non-blocking bake polled to its end; (job, every status text, s to the first frame)."""
    started = time.monotonic()
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = ext.ops.session.jobs.get(ext.export.cache_folder(scene))
    texts, first = [], None
    while job.poll():
        if not texts or texts[-1] != job.status_text:
            texts.append(job.status_text)
        if first is None and job.frame is not None:
            first = time.monotonic() - started
        time.sleep(0.01)
    return job, texts, first


def test_blenders_python_has_what_the_bake_needs_and_nothing_of_the_venv(portable):
    out = _in_child(
        portable,
        "import importlib.util, pxr; from meshing import openvdb_binding; "
        "print(openvdb_binding.describe()); print(importlib.util.find_spec('pyopenvdb')); "
        "print(pxr.__file__)",
    )
    binding, debian, pxr_file = out.splitlines()[-3:]
    assert binding.startswith("openvdb 1"), binding  # Blender's (12 in bpy 4.5 and 5.0)
    assert debian == "None"
    assert "/bpy/" in pxr_file and "/python/lib/" in pxr_file, pxr_file  # Blender's own USD


def test_first_bake_compiles_once_then_meshes_exports_and_loads(portable, tmp_path):
    first_run = _child(portable).first_run
    scene = drop_on_plane(tmp_path, frames=4)
    job, texts, _ = _bake_watching(portable, scene)
    assert job.state == "DONE", job.message
    if first_run:  # the session's fresh user folder: this is the extension's first bake
        assert job.compiled > 0 and [e for e in job.events if e["event"] == "compile"]
        assert [t for t in texts if "compiling, once" in t], texts
    cache_folder = _child(portable).numba_cache
    assert cache_folder is not None and any(cache_folder.rglob("*.nbi"))
    assert str(cache_folder).startswith(bpy.utils.user_resource("EXTENSIONS"))

    # Load meshes (Blender's openvdb) and exports (Blender's pxr) through the same runner; its
    # `capilla mesh` waits for the meshing warm-up the first bake started beside it.
    assert bpy.ops.capilla.load() == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    loaded = [o for o in bpy.data.objects if o.get("capilla_cache") == str(cache)]
    assert {o.type for o in loaded} >= {"VOLUME", "POINTCLOUD", "MESH"}
    for frame in range(1, 5):
        assert _vdb_library_version(cache / "surface" / f"fluid_{frame:04d}.vdb")[0] >= 11
    assert (cache / "fluid.usdc").is_file()
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["complete"] and "meshing" in manifest and "export" in manifest

    # The second bake loads the kernels: no compile event; its start is timed (docs/blender.md).
    scene.capilla.cache_dir = str(tmp_path / "second")
    again, _, to_first_frame = _bake_watching(portable, scene)
    assert again.state == "DONE" and again.compiled == 0, again.message
    print(f"second bake: first frame after {to_first_frame:.2f} s")
    assert to_first_frame < 15  # measured 3.2-3.7 s on 2 shared cores; a compile takes > 20 s


def test_cancel_through_the_stop_request_then_resume_is_bitwise(portable, tmp_path):
    frames = 20
    scene = drop_on_plane(tmp_path, frames=frames)
    scene.capilla.cache_dir = str(tmp_path / "whole")
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}

    scene.capilla.cache_dir = str(tmp_path / "interrupted")
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = portable.ops.session.jobs.get(Path(scene.capilla.cache_dir))
    poll_until(lambda: not job.poll() or job.frames_done >= 2, interval=0.005)
    assert bpy.ops.capilla.cancel() == {"FINISHED"}
    poll_until(lambda: portable.ops.poll_jobs() is None)
    assert job.state == "CANCELLED" and job.returncode == 130, job.message
    assert not job.signalled  # the stop request did it, not the POSIX fallback
    cache = tmp_path / "interrupted"
    assert not (cache / portable.layout.name("stop_request")).exists()
    assert len(list((cache / "particles").glob("fluid_*.npz"))) < frames
    assert bpy.ops.capilla.resume(blocking=True) == {"FINISHED"}
    for frame in range(1, frames + 1):
        name = f"particles/fluid_{frame:04d}.npz"
        with np.load(tmp_path / "whole" / name) as a, np.load(cache / name) as b:
            for key in a.files:
                assert a[key].tobytes() == b[key].tobytes(), (frame, key)


def _blender_ext() -> list[str]:
    scripts = Path(bpy.utils.system_resource("SCRIPTS"))
    return [sys.executable, str(scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py")]


@pytest.mark.parametrize("platform", PLATFORMS)
def test_each_platforms_zip_validates_and_carries_only_its_wheels(platform):
    here = next((ROOT / "dist").glob(f"capilla-*-{this_platform()}.zip"))
    path = here.with_name(here.name.replace(this_platform(), platform))
    proc = subprocess.run([*_blender_ext(), "validate", str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
    wheels = [n for n in names if n.endswith(".whl")]
    assert {re.match(r"wheels/([A-Za-z0-9_]+)-", w).group(1).lower() for w in wheels} >= {
        "numba",
        "llvmlite",
        "pydantic",
        "pydantic_core",
        "trimesh",
        "scipy",
    }
    assert not [w for w in wheels if re.match(r"wheels/(numpy|dask|usd_core)-", w)]
    for wheel in wheels:
        python, abi, tag = Path(wheel).stem.split("-")[-3:]
        assert python in ("cp311", "py3") and abi in ("cp311", "none", "abi3"), wheel
        if tag != "any":
            assert all(WHEEL_PLATFORM[platform].match(t) for t in tag.split(".")), wheel
        assert f'"./{wheel}"' in manifest
    assert "capilla_packages/plugin/cli/__init__.py" in names
    assert not [n for n in names if n.startswith("capilla_packages/plugin/blender/")]
