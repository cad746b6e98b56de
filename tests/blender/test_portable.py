"""The extension on its own: the zip for this platform, installed into the session's fresh user
folder, bakes on Blender's Python (no capilla executable set, none on PATH, no .venv on the
child's path, Debian's pyopenvdb out of reach), compiles its kernels once into Blender's user
folder (saying so on the panel and the console, with a count), meshes through Blender's
`openvdb`, exports through Blender's `pxr`, loads, renders a frame of the liquid in Cycles,
cancels through the stop-request file and resumes bitwise. The other platforms' zips pass Blender's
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

RENDER_SIZE = (48, 36)  # pixels: enough to tell the liquid from the empty film around it
COMPILING = re.compile(r"compiling, once .*: (\d+) kernels so far")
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


def _bake_watching(ext, scene) -> tuple[object, list[str]]:
    """A non-blocking bake polled to its end; (job, every status text)."""
    assert bpy.ops.capilla.bake(blocking=False) == {"FINISHED"}
    job = ext.ops.session.jobs.get(ext.export.cache_folder(scene))
    texts = []
    while job.poll():
        if not texts or texts[-1] != job.status_text:
            texts.append(job.status_text)
        time.sleep(0.01)
    return job, texts


def _render_liquid_alpha(scene, loaded, path: Path) -> np.ndarray:
    """Cycles on the CPU, tiny and few samples: the loaded liquid mesh alone (and a sun) seen by
    a camera in front of the drop, on a transparent film; the alpha, (height, width)."""
    bpy.ops.object.camera_add(location=(0.0, -1.2, 0.25), rotation=(np.pi / 2, 0.0, 0.0))
    scene.camera = bpy.context.object
    bpy.ops.object.light_add(type="SUN", rotation=(0.6, 0.3, 0.0))
    for obj in scene.objects:
        obj.hide_render = not (obj in loaded and obj.type == "MESH") and obj.type != "LIGHT"
    scene.render.engine = "CYCLES"
    scene.cycles.device, scene.cycles.samples, scene.cycles.seed = "CPU", 4, 0
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = RENDER_SIZE
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(RENDER_SIZE[1], RENDER_SIZE[0], 4)[..., 3]


def _pixels_of(scene, points: np.ndarray) -> np.ndarray:
    """Each point's pixel (row, column) in the camera's picture, rows from the bottom as
    Blender stores an image."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    uv = np.array([tuple(world_to_camera_view(scene, scene.camera, Vector(p)))[:2] for p in points])
    col = np.clip((uv[:, 0] * RENDER_SIZE[0]).astype(int), 0, RENDER_SIZE[0] - 1)
    row = np.clip((uv[:, 1] * RENDER_SIZE[1]).astype(int), 0, RENDER_SIZE[1] - 1)
    return np.stack([row, col], axis=1)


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


def test_first_bake_compiles_once_then_meshes_exports_loads_and_renders(portable, tmp_path):
    first_run = _child(portable).first_run
    scene = drop_on_plane(tmp_path, frames=4)
    job, texts = _bake_watching(portable, scene)
    assert job.state == "DONE", job.message
    if first_run:  # the session's fresh user folder: this is the extension's first bake
        assert job.compiled > 0 and [e for e in job.events if e["event"] == "compile"]
        # The panel says so, with a count that grows, and so does the console (a headless bake
        # prints job.frame_lines): a line at the first kernel, before any frame line.
        counts = [int(m.group(1)) for t in texts if (m := COMPILING.search(t))]
        assert [t for t in texts if "compiling, once" in t], texts
        assert counts and counts[-1] > counts[0], texts
        assert "compiling, once" in job.frame_lines[0], job.frame_lines
    print(f"first bake: {job.compiled} kernels compiled; console: {job.frame_lines}")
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

    # A frame in Cycles: the liquid covers the pixels where the drop's particles are.
    scene.frame_set(4)
    alpha = _render_liquid_alpha(scene, loaded, tmp_path / "liquid.exr")
    with np.load(cache / "particles" / "fluid_0004.npz") as frame:
        at = _pixels_of(scene, frame["position"])
    covered = alpha > 0.5
    on_drop = covered[at[:, 0], at[:, 1]].mean()
    # Every centre lies inside the surface (a particle radius in, at least); a centre may fall on
    # a pixel the edge of the drop covers only in part.
    assert on_drop > 0.8, on_drop
    print(f"render: {covered.sum()} of {covered.size} pixels liquid, {on_drop:.0%} on the drop")
    assert 0 < covered.sum() < covered.size / 2  # the film around the drop stays transparent

    # The second bake loads the kernels: no compile event. Its start is printed, not asserted
    # (a measurement on shared cores; bench/portable_start.py and bench/RESULTS.md have them).
    scene.capilla.cache_dir = str(tmp_path / "second")
    again, _ = _bake_watching(portable, scene)
    assert again.state == "DONE" and again.compiled == 0, again.message
    assert again.start_s is not None and again.first_frame_s is not None
    print(
        f"second bake: first step {again.start_s:.2f} s and first frame "
        f"{again.first_frame_s:.2f} s after the request (load {os.getloadavg()[0]:.1f})"
    )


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
