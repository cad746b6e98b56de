"""Two artist-facing buttons with the project's real capilla in headless Blender: Bake from
Current Frame (a re-bake from the scene's current frame with the scene as it is now, frames
before it untouched) and Estimate (capilla's particle counts and memory before a bake, the same
line a headless bake prints first)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import bpy
import numpy as np
from scenes import drop_on_plane


def _frame_bytes(cache: Path) -> dict[int, bytes]:
    return {
        int(p.stem.split("_")[1]): p.read_bytes() for p in (cache / "particles").glob("fluid_*.npz")
    }


def _manifest(cache: Path) -> dict:
    return json.loads((cache / "manifest.json").read_text())


def test_bake_from_current_frame_keeps_the_frames_before_it(ext, tmp_path, capsys):
    scene = drop_on_plane(tmp_path, frames=6)
    scene.capilla.output_checkpoint_every = 2  # kept checkpoints after frames 2, 4 and 6
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}
    cache = tmp_path / "capilla_drop"
    before = _frame_bytes(cache)
    old_sha = _manifest(cache)["scene_sha256"]
    assert sorted(before) == [1, 2, 3, 4, 5, 6]

    scene.gravity = (0.0, 0.0, -20.0)  # the scene as it is now: a stronger pull from frame 4 on
    scene.frame_set(4)
    capsys.readouterr()
    assert bpy.ops.capilla.bake_from_frame() == {"FINISHED"}  # blocks in background mode
    out = capsys.readouterr().out
    assert f"capilla: baking {cache} again from frame 4" in out

    after = _frame_bytes(cache)
    assert sorted(after) == [1, 2, 3, 4, 5, 6]
    for frame in (1, 2, 3):  # written by the first bake and left alone, bit for bit
        assert after[frame] == before[frame], frame
    for frame in (4, 5, 6):
        assert after[frame] != before[frame], frame
    # The drop falls faster under the new gravity: frame 6 is lower than it was.
    with np.load(cache / "particles" / "fluid_0006.npz") as new:
        z_new = new["position"][:, 2].mean()
    with np.load(io.BytesIO(before[6])) as old:
        z_old = old["position"][:, 2].mean()
    assert z_new < z_old
    manifest = _manifest(cache)
    new_sha = manifest["scene_sha256"]
    assert new_sha != old_sha and manifest["complete"] is True
    assert manifest["scene_ranges"] == [
        {"frames": [1, 3], "scene_sha256": old_sha},
        {"frames": [4, 6], "scene_sha256": new_sha},
    ]
    assert manifest["scene"]["scene"]["gravity"] == [0.0, 0.0, -20.0]
    assert not ext.ops.session.staging  # the re-bake's scene folder is gone once it ended
    # The cache's own scene is the new one, so Resume and Load read what made frames 4-6.
    assert "-20.0" in (cache / "scene.toml").read_text()


def test_bake_from_current_frame_needs_a_bake(ext, tmp_path):
    drop_on_plane(tmp_path, frames=3)
    try:
        bpy.ops.capilla.bake_from_frame()
    except RuntimeError as e:
        assert "holds no bake yet: Bake first" in str(e)
    else:
        raise AssertionError("a re-bake of a cache that holds no bake was not refused")
    assert not ext.ops.session.staging


def test_estimate_before_the_bake_counts_what_the_bake_makes(ext, tmp_path, capsys):
    drop_on_plane(tmp_path, frames=2)
    cache = tmp_path / "capilla_drop"
    assert ext.ui.estimate_lines(None) == ["Estimate: particle counts and memory"]
    assert bpy.ops.capilla.estimate() == {"FINISHED"}
    assert not cache.exists()  # nothing baked, nothing written
    est = ext.ops.session.estimates[ext.runner.Jobs.key(cache)]
    lines = ext.ui.estimate_lines(est)
    assert lines[0] == f"Fluid: {est['fluid_particles']:,} particles"
    assert lines[1] == f"Boundary: {est['boundary_particles']:,} particles"
    assert lines[2].startswith("Memory: about ") and lines[2].endswith(" MiB")

    capsys.readouterr()
    assert bpy.ops.capilla.bake(blocking=True) == {"FINISHED"}
    out = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("capilla:")]
    # The headless bake's first line is capilla's estimate, the same as the button's.
    assert out[0] == est["message"], out[:3]
    assert out[0].startswith(f"capilla: estimate: {est['fluid_particles']} fluid particles")
    assert out[1] == f"capilla: baking into {cache}"
    with np.load(cache / "particles" / "fluid_0001.npz") as frame:
        fluid = len(frame["position"])
    with np.load(cache / "boundary.npz") as boundary:
        walls = len(boundary["position"])
    # baker/memory.py: the sources' lattice node for node (the Water cube is far from the Board,
    # so no wall removes any), and the boundaries' area over spacing^2 with SAMPLING_OVERHEAD's
    # 1.3 to spare (1.0 to 1.3 times the sampled count).
    assert est["fluid_particles"] == fluid == 4**3
    assert walls <= est["boundary_particles"] <= 1.3 * walls + 1
    assert est["emitted_particles"] == 0
    # The bake's own estimate event replaces the button's for the panel: the same numbers.
    assert ext.ops.session.estimates[ext.runner.Jobs.key(cache)]["fluid_particles"] == fluid
