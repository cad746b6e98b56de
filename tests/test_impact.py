"""A 5 mm water drop at Weber number 7 onto a 90-degree board: it spreads to Pasandideh-Fard's
extent, pulls back, and stays on the board (docs/method.md, "Wetting": impacts).

About 2 s of CPU at 10 r and 8 s at 16 r on one thread, after Numba's cache is warm.

The drop (D_0 = 5 mm, water's sigma 0.072 N/m and nu 1e-6 m^2/s, gravity on) arrives at We 6.3-6.6
(the mean speed on arrival, tests/board_impact.py) on a board of contact_angle 90 with
IMPACT_FRICTION, and is watched for 80 ms: about five times the spreading time D_0 / v = 16 ms.
"""

from __future__ import annotations

import pytest
from board_impact import wetting_impact

# m^2/s, 60 times water's nu: the board friction an impact on a wetting board needs
# (docs/method.md, "Wetting": impacts; bench/RESULTS.md): at 40 nu a 10 r drop spreads 29 % past
# Pasandideh-Fard's extent, and on a free-slip board it spreads into a sheet a layer thick that
# runs off the board (the xfail below).
IMPACT_FRICTION = 6e-5
DURATION = 0.08  # s


def check(m: dict) -> None:
    # The issue's tolerance on Pasandideh-Fard et al. 1996's
    # beta_max = sqrt((We + 12) / (3 (1 - cos theta_a) + 4 We / sqrt(Re))): within 25 %.
    assert abs(m["beta_max"] / m["beta_pf"] - 1) <= 0.25, (m["beta_max"], m["beta_pf"])
    # It pulls back: the base shrinks by at least 15 % from its widest (the number; a
    # 90-degree cap of this volume has a base of 1.26 D_0, against beta_max ~ 2.2).
    assert m["recoil"] >= 0.15, m["recoil"]
    # It holds together on the board: at least 95 % of the particles stay on it (the issue's).
    assert m["kept"] >= 0.95, m["kept"]


@pytest.mark.parametrize("radius", [10.0, 16.0])
def test_a_drop_spreads_to_pasandideh_fards_extent_pulls_back_and_stays(one_thread, radius):
    check(wetting_impact(radius, 7.0, 90.0, DURATION, friction=IMPACT_FRICTION))


@pytest.mark.xfail(
    strict=True,
    reason="on a free-slip board the drop spreads to 8 D_0 as a layer-thick sheet and runs off",
)
def test_on_a_free_slip_board_the_drop_runs_away(one_thread):
    check(wetting_impact(10.0, 7.0, 90.0, DURATION, friction=0.0))
