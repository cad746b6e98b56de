"""The scene's Surface kernel with the project's real capilla in headless Blender: Load meshes
with the kernel the scene names, re-meshes the baked frames when it changes (the cache's meshing
record follows), leaves them alone when it does not, and meshes as before with a capilla whose
`mesh` has no --kernel."""

from __future__ import annotations

import json
from pathlib import Path

import bpy
from scenes import drop_on_plane


def _meshing(cache: Path) -> dict:
    return json.loads((cache / "manifest.json").read_text())["meshing"]


def _frame_ids(cache: Path) -> dict[str, str]:
    """Each meshed frame's level-set id: a re-meshed frame gets a new one."""
    return {k: v["surface_id"] for k, v in _meshing(cache)["frames"].items()}


def test_load_meshes_with_the_scenes_kernel_and_a_change_re_meshes(ext, tmp_path):
    scene = drop_on_plane(tmp_path, frames=2)
    cache = tmp_path / "capilla_drop"
    assert scene.capilla.surface_kernel == "ISOTROPIC"  # capilla's own default
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}

    scene.capilla.surface_kernel = "ANISOTROPIC"
    assert bpy.ops.capilla.load() == {"FINISHED"}
    assert _meshing(cache)["kernel"] == "anisotropic"
    aniso = _frame_ids(cache)
    assert sorted(aniso) == ["0001", "0002"]

    # The same kernel again: nothing is stale, so nothing is meshed again.
    assert bpy.ops.capilla.load() == {"FINISHED"}
    assert _frame_ids(cache) == aniso

    # Back to isotropic: every loaded frame is re-meshed, and the record has no kernel key
    # (meshing/surface.py: only a non-default kernel's record names it).
    scene.capilla.surface_kernel = "ISOTROPIC"
    assert bpy.ops.capilla.load() == {"FINISHED"}
    record = _meshing(cache)
    assert record.get("kernel", "isotropic") == "isotropic"
    iso = _frame_ids(cache)
    assert sorted(iso) == ["0001", "0002"]
    assert all(iso[k] != aniso[k] for k in iso)

    # An older capilla, whose `mesh --help` has no --kernel: the scene's kernel is not passed
    # and the frames keep the meshing they have.
    exe = ext.ops.session.executable(bpy.context)
    ext.load._mesh_flags[exe] = False  # the answer such a capilla's --help gives
    try:
        scene.capilla.surface_kernel = "ANISOTROPIC"
        assert bpy.ops.capilla.load() == {"FINISHED"}
    finally:
        ext.load._mesh_flags.pop(exe)
    assert "kernel" not in _meshing(cache)
    assert _frame_ids(cache) == iso
