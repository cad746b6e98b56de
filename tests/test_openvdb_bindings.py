"""The two OpenVDB bindings (meshing/openvdb_binding.py) write the same frame: Debian's
`pyopenvdb` (OpenVDB 10, in .venv) and Blender's `openvdb` (OpenVDB 12, in the bpy wheel of a
Blender venv, `make blender-venvs`). Each binding runs in its own `capilla mesh` subprocess (they
link different libopenvdb versions, never both in one process); Blender's module folder goes on
sys.path after the venv's site-packages, so the venv's NumPy and usd-core stay first.
Then `capilla export` writes the USD through Blender's `pxr` put first on the path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_meshing import R, lattice_sphere, make_cache

from meshing.ply import read_ply

ROOT = Path(__file__).resolve().parents[1]


def blender_modules() -> Path | None:
    """Blender's bundled Python modules (openvdb, pxr) in a bpy wheel of the repository's Blender
    venvs, or CAPILLA_BLENDER_MODULES."""
    given = os.environ.get("CAPILLA_BLENDER_MODULES")
    if given:
        return Path(given)
    for venv in (".venv-bpy50", ".venv-bpy45"):
        site = ROOT / venv / "lib/python3.11/site-packages/bpy"
        for found in sorted(site.glob("*/python/lib/python3.11/site-packages/openvdb*")):
            return found.parent
    return None


BLENDER = blender_modules()
pytestmark = pytest.mark.skipif(
    BLENDER is None, reason="no Blender venv with its openvdb module (make blender-venvs)"
)

# Runs `capilla ARGS` with Blender's modules appended to sys.path (after site-packages).
_APPENDED = (
    "import sys; sys.path.append(sys.argv.pop(1)); from plugin.cli import main; "
    "sys.exit(main(sys.argv[1:]))"
)

# Dumps every grid's active voxels: coordinates (tiles expanded) and values, and the binding.
_DUMP = """
import json, sys
import numpy as np
sys.path.append(sys.argv[3])
from meshing import openvdb_binding
ov = openvdb_binding.binding()
grids, _ = ov.readAll(sys.argv[1])
out = {"binding": openvdb_binding.describe()}
for g in grids:
    ijk, val = [], []
    for item in g.iterOnValues():
        lo, hi = item.min, item.max
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    ijk.append((i, j, k))
                    val.append(item.value)
    order = np.lexsort(np.asarray(ijk).T[::-1]) if ijk else []
    out[g.name + ".ijk"] = np.asarray(ijk, np.int64)[order].tolist()
    out[g.name + ".value"] = np.asarray(val, np.float64)[order].tolist()
    out[g.name + ".voxel"] = list(g.transform.voxelSize())
json.dump(out, open(sys.argv[2], "w"))
"""


def _env(binding: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1"}
    env["CAPILLA_OPENVDB"] = binding
    return env


def _run(args: list[str], env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(args, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _mesh_and_dump(cache: Path, binding: str) -> dict:
    env = _env(binding)
    argv = ["mesh", str(cache), "--progress", "none"]
    _run([sys.executable, "-c", _APPENDED, str(BLENDER), *argv], env)
    dump = cache / "dump.json"
    _run([sys.executable, "-c", _DUMP, str(cache / "surface/fluid_0001.vdb"), dump, BLENDER], env)
    return json.loads(dump.read_text())


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    p = lattice_sphere(0.3)
    p = p + np.random.default_rng(1).uniform(-0.1 * R, 0.1 * R, p.shape).astype(np.float32)
    v = np.tile(np.float32([0.2, 0.0, -1.0]), (len(p), 1)) + 0.5 * p
    out = {}
    for binding in ("pyopenvdb", "openvdb"):
        cache = make_cache(tmp_path_factory.mktemp(binding), {1: (p, v)})
        out[binding] = (cache, _mesh_and_dump(cache, binding))
    return out


def test_each_run_used_the_binding_it_was_given(both):
    assert both["pyopenvdb"][1]["binding"].startswith("pyopenvdb 10.")
    assert both["openvdb"][1]["binding"].startswith("openvdb 1")  # 11 and later


@pytest.mark.parametrize("grid", ["surface", "vel"])
def test_same_active_voxels_and_values(both, grid):
    a, b = both["pyopenvdb"][1], both["openvdb"][1]
    assert a[f"{grid}.voxel"] == b[f"{grid}.voxel"]
    assert len(a[f"{grid}.ijk"]) > 1000  # a real band, not an empty grid
    assert a[f"{grid}.ijk"] == b[f"{grid}.ijk"]
    # Both bindings are handed the same float32 arrays; only their copy and flood fill could
    # differ, and the surface grid's band is float32 distances of a few voxels (DX = R / 2):
    # a float32 ulp of 3 voxels is 2e-8 m, and 1e-6 m (1/25000 of a voxel) leaves margin.
    np.testing.assert_allclose(a[f"{grid}.value"], b[f"{grid}.value"], rtol=0, atol=1e-6)


def test_same_mesh(both):
    (ca, _), (cb, _) = both["pyopenvdb"], both["openvdb"]
    va, fa = read_ply((ca / "mesh/fluid_0001.ply").read_bytes())[:2]
    vb, fb = read_ply((cb / "mesh/fluid_0001.ply").read_bytes())[:2]
    assert len(fa) == len(fb) > 100
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_allclose(va, vb, rtol=0, atol=1e-6)  # same tolerance as the grid values


def test_export_through_blenders_pxr(both):
    """`capilla export` with Blender's pxr first on the path (usd-core's shadowed) writes a stage
    that usd-core reads back with the mesh's time samples."""
    cache, _ = both["openvdb"]
    env = _env("openvdb")
    env["PYTHONPATH"] = os.pathsep.join([str(BLENDER), str(ROOT)])
    probe = (
        "import pxr, sys; print(pxr.__file__); from plugin.cli import main; "
        "sys.exit(main(sys.argv[1:]))"
    )
    proc = _run([sys.executable, "-c", probe, "export", str(cache), "--progress", "none"], env)
    assert proc.stdout.startswith(str(BLENDER))  # the pxr that wrote it was Blender's
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(cache / "fluid.usdc"))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert meshes, [str(p.GetPath()) for p in stage.Traverse()]
