"""A drop hanging under a board of 60 degrees (baker/wetting.py): it stays while small and falls
when large; and, marked as the known failure it is, the size it falls at against Young-Laplace's.

The reference is the largest drop any static shape holds under a ceiling of that angle
(tests/wetting_measures.py pendant_limit: the axisymmetric Young-Laplace profiles meeting the
ceiling at theta): 3.88 l_c^3 at 60 degrees, a volume-equivalent radius R_c = 0.975 l_c, l_c =
sqrt(sigma / (rho g)). Its weight is the line's vertical pull 2 pi a sigma sin(theta) (Tate's
law with the contact angle) less the base's Laplace pressure on the ceiling, pi a^2 sigma
kappa_base, and at the limit, where the surface meets the ceiling at an inflection, kappa_base =
sin(theta) / a: exactly half the Tate-style hold (docs/method.md, "Hanging drops"). A drop's
size is R / l_c, set here by gravity at a fixed 515 particles (10 r), so the run costs the same
at every size.
"""

from __future__ import annotations

import math

import pytest
import wetting_measures as wm

ANGLE = 60.0
RADIUS = 10  # particle radii: the calibrated 10 r drop of baker/wetting.py


def _hanging(size: float) -> dict:
    """The drop of R = size R_c (tests/wetting_measures.py hanging_drop): Bond number
    rho g R^2 / sigma = (size R_c / l_c)^2."""
    limit = wm.pendant_limit(ANGLE)
    return wm.hanging_drop(ANGLE, RADIUS, (size * limit["radius"]) ** 2)


def test_young_laplace_limit_is_half_the_tate_hold():
    """The reference itself: at the largest hanging volume the weight balances the line's pull
    less the base's pressure, and the base's curvature is sin(theta) / a (the meridian's is 0),
    so the weight is half the Tate hold; to the integration's tolerance."""
    limit = wm.pendant_limit(ANGLE)
    pressure = math.pi * limit["base"] ** 2 * (2.0 / limit["apex"] - limit["height"])
    assert limit["volume"] == pytest.approx(limit["tate"] - pressure, rel=1e-6)
    assert limit["volume"] == pytest.approx(0.5 * limit["tate"], rel=1e-6)


@pytest.mark.slow
def test_a_small_hanging_drop_stays():
    """R = 0.45 R_c (Bond number 0.19): every particle within 3 R of the board, its base wet."""
    run = _hanging(0.45)
    assert run["fallen"][-1] == 0, run
    assert min(run["wet"]) > 0, run


@pytest.mark.slow
def test_a_large_hanging_drop_falls():
    """R = 1.4 R_c (Bond number 1.86): most of the drop is over 3 R below the board or gone."""
    run = _hanging(1.4)
    assert run["fallen"][-1] > run["n"] // 2, run


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="the model's drop lets go at 0.55-0.6 R_c at 10 r (Bond number 0.29-0.34 against "
    "Young-Laplace's 0.950) and 0.65-0.7 R_c at 16 r: its angle steepens under the load (60 "
    "degrees sessile, 89-96 hanging at Bond 0.19: the load reaches the wall through the first "
    "layer's pressure, which moves the line) and its base recedes until it peels off whole "
    "(bench/hanging_drop.py, bench/wetting.py --load, docs/method.md)",
)
def test_a_hanging_drop_stays_up_to_seven_tenths_of_young_laplaces_size():
    """The issue's 30 %: a drop of R = 0.7 R_c (Bond number 0.46) should stay."""
    run = _hanging(0.7)
    assert run["fallen"][-1] == 0 and run["wet"][-1] > 0, run
