"""Fixtures for the Blender tests: a real headless Blender (the bpy module), the built extension
zip installed offline into a private user folder, factory settings before every test, and the
project's real `capilla` as the executable.

`make test-blender` runs this folder in each bpy venv (tests/blender/pytest.ini). In the main
venv, where there is no bpy, nothing here is collected."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

if importlib.util.find_spec("bpy") is not None:
    # Blender reads its user folder when bpy is imported: make it private before that.
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="capilla-bur-"))
    import bpy
else:  # the main venv: these tests run in the bpy venvs (make test-blender)
    bpy = None
    collect_ignore_glob = ["test_*.py"]

sys.path.insert(0, str(Path(__file__).parent))
MODULE = "bl_ext.user_default.capilla"


def this_platform() -> str:
    """Blender's split-platform name of this machine (the zip suffix): linux_x64, ..."""
    import platform

    system = {"darwin": "macos", "win32": "windows"}.get(sys.platform, "linux")
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(
        platform.machine().lower(), platform.machine().lower()
    )
    return f"{system}_{machine}"


def _zip() -> Path:
    path = os.environ.get("CAPILLA_EXTENSION_ZIP")
    if path is None:
        found = sorted((ROOT / "dist").glob(f"capilla-*-{this_platform()}.zip"))
        if not found:
            pytest.exit(f"no dist/capilla-*-{this_platform()}.zip: run `make blender-extension`", 2)
        path = found[-1]
    return Path(path)


def capilla_executable() -> str:
    return os.environ.get("CAPILLA", str(ROOT / ".venv" / "bin" / "capilla"))


@pytest.fixture(scope="session")
def installed():
    """Install the zip once per session, offline, as a user would from disk."""
    result = bpy.ops.extensions.package_install_files(
        filepath=str(_zip()), repo="user_default", enable_on_install=True
    )
    assert result == {"FINISHED"}
    return MODULE


@pytest.fixture
def ext(installed, tmp_path):
    """Factory settings (empty scene), the extension enabled, capilla configured; the extension's
    Python package is returned for the tests that drive its parts directly."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_enable(module=installed)
    prefs = bpy.context.preferences.addons[installed].preferences
    prefs.capilla_executable = capilla_executable()
    module = sys.modules[installed]
    yield module
    module.ops.stop_all()


def run_capilla(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [capilla_executable(), *args], capture_output=True, text=True, timeout=timeout
    )


def poll_until(predicate, timeout: float = 120.0, interval: float = 0.02):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s")
        time.sleep(interval)
