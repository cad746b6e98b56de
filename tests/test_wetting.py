"""Wetting (baker/wetting.py): sessile drops settle to the contact angle their board sets, drops
on a tilted board with hysteresis stay below Furmidge's angle and slide above it, and the scene
keys refuse what they cannot do.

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


def _patches_reference(x, held, h):
    """Labels of the held particles' connected sets (pairs closer than h), by flood fill."""
    label = np.full(len(x), -1)
    count = 0
    for seed in np.flatnonzero(held):
        if label[seed] >= 0:
            continue
        label[seed], todo = count, [seed]
        while todo:
            i = todo.pop()
            close = held & (label < 0) & (np.linalg.norm(x - x[i], axis=1) < h)
            label[close] = count
            todo.extend(np.flatnonzero(close).tolist())
        count += 1
    return label


def test_footprint_pinning_holds_patches_as_coulomb_bodies():
    """Two patches of first-layer particles: the one whose wall impulse is below its summed line
    hold is held exactly, the other is slowed by the hold as kinetic friction, the particles
    off them are left alone; against a flood-fill reference of the patches."""
    from baker import passes
    from baker.grid import NeighbourGrid, Neighbours, neighbour_pairs

    h, m, dt = 0.04, 1e-3, 1e-3
    rng = np.random.default_rng(5)
    lattice = np.array([(i, j, 0.0) for i in range(6) for j in range(6)]) * 0.02
    x = np.r_[lattice, lattice + [0.3, 0.0, 0.0], lattice + [0.0, 0.3, 0.04]]
    x += rng.uniform(-0.002, 0.002, x.shape)
    grid = NeighbourGrid(x, h)
    x = grid.sorted_points
    nb = Neighbours(neighbour_pairs(x, grid, h), neighbour_pairs(x, grid, h))
    held = x[:, 2] < 0.02  # the third block is off the wall
    right = x[:, 0] > 0.2
    slip = rng.normal(0.0, 0.01, x.shape) + np.where(right, 1.0, 0.02)[:, None] * [1, 0, 0]
    slip[~held] = 0.0
    cap = np.where(held, rng.uniform(0, 0.1, len(x)), 0.0)
    dv = passes.footprint_pinning(slip, cap, held, m, dt, nb)

    label = _patches_reference(x, held, h)
    assert label.max() == 1  # two patches
    got = passes.footprints(held, nb)
    assert (got[~held] == -1).all()
    for patch in range(2):  # the same partition
        assert len(set(got[label == patch].tolist())) == 1
    assert got[label == 0][0] != got[label == 1][0]
    want = np.zeros_like(slip)
    for patch in range(2):
        on = label == patch
        impulse = np.linalg.norm((m * slip[on]).sum(0))
        take = min(1.0, cap[on].sum() * dt / impulse)
        want[on] = -take * slip[on]
        assert (take == 1.0) == (patch == label[~right & held][0]), "left held, right slides"
    np.testing.assert_allclose(dv, want, rtol=1e-12, atol=1e-15)
    assert not dv[~held].any()
    assert ((slip + dv) ** 2).sum() <= (slip**2).sum()  # no energy added


# The tilted drop (Furmidge 1962; wetting_measures.tilted_drift): a 10 r drop at 90 degrees on a
# no-slip board at Bond number 1 settles for 6 capillary times, is tilted to a fraction of
# Furmidge's critical angle alpha_c for HYSTERESIS degrees (its own mass and base width) and
# runs 6 more. Pinned: its centre moves less than HELD spacings over the last CREEP capillary
# times (0.05 spacings per capillary time, a thirtieth of the 1.4 at which the same drop without
# hysteresis slides at 0.6 alpha_c: bench/RESULTS.md). Sliding: more than SLID spacings over the
# same time, and more than FAR in all. The brackets 0.6 and 1.6 lie outside the 25 % on
# alpha_c either side; the slow test's 0.8 and 1.25 just inside it.
HYSTERESIS = wm.TILT_HYSTERESIS
CREEP = 2
HELD, SLID, FAR = 0.1, 1.0, 3.0


def _creep(drift: list[float]) -> float:
    return drift[-1] - drift[-1 - CREEP]


def test_hysteresis_pins_a_drop_below_furmidges_angle():
    drift = wm.tilted_drift(0.6, HYSTERESIS)
    assert abs(_creep(drift)) < HELD, drift


def test_hysteresis_lets_a_drop_slide_above_furmidges_angle():
    drift = wm.tilted_drift(1.6, HYSTERESIS)
    assert _creep(drift) > SLID and drift[-1] > FAR, drift


def test_without_hysteresis_a_drop_slides_below_furmidges_angle():
    drift = wm.tilted_drift(0.6, 0.0)
    assert _creep(drift) > SLID and drift[-1] > FAR, drift


@pytest.mark.slow
@pytest.mark.parametrize(("fraction", "pins"), [(0.8, True), (1.25, False)])
def test_critical_angle_within_a_quarter_of_furmidges(fraction, pins):
    """The bisection's last bracket: alpha_c lies within 25 % of Furmidge's (the issue's)."""
    drift = wm.tilted_drift(fraction, HYSTERESIS)
    if pins:
        assert abs(_creep(drift)) < HELD, drift
    else:
        assert _creep(drift) > SLID, drift


def test_the_cap_fit_reads_gravitys_shape_on_exact_drops():
    """The reading the angles above are taken with (wetting_measures.cap_reading: `cap`'s sphere
    fit on the exact Young-Laplace drop): without gravity it reads the drop's own angle, and at
    the calibration's Bond number 0.2 gravity's flattening makes a sessile drop read low and a
    hanging one's stretch high (a spherical cap reads exactly, so the 1e-6 of the integration
    bounds the first; the signs are the physics). The drop's volume is the one asked for."""
    for theta in (60.0, 120.0):
        assert wm.cap_reading(theta, 1e-6, 16) == pytest.approx(theta, abs=1e-3)
        flat, hung = wm.cap_reading(theta, 0.2, 10), wm.cap_reading(theta, 0.2, 10, hanging=True)
        assert flat < theta - 2 and hung > theta + 2, (flat, hung)
    assert wm.true_angle(hung, 0.2, 10, hanging=True) == pytest.approx(120.0, abs=1e-6)
    x, height = wm.young_laplace_drop(60.0, 0.2)
    volume = np.pi * np.sum(0.5 * (x[1:] ** 2 + x[:-1] ** 2) * -np.diff(height))
    assert volume == pytest.approx(4 / 3 * np.pi * 0.2**1.5, rel=1e-3)  # the trapezoids' error
