"""Keyframed rigid motion (baker/motion.py) against hand values: Euler order, linear translation,
slerp, hold outside the keys, and the rigid velocity of a point."""

import math
from types import SimpleNamespace as Key

import numpy as np
import pytest

from baker.motion import Motion, euler_xyz_quaternion, quat_matrix

S = math.sqrt(0.5)


def motion(*keys) -> Motion:
    return Motion.from_keyframes(
        [Key(time=t, translation=tr, rotation_euler=rot) for t, tr, rot in keys]
    )


def rot(degrees) -> np.ndarray:
    return quat_matrix(euler_xyz_quaternion(degrees))


def test_euler_is_blender_xyz_order():
    """R = Rz Ry Rx: X is applied first (Blender's XYZ). x = (0,1,0) under (90, 0, 90): Rx takes
    y to z, and Rz leaves z alone; the other order would give (-1, 0, 0)."""
    np.testing.assert_allclose(rot((90, 0, 90)) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot((0, 0, 90)) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot((0, 90, 0)) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(rot((30, -50, 170)) @ rot((30, -50, 170)).T, np.eye(3), atol=1e-14)


def test_linear_translation_slerp_and_hold():
    m = motion((0.0, (0, 0, 0), (0, 0, 0)), (1.0, (1, 0, 0), (0, 0, 90)))
    assert m.moves
    p = m.pose(0.5)
    np.testing.assert_allclose(p.translation, [0.5, 0, 0])
    np.testing.assert_allclose(p.rotation, rot((0, 0, 45)), atol=1e-15)
    np.testing.assert_allclose(p.apply(np.array([[1.0, 0, 0]])), [[0.5 + S, S, 0]], atol=1e-15)
    # Before the first key and after the last the pose holds and nothing moves.
    np.testing.assert_allclose(m.pose(-3.0).apply(np.array([[1.0, 0, 0]])), [[1, 0, 0]])
    np.testing.assert_allclose(m.pose(7.0).apply(np.array([[1.0, 0, 0]])), [[1, 1, 0]], atol=1e-15)
    for t in (-3.0, 1.0, 7.0):
        lin, omega = m.velocity(t)
        assert not lin.any() and not omega.any()


def test_slerp_three_keys_and_shorter_arc():
    m = motion(
        (0.0, (0, 0, 0), (0, 0, 0)),
        (2.0, (0, 0, 2), (0, 0, 120)),
        (3.0, (0, 0, 2), (90, 0, 120)),
    )
    np.testing.assert_allclose(m.pose(0.5).rotation, rot((0, 0, 30)), atol=1e-15)
    np.testing.assert_allclose(m.pose(0.5).translation, [0, 0, 0.5])
    # Second segment: Rz(120) Rx(a), a from 0 to 90 degrees, is a turn about the body's X axis,
    # which points along (cos 120, sin 120, 0) in the world: halfway is a = 45 degrees.
    np.testing.assert_allclose(m.pose(2.5).rotation, rot((45, 0, 120)), atol=1e-15)
    axis = [math.cos(math.radians(120)), math.sin(math.radians(120)), 0]
    np.testing.assert_allclose(m.velocity(2.5)[1], np.multiply(axis, math.pi / 2), atol=1e-14)
    # Keys 270 degrees apart turn the short way (-90 degrees).
    short = motion((0.0, (0, 0, 0), (0, 0, 0)), (1.0, (0, 0, 0), (0, 0, 270)))
    np.testing.assert_allclose(short.pose(0.5).rotation, rot((0, 0, -45)), atol=1e-15)


def test_point_velocity_hand_value_and_finite_difference():
    m = motion((0.0, (0, 0, 0), (0, 0, 0)), (1.0, (1, 0, 0), (0, 0, 90)))
    lin, omega = m.velocity(0.5)
    np.testing.assert_allclose(lin, [1, 0, 0])
    np.testing.assert_allclose(omega, [0, 0, math.pi / 2], atol=1e-15)
    # The point (1, 0, 0) of the body sits at (0.5 + S, S, 0) at t = 0.5 and moves at
    # (1, 0, 0) + omega x (S, S, 0).
    world = m.pose(0.5).apply(np.array([[1.0, 0, 0]]))
    v = m.point_velocity(0.5, world)
    np.testing.assert_allclose(v, [[1 - math.pi / 2 * S, math.pi / 2 * S, 0]], atol=1e-14)
    # Against the derivative of the pose, for a generic motion and points.
    g = motion((0.0, (0.3, -1, 2), (10, 20, 30)), (0.7, (1, 0.5, 1.5), (-40, 60, 100)))
    rest = np.random.default_rng(1).normal(size=(20, 3))
    eps = 1e-6
    fd = (g.pose(0.3 + eps).apply(rest) - g.pose(0.3 - eps).apply(rest)) / (2 * eps)
    np.testing.assert_allclose(g.point_velocity(0.3, g.pose(0.3).apply(rest)), fd, atol=1e-7)
    # The speed bound covers every one of those points.
    reach = float(np.linalg.norm(rest, axis=1).max())
    assert np.linalg.norm(fd, axis=1).max() <= g.max_speed(0.29, 0.31, reach)


def test_static_keys_do_not_move_and_one_key_is_a_placement():
    one = motion((0.0, (1, 2, 3), (0, 0, 90)))
    assert not one.moves
    np.testing.assert_allclose(one.pose(5.0).apply(np.array([[1.0, 0, 0]])), [[1, 3, 3]])
    same = motion((0.0, (1, 2, 3), (0, 0, 90)), (1.0, (1, 2, 3), (0, 0, 90)))
    assert not same.moves
    assert same.max_speed(0.0, 1.0, 10.0) == pytest.approx(0.0, abs=1e-12)
