"""Walls that hold by themselves: the pressure solve, not the collision safety net
(passes.keep_out_of_solids), keeps fluid out of the boundaries. StepStats.kept_out counts the
particles the net moved back in each step (stats.jsonl `kept_out`, `capilla info`)."""

from __future__ import annotations

import json

import numpy as np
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
    assert share < 1e-3, (moved, share)  # measured: 5 of 16,200 particle-steps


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


def _calibration_factors(scene, scene_dir):
    """Each boundary particle's volume over its flat-wall (0.70-scaled Akinci) volume."""
    from baker.boundary import build_boundary, wall_volume_scale
    from baker.grid import NeighbourGrid
    from baker.passes import boundary_volume_sums

    b = build_boundary(scene, scene_dir)
    h = scene.support_radius
    g = NeighbourGrid(b.position, h)
    sums = np.empty(len(b.position))
    sums[g.order] = boundary_volume_sums(g.sorted_points, g.cell_start, g.origin, g.dims, h)
    return b, b.volume / (wall_volume_scale(scene.spacing, h) / sums)


def test_adhesion_and_friction_see_calibrated_volumes_within_7_percent_of_the_flat_wall():
    """Adhesion and friction are weighted by the calibrated boundary volumes. The calibration may
    move a volume by 0.5-2x; with each face sampled at 2r along both of its edges it keeps a
    tank's within 0.997-1.047 of the flat-wall volume and the board mesh's within 0.877-1.071, so
    a tank's edge sticks 2.7 % and its corner 5.2 % more than its geometry says (the median-edge
    lattice sampled before, 1.5x denser along a box's long sides, gave 0.98-1.18, 0.75-1.40,
    +16 % and +19 %); the 0.70 flat-wall factor scales both terms uniformly (an adhesion gamma or
    friction on Akinci's own volumes is 0.70x ours). docs/method.md states it."""
    from baker.reference import adhesion_g_np

    doc = tank_scene(r=0.05, tank=(0.6, 0.6, 0.7))
    scene = scene_io.validate(doc)
    b, factor = _calibration_factors(scene, ROOT)
    assert 0.99 < factor.min() and factor.max() < 1.06
    h, s = scene.support_radius, scene.spacing

    def adhesion(p, volume):
        d = np.asarray(p) - b.position
        r = np.linalg.norm(d, axis=1)
        near = (r > 0) & (r <= h)
        w = volume[near] * adhesion_g_np(r[near], h) / r[near]
        return np.linalg.norm((w[:, None] * d[near]).sum(axis=0))

    flat = b.volume / factor
    edge, corner = (adhesion(p, b.volume) / adhesion(p, flat) for p in ((s, 0.3, s), (s, s, s)))
    # The documented effect (docs/method.md): an edge sticks more than a face and a corner more
    # than an edge, by a few per cent (the calibration alone could allow 2x): measured +2.7 % and
    # +5.2 %; a calibration that stopped moving volumes (1.0) or moved them as the median-edge
    # lattice did (+16 %, +19 %) fails here.
    assert 1.015 < edge < 1.04, edge
    assert 1.035 < corner < 1.07 and corner > edge, (edge, corner)
    path = ROOT / "examples/drop_on_board/scene.toml"
    board, _ = scene_io.load(path)
    _, factor = _calibration_factors(board, path.parent)
    assert 0.85 < factor.min() and factor.max() < 1.1  # measured 0.877-1.071
