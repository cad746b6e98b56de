"""One face for the two OpenVDB Python bindings capilla runs on.

- `openvdb`: OpenVDB 11 and later (nanobind), the one Blender bundles (OpenVDB 12 in Blender 4.2
  to 5.0, in its Python's site-packages) and the name OpenVDB's own build installs.
- `pyopenvdb`: OpenVDB 10 and earlier (pybind11), Debian's python3-openvdb, which `make setup`
  links into the venv.

Both take the same calls for what meshing/vdb.py does (FloatGrid / Vec3SGrid, copyFromArray with
`ijk`, createLinearTransform, signedFloodFill, convertToPolygons, write, readAllGridMetadata):
what differs is around them, and this module is where it is handled:
- which one is importable (both never in one process: they link different libopenvdb
  versions); `CAPILLA_OPENVDB=openvdb` or `=pyopenvdb` forces one;
- `openvdb` prints nanobind's "leaked instances" report on stderr at exit; `is_noise` tells a
  reader to skip those lines;
- writing a file to bytes: an in-memory file (memfd) where the platform has one (Linux), else a
  private temporary file (macOS, Windows);
- the header's UUID is upper case from OpenVDB 12 and lower case before (meshing/vdb.py replaces
  it with one derived from the content, so either way the same grids give the same bytes).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ENV = "CAPILLA_OPENVDB"  # force a binding by its module name
NAMES = ("openvdb", "pyopenvdb")  # tried in this order


class VdbUnavailable(RuntimeError):
    """No OpenVDB Python binding is installed."""


_module = None


def _install_hint() -> str:
    if sys.platform.startswith("linux"):
        return (
            "on Debian/Ubuntu run `sudo apt-get install python3-openvdb`, then `make setup` to "
            "link it into the virtual environment; inside Blender the extension uses Blender's "
            "own `openvdb`"
        )
    return "inside Blender the extension uses Blender's own `openvdb` module"


def binding():
    """The OpenVDB module (`openvdb`, else `pyopenvdb`, or the one CAPILLA_OPENVDB names), or
    VdbUnavailable saying how to get one."""
    global _module
    if _module is None:
        forced = os.environ.get(ENV, "").strip()
        if forced and forced not in NAMES:
            raise VdbUnavailable(f"{ENV}={forced!r}: expected one of {', '.join(NAMES)}")
        errors = []
        for name in (forced,) if forced else NAMES:
            try:
                _module = __import__(name)
                break
            except ImportError as e:
                errors.append(f"{name}: {e}")
        else:
            raise VdbUnavailable(
                f"OpenVDB's Python binding is not installed ({'; '.join(errors)}): "
                + _install_hint()
            )
    return _module


def describe() -> str:
    """`openvdb 12.0.0`: the binding's module name and library version, for records and tests."""
    mod = binding()
    return f"{mod.__name__} {'.'.join(str(v) for v in mod.LIBRARY_VERSION)}"


def is_noise(line: str) -> bool:
    """A stderr line of nanobind's leak report, which `openvdb` prints when Python exits."""
    s = line.strip()
    return s.startswith("nanobind:") or s.startswith("- leaked ") or s == "- ... skipped remainder"


def grid_names(path: str | Path) -> list[str]:
    """Grid names in a .vdb file, in file order, from its metadata only."""
    return [g.name for g in binding().readAllGridMetadata(str(path))]


def file_bytes(grids: list) -> bytes:
    """The .vdb file OpenVDB writes for `grids` (meshing/vdb.py walks its descriptors)."""
    if hasattr(os, "memfd_create") and os.path.isdir("/proc/self/fd"):
        return _through_memfd(grids)
    with tempfile.TemporaryDirectory(prefix="capilla-vdb-") as folder:
        name = os.path.join(folder, "grids.vdb")
        binding().write(name, grids)
        with open(name, "rb") as f:
            return f.read()


def _through_memfd(grids: list) -> bytes:
    """Linux: OpenVDB writes into an in-memory file, never to the disk (its writer does not always
    report a short write; Python's does, when the caller writes the bytes)."""
    fd = os.memfd_create("capilla-vdb", os.MFD_CLOEXEC)
    try:
        binding().write(f"/proc/self/fd/{fd}", grids)
        size = os.fstat(fd).st_size
        data = os.pread(fd, size, 0)
    finally:
        os.close(fd)
    if len(data) != size:
        raise RuntimeError(f"OpenVDB's file read back short ({len(data)} of {size} bytes)")
    return data
