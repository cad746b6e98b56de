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
    assert sim.state.removed == 0  # nothing lost
    moved, share = net_share(steps)
    # Walls hold by themselves: the net moves next to no particle, below 0.1 % of the
    # particle-steps (docs/method.md, "Walls hold by themselves").
    assert share < 1e-3, (moved, share)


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


@pytest.mark.slow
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


def _lattice_density(boundary_position, volume, nodes, probe, h: float, spacing: float) -> float:
    """rho / rho0 at `probe` from fluid on the lattice `nodes` (their mass makes the infinite
    lattice read rho0) and boundary particles of `volume`: the sum the calibration fits."""
    from baker.boundary import lattice_sum_w
    from baker.reference import cubic_w_np

    fluid = cubic_w_np(np.linalg.norm(nodes - probe, axis=1), h).sum() / lattice_sum_w(spacing, h)
    walls = (volume * cubic_w_np(np.linalg.norm(boundary_position - probe, axis=1), h)).sum()
    return float(fluid + walls)


def test_calibrated_volumes_give_rho0_at_edges_and_corners_and_adhesion_follows_them():
    """Adhesion and friction are weighted by the calibrated boundary volumes (docs/method.md). The
    calibration (baker/boundary.py) moves a volume where fluid at rest one spacing from the walls
    would not read rho0 on the flat-wall volumes: at a tank's concave edges and corners, whose
    boundary particles see more boundary neighbours. Its goal is a volume sum: fluid on the lattice
    next to a face, an edge and a corner reads rho0, here within the solver's density tolerance
    (a start the first pressure solve has nothing to correct), where the flat-wall volumes leave
    the edge and the corner short by more than that. Adhesion sees the volumes that made up the
    shortfall, so an edge sticks more than the flat wall says and a corner more than an edge."""
    from baker.boundary import CALIBRATION_GUARD
    from baker.reference import adhesion_g_np

    doc = tank_scene(r=0.05, tank=(0.6, 0.6, 0.7))
    scene = scene_io.validate(doc)
    b, factor = _calibration_factors(scene, ROOT)
    h, s = scene.support_radius, scene.spacing
    tolerance = scene.solver.max_density_error
    flat = b.volume / factor
    # The tank's fluid as a box source fills it from its lower corner, one spacing off the walls,
    # up to 0.4 m: every probe below has all its fluid neighbours (the surface is 0.3 m above).
    k, kz = np.arange(1, 6) * s, np.arange(1, 5) * s
    nodes = np.stack(np.meshgrid(k, k, kz, indexing="ij"), -1).reshape(-1, 3)
    probes = {"face": (0.3, 0.3, s), "edge": (s, 0.3, s), "corner": (s, s, s)}
    for where, p in probes.items():
        rho = _lattice_density(b.position, b.volume, nodes, np.array(p), h, s)
        assert abs(rho - 1) < tolerance, (where, rho)
        rho_flat = _lattice_density(b.position, flat, nodes, np.array(p), h, s)
        # The 0.70 flat-wall factor is made for a face; edges and corners are what needs more.
        assert (abs(rho_flat - 1) < tolerance) == (where == "face"), (where, rho_flat)

    def adhesion(p, volume):
        d = np.asarray(p) - b.position
        r = np.linalg.norm(d, axis=1)
        near = (r > 0) & (r <= h)
        w = volume[near] * adhesion_g_np(r[near], h) / r[near]
        return np.linalg.norm((w[:, None] * d[near]).sum(axis=0))

    edge, corner = (
        adhesion(probes[w], b.volume) / adhesion(probes[w], flat) for w in ("edge", "corner")
    )
    assert 1 < edge < corner, (edge, corner)
    # Walls keep nearly the flat-wall volumes (baker/boundary.py): no volume moves by more than
    # the guard that keeps the calibration from making a wall up to twice as heavy to fill a gap
    # that the lattice leaves, here a tank half a spacing wider than the lattice (without the
    # guard its far walls' volumes go to the 2x clip) and the board mesh of the demo.
    assert 1 / CALIBRATION_GUARD < factor.min() and factor.max() < CALIBRATION_GUARD, factor
    wider = scene_io.validate(
        tank_scene(r=0.05, fluid_max=(0.65, 0.65, 0.4), tank=(0.65, 0.65, 0.7))
    )
    _, factor = _calibration_factors(wider, ROOT)
    assert 1 / CALIBRATION_GUARD < factor.min() and factor.max() < CALIBRATION_GUARD, factor
    path = ROOT / "examples/drop_on_board/scene.toml"
    board, _ = scene_io.load(path)
    _, factor = _calibration_factors(board, path.parent)
    assert 1 / CALIBRATION_GUARD < factor.min() and factor.max() < CALIBRATION_GUARD, factor
