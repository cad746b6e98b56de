"""A spoon with a contact angle lifted out of water (a keyframed bar, docs/moving.md): it comes
out dry at 150 degrees, draws the liquid to it while it stands in the pool at 30 degrees, and,
marked as the known failure it is, carries nothing out at 30 degrees either.

The bar (4 x 2 x 10 spacings at r = 0.25 mm, water's sigma and the default viscosity) stands in
a pool 5 spacings deep and rises 12 spacings at 5 cm/s, its foot leaving the surface 7 spacings
behind (tests/wetting_measures.py spoon_scene, lifted_spoon): 380 particles, about 770 steps.
"""

from __future__ import annotations

import pytest
import wetting_measures as wm

# Each test here reads two lifts of tens of seconds together: the slow tier's.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def lifted():
    return {theta: wm.lifted_spoon(theta) for theta in (30.0, 150.0)}


def test_a_non_wetting_spoon_comes_out_dry(lifted):
    """150 degrees: no particle over 3 spacings above the pool once the bar is out."""
    assert lifted[150.0]["carried"] == 0, lifted[150.0]


def test_a_wetting_spoon_draws_the_liquid_while_it_stands_in_it(lifted):
    """Within 1.6 spacings of the bar before the lift, more particles at 30 degrees than at 150:
    the bar's wetting must show on a moving body. A meniscus rises against a wetting wall and is
    depressed against a non-wetting one, by the same cross-section l_c^2 |cos theta| per unit
    length of wall (the vertical balance rho g A = sigma cos theta), so the sign is the physics;
    its size at 2 spacings of depth is not resolved well enough here to test."""
    assert lifted[30.0]["near"] > lifted[150.0]["near"], lifted


@pytest.mark.xfail(
    strict=True,
    reason="nothing is carried out at 30 degrees, with 0, 20 or 40 degrees of hysteresis, at 5 or "
    "2 cm/s: the film a lifted plate drags (Landau-Levich, 0.94 l_c Ca^(2/3), about 0.04 mm "
    "here) is a tenth of a spacing, and the drop that should hang under the bar's foot falls, "
    "as the hanging drop does below Young-Laplace's size (tests/test_hanging_drop.py)",
)
def test_a_wetting_spoon_carries_liquid_out(lifted):
    """30 degrees: some liquid above the pool once the bar is out."""
    assert lifted[30.0]["carried"] > 0, lifted[30.0]
