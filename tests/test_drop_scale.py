"""Defaults that hold at the size of real drops (issue 13).

The drop_on_board scene scaled down to a 1 cm drop at r = 1 mm (cohesion = curvature = 4,
adhesion 50, every other key default) boiled with the old fixed default viscosity 0.01 m^2/s
(0.36 m/s mean speed after 1 s, 11,680 steps): the explicit viscosity's limit, 0.035 h^2 / nu, was
56 us and no bound saw it. With the radius-scaled default (scene.default_viscosity: 2.8e-5 at
r = 1 mm) and the viscous bound it settles without tuning. bench/drop_scale.py runs the same drop
at r = 0.5 mm to 5 cm.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
from drop_scale import drop_scene, settle  # noqa: E402


@pytest.mark.slow
def test_one_centimetre_drop_at_one_millimetre_particles_settles_with_the_defaults():
    doc = drop_scene(0.001, cohesion=4.0, curvature=4.0, adhesion=50.0)
    sim, steps = settle(doc, 1.0)
    n0 = len(steps) and steps[0].n
    speed = np.sqrt((sim.state.v**2).sum(axis=1))
    z = sim.state.x[:, 2]
    assert len(sim.state.x) == n0 == 515  # nothing left the domain
    assert speed.mean() < 0.02 and speed.max() < 0.1
    assert (z > 0).all() and z.max() < 0.03  # on the board, not flung off or bouncing
    assert len(steps) < 3000  # the boiling run took 11,680
    # The walls held by the pressure solve, not by the collision safety net.
    assert sum(st.kept_out for st in steps) <= 0.001 * sum(st.n for st in steps)
