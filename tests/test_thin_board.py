"""Thin boards hit at 5 m/s: walls that hold by themselves (docs/method.md, "Collision safety net").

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

import pytest
from board_impact import fire

# (board: thickness in spacings or an open plane, speed m/s)
PRESSURE_ALONE = [
    (1, 5.0),
    (2, 5.0),
    (4, 5.0),
    ("plane", 5.0),
    pytest.param(1, 2.0, marks=pytest.mark.slow),
    pytest.param(1, 10.0, marks=pytest.mark.slow),
    pytest.param(4, 10.0, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("board", "speed"), PRESSURE_ALONE)
def test_the_pressure_solve_alone_keeps_a_fast_ball_out_of_a_thin_board(one_thread, board, speed):
    plane = board == "plane"
    m = fire(0.001, 0.0 if plane else float(board), speed, net=False, plane=plane)
    assert m["kept_out_total"] == 0  # the net really was off
    assert m["crossed"] == 0 and m["below_at_end"] == 0, m
    # Not even into the board: the deepest approach stays above its top face (0), and below
    # where fluid at rest sits (one spacing), so the ball did hit the board.
    assert 0.0 < m["closest"] < 1.0, m


@pytest.mark.parametrize("thickness", [1.0, 4.0])
def test_with_the_net_nothing_crosses_and_none_comes_nearer_than_half_a_spacing(
    one_thread, thickness
):
    """The net moves the particles that come nearer than half a spacing during the impact, none
    of which were inside the board (the run above without the net). How many it moves at an
    impact is recorded in bench/RESULTS.md, not a requirement: the requirement of next to none
    is for resting and settling fluid (tests/test_walls.py, tests/test_drop_scale.py)."""
    m = fire(0.001, thickness, 5.0)
    assert m["crossed"] == 0 and m["below_at_end"] == 0, m
    assert m["closest"] >= 0.5 - 1e-9, m  # where the net puts them
    assert m["kept_out_total"] > 0, m  # it acted: the ball comes nearer than that without it


@pytest.mark.slow
@pytest.mark.parametrize("board", [1, 4, "plane"])
def test_larger_time_steps_up_to_cfl_0_6_still_hold_without_the_net(one_thread, board):
    """time_step.cfl 0.6 (three times the default) still holds by pressure alone; 0.8 and 1.0,
    which the scene model allows, do not (bench/RESULTS.md): the step into the board is taken at
    the pre-impact dt, 1.6-2 spacings a step at 5 m/s, and 24-58 of 515 go through."""
    plane = board == "plane"
    m = fire(0.001, 0.0 if plane else float(board), 5.0, net=False, plane=plane, cfl=0.6)
    assert m["crossed"] == 0 and m["closest"] > 0.0, m  # above the board's top face


@pytest.mark.slow
def test_at_cfl_1_the_net_holds_a_board_two_spacings_thick(one_thread):
    m = fire(0.001, 2.0, 5.0, cfl=1.0)
    assert m["crossed"] == 0 and m["closest"] > 0.0, m  # above the board's top face


@pytest.mark.slow
def test_at_cfl_1_the_net_holds_a_board_one_spacing_thick(one_thread):
    """At cfl 1 particles jump past the mid-plane of a one-spacing board in one step; their
    nearest boundary particle is then on the far face. The net measures them against the face
    they came from (passes.keep_out_of_solids), so none ends beyond the far face (it put 9 of 515
    there when it used the nearest face alone)."""
    m = fire(0.001, 1.0, 5.0, cfl=1.0)
    assert m["crossed"] == 0, m
