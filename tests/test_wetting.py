"""Wetting (baker/wetting.py): sessile drops settle to the contact angle their board sets, and
the scene keys refuse what they cannot do.

A drop of 10 or 16 particle radii at Bond number 0.2 (tests/wetting_measures.py) settles for 12
capillary times; its cap's angle (the mean of the last three) must be within 5 degrees of the
setting and its base radius within 5 % of the spherical cap's of that volume and angle: both the
issue's tolerances for Young's angle.
"""

from __future__ import annotations

import numpy as np
import pytest
import wetting_measures as wm
from tension_measures import make_sim

from baker import scene_io
from baker.errors import SceneError

SETTLE = 12  # capillary times, as baker/wetting.py's calibration
CASES = [(16, a) for a in (30, 60, 90, 120, 150)] + [(10, a) for a in (60, 90, 120, 150)]
LAYERS = (
    "at 10 r a 30-degree cap is 2.9 spacings tall: the drop settles to three or four whole "
    "layers, 23 or 37-41 degrees (baker/wetting.py)"
)


def settled_cap(radius: float, theta: float) -> tuple[float, float, float]:
    sim = make_sim(wm.sessile_scene(theta, radius))
    angles, bases = wm.settle_measuring(sim, radius, SETTLE)
    volume = len(sim.state.x) * sim.scene.spacing**3
    return (
        float(np.mean(angles[-3:])),
        float(np.mean(bases[-3:])),
        wm.cap_base_radius(volume, theta),
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("radius", "theta"),
    CASES + [pytest.param(10, 30, marks=pytest.mark.xfail(strict=True, reason=LAYERS))],
)
def test_sessile_drop_settles_to_its_contact_angle(radius, theta):
    angle, base, cap_base = settled_cap(radius, theta)
    assert abs(angle - theta) <= 5.0, f"{radius} r, set {theta}: reached {angle:.1f} degrees"
    assert abs(base / cap_base - 1) <= 0.05, f"base {base / cap_base:.3f} of the cap's"


def _board(**keys) -> dict:
    doc = wm.sessile_scene(None, 10)
    doc["boundary"][0].update(keys)
    return doc


@pytest.mark.parametrize(
    ("keys", "words"),
    [
        ({"contact_angle": 90, "adhesion": 1.0}, ["contact_angle", "adhesion", "exclude"]),
        ({"contact_angle_hysteresis": 10}, ["contact_angle_hysteresis", "needs contact_angle"]),
        ({"contact_angle": 20}, ["contact_angle", "30"]),
        ({"contact_angle": 170}, ["contact_angle", "155"]),
        ({"contact_angle": 150, "contact_angle_hysteresis": 80}, ["hysteresis", "0-180"]),
    ],
)
def test_wetting_keys_refuse_what_they_cannot_do(keys, words):
    with pytest.raises(SceneError) as caught:
        scene_io.validate(_board(**keys))
    message = str(caught.value)
    assert "boundary[0]" in message
    for word in words:
        assert word in message


def test_contact_angle_needs_surface_tension():
    doc = _board(contact_angle=90)
    doc["fluid"]["surface_tension"] = {"sigma": 0.0}
    with pytest.raises(SceneError, match=r"boundary\[0\]\.contact_angle needs surface tension"):
        scene_io.validate(doc)


def test_unset_wetting_keys_leave_the_resolved_scene_as_before():
    """A scene without the keys resolves without them (its cache's hash, and --resume, stay);
    one with them keeps them."""
    plain = scene_io.resolved_toml(scene_io.validate(_board()))
    assert "contact_angle" not in plain
    wet = scene_io.resolved_toml(scene_io.validate(_board(contact_angle=60)))
    assert "contact_angle = 60" in wet


def slide(hysteresis: float) -> float:
    """Spacings the centroid of a 10 r drop on a no-slip board of contact angle 90 (Bond number 1)
    moves in 6 capillary times at 3/4 of Furmidge's critical tilt for 20 degrees of hysteresis."""
    keys = {"contact_angle_hysteresis": hysteresis} if hysteresis else {}
    doc = wm.sessile_scene(90, 10, bond=1.0, **keys)
    doc["boundary"][0]["friction"] = doc["fluid"]["viscosity"]
    sim = make_sim(doc)
    tc, s = wm.capillary_time(10), sim.scene.spacing
    wm.settle(sim, 6 * tc)
    base = wm.cap(sim.state.x, s, sim.h)["base"]
    wm.tilt(sim, 0.75 * wm.furmidge_angle(sim, base, 90, 20))
    start = sim.state.x[:, 0].mean()
    wm.settle(sim, 6 * tc)
    return float(sim.state.x[:, 0].mean() - start) / s


@pytest.mark.slow
def test_hysteresis_resists_sliding():
    """Below Furmidge's tilt the contact line's friction slows the drop; it does not yet hold
    it: the drop creeps, its rim's particles overtaken by those behind (docs/method.md)."""
    held, free = slide(20), slide(0)
    assert 0 < held < free, (held, free)
