"""Thin boards hit at 5 m/s (issue 13, "Walls that hold by themselves").

Unmarked: about 5 s of CPU on one thread (12 s wall at load 4); all: 8 s CPU (18 s wall).

A 515-particle ball (R = 10 r, r = 1 mm, gravity off) is fired straight down at a board 12 R
wide: a box boundary 1, 2 or 4 spacings thick (sampled as a hollow shell, two faces that far
apart) or an open mesh plane, which has no normals and so never gets the collision safety net.
bench/thin_board.py runs the same scene over thicknesses, speeds and time-step factors and
bench/RESULTS.md records it. "Crossed" counts particles ever seen below the board's mid-plane
inside its footprint; "closest" is the lowest particle's height above the top face, in spacings
(fluid at rest sits at +1, the net holds particles at +0.5).

The physical claim is tested with the net switched off (solver.COLLISION_GAP = -inf for the run):
with the default time step the pressure solve alone keeps every particle out of every board.
"""

from __future__ import annotations

import sys

import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
from thin_board import fire  # noqa: E402

# (board, speed m/s, closest approach measured with the net off, in spacings)
PRESSURE_ALONE = [
    (1, 5.0, 0.26),
    (2, 5.0, 0.12),
    (4, 5.0, 0.12),
    ("plane", 5.0, 0.12),
    pytest.param(1, 2.0, 0.26, marks=pytest.mark.slow),
    pytest.param(1, 10.0, 0.26, marks=pytest.mark.slow),
    pytest.param(4, 10.0, 0.12, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("board", "speed", "measured"), PRESSURE_ALONE)
def test_the_pressure_solve_alone_keeps_a_fast_ball_out_of_a_thin_board(
    one_thread, board, speed, measured
):
    plane = board == "plane"
    m = fire(0.001, 0.0 if plane else float(board), speed, net=False, plane=plane)
    assert m["kept_out_total"] == 0  # the net really was off
    assert m["crossed"] == 0 and m["below_at_end"] == 0, m
    # Not even into the board's surface layer: the deepest approach stays on the fluid side,
    # near what was measured (the 1-spacing board is stiffer: the fluid also sees its far face).
    assert 0.05 < m["closest"] < 0.6, m
    assert abs(m["closest"] - measured) < 0.08, m


@pytest.mark.parametrize("thickness", [1.0, 4.0])
def test_with_the_net_nothing_crosses_and_the_net_moves_few_particles(one_thread, thickness):
    """The net moves the particles that come nearer than half a spacing during the impact:
    measured 1.5 % of the impact's particle-steps at 5 m/s (1,102 and 1,107 moves, at most 40-44
    of 515 in one step), none of them inside the board (the run above without the net)."""
    m = fire(0.001, thickness, 5.0)
    assert m["crossed"] == 0 and m["below_at_end"] == 0, m
    assert m["closest"] >= 0.5 - 1e-9, m  # where the net puts them
    assert 0 < m["kept_out_share"] < 0.025, m
    assert m["kept_out_max"] < 0.12 * m["particles"], m


@pytest.mark.slow
@pytest.mark.parametrize("board", [1, 4, "plane"])
def test_larger_time_steps_up_to_cfl_0_6_still_hold_without_the_net(one_thread, board):
    """time_step.cfl 0.6 (three times the default) still holds by pressure alone; 0.8 and 1.0,
    which the scene model allows, do not (bench/RESULTS.md): the step into the board is taken at
    the pre-impact dt, 1.6-2 spacings a step at 5 m/s, and 24-58 of 515 go through."""
    plane = board == "plane"
    m = fire(0.001, 0.0 if plane else float(board), 5.0, net=False, plane=plane, cfl=0.6)
    assert m["crossed"] == 0 and m["closest"] > 0.05, m


@pytest.mark.slow
def test_at_cfl_1_the_net_holds_a_board_two_spacings_thick(one_thread):
    m = fire(0.001, 2.0, 5.0, cfl=1.0)
    assert m["crossed"] == 0 and m["closest"] > 0.0, m  # measured +0.25


@pytest.mark.slow
def test_at_cfl_1_the_net_holds_a_board_one_spacing_thick(one_thread):
    """At cfl 1 particles jump past the mid-plane of a one-spacing board in one step; their
    nearest boundary particle is then on the far face. The net measures them against the face
    they came from (passes.keep_out_of_solids), so none ends beyond the far face (it put 9 of 515
    there when it used the nearest face alone)."""
    m = fire(0.001, 1.0, 5.0, cfl=1.0)
    assert m["crossed"] == 0, m
