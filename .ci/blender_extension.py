"""`make blender-extension`, after the Makefile staged the extension's own files and JSON: carry
capilla's packages and the wheels they need into the stage, declare the wheels in the staged
blender_manifest.toml, and build one zip per platform with Blender's own tool
(`blender_ext.py build --split-platforms`), each validated.

Usage: python .ci/blender_extension.py STAGE DIST BLENDER_PYTHON BLENDER_EXT

The wheels come from the package index pip is configured for, for Python 3.11 (Blender 4.2 to 5.0)
and each platform, and are kept in build/wheels/<platform>/ with a stamp of what was asked for, so
a rebuild runs offline. NumPy, `openvdb` and `pxr` are Blender's own and are not bundled; Dask,
matplotlib (`capilla plot`) and tqdm (the terminal's progress bar) stay out.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WHEEL_CACHE = ROOT / "build" / "wheels"
PACKAGES = ("baker", "meshing", "plugin")  # plugin/blender is the extension itself: left out
PACKAGES_DIR = "capilla_packages"  # plugin/blender/portable.py's PACKAGES
PYTHON_VERSION = "3.11"  # Blender 4.2 LTS to 5.0

# What the bake, mesh, export, info and free commands import, pinned to what the venv tests. Each
# is downloaded without its dependencies (so NumPy never comes along): the list is complete.
REQUIREMENTS = (
    "numba==0.68.1",
    "llvmlite==0.50.0",
    "scipy==1.17.1",  # cKDTree and sparse matrices in baker/sources.py and boundary.py
    "trimesh==5.2.5",
    "rtree==1.4.1",  # trimesh's ray tests for filling a fluid mesh (mesh.contains)
    "charset-normalizer==3.5.3",
    "pydantic==2.14.4",
    "pydantic-core==2.50.5",
    "typing-extensions==4.16.0",
    "annotated-types==0.8.0",
    "typing-inspection==0.4.5",
    "fileseq==3.4.0",  # `capilla mesh --frames`, which the extension's Load runs
)

# Blender's split-platform names -> pip's platform tags (newest first; pip also accepts the older
# macOS and manylinux versions these imply). scipy 1.17 needs macOS 12 on Apple silicon.
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_12_0_arm64",),
    "macos-x64": ("macosx_11_0_x86_64",),
}
# Numba's last wheels for Intel Macs are 0.62 (llvmlite 0.45): that platform bakes with them.
OVERRIDES = {"macos-x64": {"numba": "numba==0.62.1", "llvmlite": "llvmlite==0.45.1"}}


def requirements(platform: str) -> list[str]:
    pins = OVERRIDES.get(platform, {})
    return [pins.get(r.split("==")[0], r) for r in REQUIREMENTS]


def copy_packages(stage: Path) -> None:
    dest = stage / PACKAGES_DIR
    shutil.rmtree(dest, ignore_errors=True)
    for pkg in PACKAGES:
        for src in sorted((ROOT / pkg).rglob("*.py")):
            rel = src.relative_to(ROOT)
            if rel.parts[:2] == ("plugin", "blender") or "__pycache__" in rel.parts:
                continue
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def wheels_for(platform: str, python: str) -> list[Path]:
    """The platform's wheels, downloaded once into build/wheels/<platform>/."""
    folder = WHEEL_CACHE / platform
    stamp = folder / ".stamp"
    wanted = requirements(platform)
    want = hashlib.sha256(json.dumps([wanted, PLATFORMS[platform]]).encode()).hexdigest()
    if not (stamp.is_file() and stamp.read_text() == want):
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        tags = [a for tag in PLATFORMS[platform] for a in ("--platform", tag)]
        argv = [python, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:"]
        argv += ["--python-version", PYTHON_VERSION, "--implementation", "cp", *tags]
        print(f"blender-extension: downloading the {platform} wheels into {folder}")
        if subprocess.run([*argv, "-d", str(folder), *wanted]).returncode != 0:
            sys.exit(
                f"blender-extension: pip could not download the {platform} wheels (no network, "
                "or the index lacks a pin?); once downloaded they stay in build/wheels/"
            )
        stamp.write_text(want)
    found = sorted(folder.glob("*.whl"))
    if len(found) != len(REQUIREMENTS):
        sys.exit(f"blender-extension: {folder} holds {len(found)} wheels, not {len(REQUIREMENTS)}")
    return found


def stage_wheels(stage: Path, python: str) -> list[str]:
    """Every platform's wheels in STAGE/wheels/ (the pure-Python ones once); their manifest
    paths. `--split-platforms` then keeps in each zip the ones for its platform."""
    dest = stage / "wheels"
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir()
    names = set()
    for platform in PLATFORMS:
        for whl in wheels_for(platform, python):
            shutil.copy2(whl, dest / whl.name)
            names.add(whl.name)
    return [f"./wheels/{n}" for n in sorted(names)]


def write_manifest(stage: Path, wheels: list[str]) -> None:
    """The staged manifest with `wheels = [...]` right after `platforms` (Blender's format wants
    both before the [permissions] table)."""
    path = stage / "blender_manifest.toml"
    text = path.read_text()
    listed = "wheels = [\n" + "".join(f'  "{w}",\n' for w in wheels) + "]\n"
    text, n = re.subn(r"(?m)^(platforms = .*\n)", lambda m: m.group(1) + listed, text)
    if n != 1:
        sys.exit(f"blender-extension: {path} has no single `platforms = [...]` line")
    path.write_text(text)


def build(stage: Path, dist: Path, blender_python: str, blender_ext: str) -> list[Path]:
    ext = [blender_python, blender_ext]
    for old in dist.glob("capilla-*.zip"):
        old.unlink()
    argv = [*ext, "build", "--source-dir", str(stage), "--output-dir", str(dist)]
    if subprocess.run([*argv, "--split-platforms"]).returncode != 0:
        sys.exit("blender-extension: blender_ext.py build failed (its message is above)")
    zips = sorted(dist.glob("capilla-*-*.zip"))
    for z in zips:
        if subprocess.run([*ext, "validate", str(z)]).returncode != 0:
            sys.exit(f"blender-extension: {z} does not validate (the message is above)")
    if len(zips) != len(PLATFORMS):
        sys.exit(f"blender-extension: {len(zips)} zips built, not {len(PLATFORMS)}")
    return zips


def main(argv: list[str]) -> int:
    stage, dist, blender_python, blender_ext = Path(argv[0]), Path(argv[1]), argv[2], argv[3]
    copy_packages(stage)
    write_manifest(stage, stage_wheels(stage, sys.executable))
    dist.mkdir(parents=True, exist_ok=True)
    for z in build(stage, dist, blender_python, blender_ext):
        print(f"blender-extension: {z} ({z.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
