"""Defaults that hold at the size of real drops.

The drop_on_board scene scaled down to a 1 cm drop at r = 1 mm (cohesion = curvature = 4,
adhesion 50, every other key default) boiled with the old fixed default viscosity 0.01 m^2/s
(0.36 m/s mean speed after 1 s, 11,680 steps): the explicit viscosity's limit, 0.035 h^2 / nu, was
56 us and no bound saw it. With the radius-scaled default (scene.default_viscosity: 2.8e-5 at
r = 1 mm) and the viscous bound it settles without tuning. bench/drop_scale.py runs the same drop
at r = 0.5 mm to 5 cm. Scaled with its particles the scene is the same simulation in units of h
and sqrt(h / g) (docs/method.md), so the drop settles alike at every size; here at 0.5 mm and
5 mm. With the old default coefficients (cohesion = curvature = 1, no adhesion) it splashed off
the board at every size alike (four fifths ran off); the defaults are now 5 / 5, with which the
bare drop (only radius, fluid and board set) stays on the board, calm, from a fall of 0.55 R and
of 2 R, at every size (bench/RESULTS.md); asserted here at 0.5 mm and 5 cm.

One thread: a 515-particle step is a few milliseconds of work over ~20 parallel regions, and on a
loaded machine two threads made it up to 18x slower (bench/drop_scale.py); results do not depend
on the thread count.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from physics_util import drop_scene, settle

G = 9.81


@pytest.mark.slow
def test_one_centimetre_drop_at_one_millimetre_particles_settles_with_the_defaults(one_thread):
    doc = drop_scene(0.001, cohesion=4.0, curvature=4.0, adhesion=50.0)
    sim, steps = settle(doc, 1.0)
    speed = np.sqrt((sim.state.v**2).sum(axis=1))
    z = sim.state.x[:, 2]
    assert len(sim.state.x) == steps[0].n + steps[0].removed  # nothing left the domain
    # Settled, the requirement this test was written for (bench/RESULTS.md, "Physics at the size
    # of real drops"): a mean speed below 0.02 m/s after 1 s, where the boiling drop had 0.36.
    assert speed.mean() < 0.02 and speed.max() < 0.1
    assert (z > 0).all() and z.max() < 0.03  # on the board, not flung off or bouncing
    assert len(steps) < 3000  # not boiling: the boiling run took 11,680 (bench/RESULTS.md)
    # The walls held by the pressure solve, not by the collision safety net.
    assert sum(st.kept_out for st in steps) <= 0.001 * sum(st.n for st in steps)


@pytest.mark.slow
def test_drops_at_half_a_millimetre_and_five_millimetres_settle_alike_in_units(one_thread):
    """Measured (bench/RESULTS.md): mean speed 0.058 and 0.054 sqrt(g h) after 50 units, all 515
    particles on the board, 1,337 and 1,355 steps, both limited by the capillary bound."""
    units = {}
    for r in (0.0005, 0.005):
        R, h = 10 * r, 4 * r
        sim, steps = settle(
            drop_scene(r, cohesion=4.0, curvature=4.0, adhesion=50.0), 50 * math.sqrt(h / G)
        )
        x = sim.state.x
        speed = np.sqrt((sim.state.v**2).sum(axis=1))
        assert len(x) == steps[0].n + steps[0].removed, r  # nothing left the domain
        on_board = (np.abs(x[:, :2]) < 3 * R).all(axis=1) & (x[:, 2] > 0) & (x[:, 2] < 3 * R)
        assert on_board.all(), r
        units[r] = speed.mean() / math.sqrt(G * h)
        assert units[r] < 0.1, (r, units[r])  # calm: the fall's impact was 1.66 sqrt(g h)
        assert len(steps) < 2000, r  # the same count at both sizes, in units
        assert sum(st.kept_out for st in steps) <= 0.001 * sum(st.n for st in steps), r
    assert 0.75 < units[0.0005] / units[0.005] < 1.33, units


def _bare_drop(r: float, height: float):
    """The drop with only the radius, the fluid and the board set, for 50 units sqrt(h / g)."""
    sim, steps = settle(drop_scene(r, height=height), 50 * math.sqrt(4 * r / G))
    R, h = 10 * r, 4 * r
    x = sim.state.x
    speed = np.sqrt((sim.state.v**2).sum(axis=1)) if len(x) else np.zeros(1)
    on_board = (np.abs(x[:, :2]) < 3 * R).all(axis=1) & (x[:, 2] > 0) & (x[:, 2] < 3 * R)
    return dict(
        n0=steps[0].n + steps[0].removed,
        on_board=int(on_board.sum()),
        units=float(speed.mean() / math.sqrt(G * h)),
        kept_out=sum(st.kept_out for st in steps),
        particle_steps=sum(st.n for st in steps),
    )


@pytest.mark.slow
@pytest.mark.parametrize("height", [0.55, 2.0])
def test_the_bare_defaults_keep_a_drop_on_the_board_at_any_size(one_thread, height):
    """Measured (bench/RESULTS.md, cohesion = curvature = 5 by default): 515 of 515 on the board at
    r = 0.5 mm, 1 mm, 5 mm and 5 cm from either fall, mean speed 0.06-0.10 sqrt(g h) after 50
    units, 0-30 safety-net moves; with the old 1 / 1 only 82-131 stayed from 0.55 R, and 4 / 4
    kept 468-515 from 2 R and 55-332 from 3 R (5 / 5: 460-514)."""
    for r in (0.0005, 0.05):
        d = _bare_drop(r, height)
        assert d["on_board"] == d["n0"], (r, height, d)  # none ran off or left the domain
        assert d["units"] < 0.2, (r, height, d)  # calm: the impact was 1.7-3.2 sqrt(g h)
        assert d["kept_out"] <= 0.001 * d["particle_steps"], (r, height, d)
