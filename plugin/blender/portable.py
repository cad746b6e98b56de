"""What a bake on Blender's own Python needs, found from inside Blender: the capilla packages this
extension carries, the folder where Blender installed the extension's wheels, Blender's bundled
modules (NumPy, `openvdb`, `pxr`), and the Numba cache and the child's bytecode in Blender's user
folder. runner.py
asks for `child()` when no capilla executable is set; the build (`make blender-extension`) puts
the packages into PACKAGES and lists the wheels in blender_manifest.toml."""

from __future__ import annotations

import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGES = Path(__file__).with_name("capilla_packages")  # baker/, meshing/, plugin/ (no blender/)
WHEEL_MODULES = ("numba", "llvmlite", "pydantic", "trimesh")  # any one locates the wheels' folder
BLENDER_MODULES = ("openvdb", "pxr", "numpy")  # Blender's own, never bundled
NUMBA_CACHE = "numba-cache"
PYCACHE = "pycache"  # the child's bytecode (PYTHONPYCACHEPREFIX)


class NotPortable(RuntimeError):
    """This extension cannot bake on Blender's Python (built without capilla's packages)."""


@dataclass(frozen=True)
class Child:
    """How to start capilla on Blender's Python: argv prefix and environment additions."""

    argv: tuple[str, ...]
    env: dict[str, str]
    numba_cache: Path | None

    @property
    def first_run(self) -> bool:
        """No compiled kernel in the Numba cache yet: the first bake compiles them, once."""
        cache = self.numba_cache
        return cache is None or not any(cache.rglob("*.nbi"))


def version() -> str:
    """The capilla version this extension carries: the manifest's, which the build takes from
    the same release (the packages are not installed, so `capilla --version` cannot tell)."""
    import tomllib

    manifest = Path(__file__).with_name("blender_manifest.toml")
    try:
        return str(tomllib.loads(manifest.read_text("utf-8"))["version"])
    except (OSError, ValueError, KeyError):
        return "unknown"


def _module_folder(name: str) -> Path | None:
    """The sys.path folder holding top-level module `name`, found without importing it."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or spec.origin in ("built-in", "frozen"):
        return None
    origin = Path(spec.origin)
    return origin.parent.parent if origin.name == "__init__.py" else origin.parent


def _bpy():
    return sys.modules.get("bpy")


def wheel_folders() -> list[Path]:
    """Where Blender unpacked the extension's wheels (on sys.path once the extension is
    enabled); Blender's user extensions folder's .local as a fallback."""
    found = [f for f in (_module_folder(m) for m in WHEEL_MODULES) if f is not None]
    bpy = _bpy()
    if bpy is not None:
        py = "python{}.{}".format(*sys.version_info[:2])
        local = Path(bpy.utils.user_resource("EXTENSIONS")) / ".local" / "lib" / py
        found.append(local / "site-packages")
    return list(dict.fromkeys(f for f in found if f.is_dir()))


def blender_module_folders() -> list[Path]:
    """Blender's bundled site-packages. In a Blender binary its Python has them on sys.path
    already; the bpy module keeps them in its own python/ folder, off sys.path."""
    found = [f for f in (_module_folder(m) for m in BLENDER_MODULES) if f is not None]
    bpy = _bpy()
    if bpy is not None:
        python = Path(bpy.utils.system_resource("PYTHON"))
        py = "python{}.{}".format(*sys.version_info[:2])
        for cand in (python / "lib" / py / "site-packages", python / "lib" / "site-packages"):
            if cand.is_dir():
                found.append(cand)
    return list(dict.fromkeys(f for f in found if f.is_dir()))


def user_folder(package: str | None, name: str) -> Path | None:
    """Folder `name` in Blender's user folder for this extension (created): the extension's own
    folder is replaced on every update and may be read-only (a system repository)."""
    bpy = _bpy()
    if bpy is None or not package:
        return None
    try:
        return Path(bpy.utils.extension_path_user(package, path=name, create=True))
    except (ValueError, OSError, AttributeError):  # not an extension (a legacy add-on)
        return None


def numba_cache_folder(package: str | None) -> Path | None:
    """Numba's compiled kernels, in Blender's user folder for this extension."""
    return user_folder(package, NUMBA_CACHE)


def child(package: str | None) -> Child:
    """argv prefix and environment for `python -m plugin.cli` on Blender's Python."""
    if not (PACKAGES / "plugin" / "cli" / "__init__.py").is_file():
        raise NotPortable(
            "this extension was built without capilla's packages, so it cannot bake on "
            "Blender's Python: install the zip for your platform, or set Capilla executable "
            "in the extension's preferences"
        )
    path = [PACKAGES, *wheel_folders(), *blender_module_folders()]
    env = {"PYTHONPATH": os.pathsep.join(str(p) for p in dict.fromkeys(path))}
    env["PYTHONNOUSERSITE"] = "1"  # the artist's own ~/.local packages stay out of the bake
    cache = numba_cache_folder(package)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    bytecode = user_folder(package, PYCACHE)
    if bytecode is not None:
        # Without .pyc files every bake compiles the ~700 modules it imports (baker, numba,
        # scipy, trimesh, pydantic) from source again: 1.5-2 s of a later bake's start, measured
        # (bench/portable_start.py). Blender unpacks the wheels without bytecode, the extension's
        # folder may be read-only, and a PYTHONDONTWRITEBYTECODE in Blender's environment would
        # stop the child from writing any; so the child keeps its own in the user folder ("" is
        # Python's "not set").
        env["PYTHONPYCACHEPREFIX"] = str(bytecode)
        env["PYTHONDONTWRITEBYTECODE"] = ""
    return Child((sys.executable, "-m", "plugin.cli"), env, cache)
