"""info / free / plot / preview on a synthetic cache (docs/cache-commands.md): info's JSON
matches the files, free keeps the manifest true and leaves a cache info accepts, plot and preview
write PNGs of the requested size that are not blank, and a meshed frame's preview differs from an
empty scene's."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from baker.cache import baked_frames, read_frame, read_manifest
from plugin.cli import main
from plugin.export.usd import export_usd
from plugin.tools.cachetools import format_ranges, free, meshed_frames

try:
    from tests.test_cache_synthetic import build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import build_cache


def _info_json(cache, capsys) -> dict:
    capsys.readouterr()
    assert main(["info", str(cache), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_info_json_matches_the_cache(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=5)
    export_usd(cache, frames=(2, 4))
    d = _info_json(cache, capsys)
    manifest = read_manifest(cache)
    assert d["scene_name"] == "t" and d["fps"] == 24.0 and d["frame_range"] == [1, 5]
    assert d["frames"]["baked"] == baked_frames(cache) == [1, 2, 3, 4, 5]
    assert d["frames"]["meshed"] == meshed_frames(cache) == [1, 2, 3, 4]
    assert d["frames"]["surface"] == [1, 2, 3, 4]
    assert d["frames"]["exported"] == [2, 3, 4]
    assert d["export"]["exists"] and d["export"]["usd"] == "fluid.usdc"
    for f in range(1, 6):
        assert d["particles"]["per_frame"][f"{f:04d}"] == len(read_frame(cache, f)["id"])
    stats = [s for s in manifest["frame_stats"].values() if s["steps"]]
    assert d["steps"] == sum(s["steps"] for s in stats)
    assert d["dt_s"]["min"] == min(s["dt_min"] for s in stats)
    assert d["dt_s"]["max"] == max(s["dt_max"] for s in stats)
    mean = sum(s["mean_iterations"] * s["steps"] for s in stats) / d["steps"]
    assert d["mean_iterations"] == pytest.approx(mean)
    assert d["bake_wall_s"] == 12.3
    assert d["complete"] is True and d["problems"] == []
    particle_bytes = sum(p.stat().st_size for p in (cache / "particles").iterdir())
    assert d["disk_bytes"]["particles"] == particle_bytes
    total = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())
    assert d["disk_bytes"]["total"] == total
    # The human form names the same facts.
    assert main(["info", str(cache)]) == 0
    text = capsys.readouterr().out
    assert "5/5 frames: 1-5" in text and "meshed     4 frames: 1-4" in text


def test_info_reports_disagreements(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    (cache / "particles" / "fluid_0003.npz").unlink()
    d = _info_json(cache, capsys)
    assert d["frames"]["baked"] == [1, 2]
    assert any("frame 3" in p for p in d["problems"])


def test_info_prints_missing_frames_as_ranges(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=7)
    for f in (2, 3, 5):
        (cache / "particles" / f"fluid_{f:04d}.npz").unlink()
    d = _info_json(cache, capsys)
    assert d["frames"]["baked"] == [1, 4, 6, 7] and d["frames"]["missing"] == [[2, 3], [5, 5]]
    assert main(["info", str(cache)]) == 0
    text = capsys.readouterr().out
    assert "4/7 frames: 1, 4, 6-7" in text and "missing    3 frames: 2-3, 5" in text


def test_free_meshes(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    export_usd(cache)
    assert main(["free", str(cache), "--meshes"]) == 0
    assert not (cache / "mesh").exists() and not (cache / "surface").exists()
    assert not (cache / "fluid.usdc").exists()  # the export showed the removed surfaces
    manifest = read_manifest(cache)
    assert "meshing" not in manifest and "export" not in manifest
    assert manifest["complete"] is True  # the bake itself is untouched
    d = _info_json(cache, capsys)
    assert d["frames"]["baked"] == [1, 2, 3] and d["frames"]["meshed"] == [] and not d["problems"]


def test_free_from_frame(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=5)
    assert main(["free", str(cache), "--from-frame", "3"]) == 0
    assert baked_frames(cache) == [1, 2] and meshed_frames(cache) == [1, 2]
    manifest = read_manifest(cache)
    assert sorted(manifest["frame_stats"]) == ["0001", "0002"]
    assert sorted(manifest["meshing"]["frames"]) == ["0001", "0002"]
    assert manifest["complete"] is False
    assert manifest["wall_s"] == pytest.approx(
        sum(s["wall_s"] for s in manifest["frame_stats"].values())
    )
    lines = [json.loads(x) for x in (cache / "stats.jsonl").read_text().splitlines()]
    assert lines and max(x["frame"] for x in lines) == 2
    # The checkpoint continued with frame 6; resuming from it would skip frames 3 to 5.
    assert not (cache / "checkpoint" / "state.npz").exists()
    assert (cache / "scene.toml").is_file()
    d = _info_json(cache, capsys)
    assert d["frames"]["baked"] == [1, 2] and d["problems"] == [] and d["complete"] is False


def test_free_default_keeps_scene_and_manifest(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    (cache / "notes.txt").write_text("mine")
    export_usd(cache)  # the default stage, then a clip stage that the manifest records last
    export_usd(cache, cache / "clips.usdc", per_frame=True)
    capsys.readouterr()
    assert main(["free", str(cache)]) == 2  # no flag: the CLI removes nothing and names the flags
    assert "--all" in capsys.readouterr().err and baked_frames(cache) == [1, 2, 3]
    assert free(cache)["removed"]  # the library's default: every bake product
    left = sorted(p.name for p in cache.iterdir())
    assert left == [
        ".manifest.lock",
        ".writers.lock",
        "input",
        "manifest.json",
        "notes.txt",
        "scene.toml",
    ]
    manifest = read_manifest(cache)
    assert manifest["frame_stats"] == {} and manifest["complete"] is False
    assert manifest["scene"]["boundary"]  # the resolved scene stays, to bake again
    d = _info_json(cache, capsys)
    assert d["frames"]["baked"] == [] and d["problems"] == []


def test_free_all_and_refusals(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    # A live process holding the bake lock: free refuses (exit 2), naming it as the bake a pid
    # in CACHE/lock is, and removes nothing.
    (cache / "lock").write_text(str(os.getppid()))
    assert main(["free", str(cache), "--all"]) == 2
    assert f"the cache is being baked by process {os.getppid()}" in capsys.readouterr().err
    assert baked_frames(cache) == [1, 2]
    (cache / "lock").unlink()
    assert main(["free", str(cache), "--all"]) == 0
    assert not cache.exists()
    assert main(["free", str(cache), "--all"]) == 2
    plain = tmp_path / "not_a_cache"
    plain.mkdir()
    assert main(["free", str(plain), "--all"]) == 2
    assert "not a capilla cache" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:  # argparse: one flag at most
        main(["free", str(plain), "--all", "--meshes"])
    assert exit_info.value.code == 2


def _png(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(path)[..., :3]


def test_plot(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=4)
    out = tmp_path / "stats.png"
    assert main(["plot", str(cache), "-o", str(out), "--size", "800x500"]) == 0
    img = _png(out)
    assert img.shape == (500, 800, 3) and img.std() > 0.05
    assert main(["plot", str(cache)]) == 0
    assert _png(cache / "stats.png").shape == (1000, 1600, 3)
    (cache / "stats.jsonl").unlink()
    assert main(["plot", str(cache)]) == 2
    assert "stats.jsonl" in capsys.readouterr().err
    assert main(["plot", str(cache), "--size", "big"]) == 2


@pytest.mark.slow
def test_preview_surface_particles_and_empty_scene(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3, meshed=(2,))
    empty = build_cache(tmp_path / "e", n_frames=3, empty=True)
    size = ["--size", "480x270"]
    assert main(["preview", str(cache), "--frame", "2", "-o", str(tmp_path / "s.png"), *size]) == 0
    assert main(["preview", str(empty), "--frame", "2", "-o", str(tmp_path / "e.png"), *size]) == 0
    # Frame 3 is not meshed: particles coloured by speed; default output in CACHE/preview/.
    assert main(["preview", str(cache), *size]) == 0
    surface, nothing = _png(tmp_path / "s.png"), _png(tmp_path / "e.png")
    particles = _png(cache / "preview" / "fluid_0003.png")
    for img in (surface, nothing, particles):
        assert img.shape == (270, 480, 3) and img.std() > 0.03

    # The liquid is drawn: thousands of blue pixels, where the empty scene has none.
    def blue(img):
        return (img[..., 2] > img[..., 0] + 0.2) & (img[..., 2] > img[..., 1] + 0.05)

    assert blue(surface).mean() > 0.05 and blue(nothing).mean() < 0.001
    assert np.abs(surface - nothing).max(axis=2).mean() > 0.05
    assert np.abs(particles - nothing).max(axis=2).mean() > 0.05


@pytest.mark.slow
def test_preview_sequence_and_bad_input(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    out = tmp_path / "seq"
    assert (
        main(["preview", str(cache), "--frames", "1:3", "-o", str(out), "--size", "320x180"]) == 0
    )
    files = sorted(p.name for p in out.iterdir())
    assert files == [f"fluid_{f:04d}.png" for f in (1, 2, 3)]
    assert all(_png(out / f).shape == (180, 320, 3) for f in files)
    capsys.readouterr()
    assert main(["preview", str(cache), "--frame", "9"]) == 2
    assert f"baked: {format_ranges([1, 2, 3])}" in capsys.readouterr().err
    assert main(["preview", str(cache), "--frames", "1:2", "-o", str(tmp_path / "a.png")]) == 2
    assert main(["preview", str(cache), "--frame", "3", "--show", "surface"]) == 2
    assert "not meshed" in capsys.readouterr().err
    assert main(["preview", str(cache), "--size", "10x10"]) == 2


def test_preview_says_when_it_leaves_a_collider_out(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    (cache / "input" / "obstacle.obj").unlink()  # the mesh collider "post" can no longer be read
    capsys.readouterr()
    assert main(["preview", str(cache), "-o", str(tmp_path / "p.png"), "--size", "160x90"]) == 0
    err = capsys.readouterr().err
    assert "collider left out of the preview" in err and "obstacle.obj" in err


def test_the_cache_says_what_is_stale(tmp_path, capsys):
    """One answer for meshing, export, the farm and the Blender Load (baker/cache.py): a frame
    is to mesh until its record and both its files are there; an export is current while it
    spans the baked frames with every meshed surface."""
    from baker.cache import Cache

    cache = build_cache(tmp_path / "c", n_frames=3)  # frames 1-2 meshed, 3 particles only
    c = Cache(cache)
    assert c.unmeshed() == [3] and not c.export_current()
    (cache / "mesh" / "fluid_0002.ply").unlink()  # a crash between the two renames, say
    assert c.unmeshed() == [2, 3]
    assert c.unmeshed([1], settings_id="other settings") == [1]
    export_usd(cache)
    assert c.export_current()
    stale = _info_json(cache, capsys)["stale"]
    assert stale == {"unmeshed": [2, 3], "export_current": True}
    (cache / "mesh" / "fluid_0001.ply").unlink()
    assert not c.export_current()  # it shows a surface the cache no longer has
