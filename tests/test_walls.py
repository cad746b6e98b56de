"""Walls that hold by themselves: the pressure solve, not the collision safety net
(passes.keep_out_of_solids), keeps fluid out of the boundaries. StepStats.kept_out counts the
particles the net moved back in each step (stats.jsonl `kept_out`, `capilla info`)."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, run_capilla
from physics_util import simulate, tank_scene

from baker import scene_io


def net_share(steps) -> tuple[int, float]:
    """(particles moved by the safety net over all steps, as a share of particle-steps)."""
    moved = sum(st.kept_out for st in steps)
    return moved, moved / max(1, sum(st.n for st in steps))


def test_resting_block_needs_no_safety_net():
    doc = tank_scene(r=0.05, fluid_max=(0.6, 0.6, 0.4), tank=(0.6, 0.6, 0.7))
    sim, steps = simulate(doc, 24)  # 1 s
    assert len(sim.state.x) == 75  # nothing lost
    moved, share = net_share(steps)
    assert share < 1e-3, (moved, share)  # measured: 3 of 16,200 particle-steps


@pytest.mark.slow
def test_coarse_dam_break_and_drop_on_board_need_next_to_no_safety_net():
    """The dam break at r = 0.2 m (1 s: the surge hits the far wall) and the drop on the board at
    r = 0.1 m (1.5 s: it falls, hits at about 5 m/s and settles)."""
    path = ROOT / "examples/dam_break/scene.toml"
    _, doc = scene_io.load(path, ["fluid.particle_radius=0.2"])
    _, steps = simulate(doc, 24, path.parent)
    moved, share = net_share(steps)
    assert share < 1e-3, (moved, share)
    path = ROOT / "examples/drop_on_board/scene.toml"
    _, doc = scene_io.load(path, ["fluid.particle_radius=0.1"])
    sim, steps = simulate(doc, 36, path.parent)
    moved, share = net_share(steps)
    assert share < 1e-3, (moved, share)


def test_stats_and_info_report_the_safety_net(tmp_path):
    """Every stats.jsonl line carries kept_out, and `capilla info` sums it."""
    doc = tank_scene(r=0.05, **{"scene.frames": "[1, 7]"})
    scene = tmp_path / "tank.json"
    scene.write_text(json.dumps(doc))
    cache = tmp_path / "cache"
    done = run_capilla("bake", str(scene), "--cache", str(cache), "--progress", "none")
    assert done.returncode == 0, done.stderr
    lines = [json.loads(x) for x in (cache / "stats.jsonl").read_text().splitlines()]
    assert lines and all(isinstance(x["kept_out"], int) and x["kept_out"] >= 0 for x in lines)
    info = run_capilla("info", str(cache), "--json")
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["kept_out"] == sum(x["kept_out"] for x in lines)
    text = run_capilla("info", str(cache)).stdout
    assert "safety net moved" in text
