"""The step's two bundles in baker/solver.py: the fluid state's per-particle arrays are those of
PARTICLE_FIELDS, with their declared dtypes and shapes, through every operation that changes the
particle set; the passes' constants follow the simulation's attributes."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np

from baker import scene_io
from baker.cache import Cache
from baker.solver import PARTICLE_FIELDS, FluidState, Simulation
from baker.warmup import SCENE


def _check(state: FluidState, n: int) -> None:
    for f in PARTICLE_FIELDS:
        arr = getattr(state, f.name)
        assert arr.dtype == f.dtype and arr.shape == (n, *f.shape), f.name
        assert arr.flags.c_contiguous, f.name


def _state(n: int) -> FluidState:
    rng = np.random.default_rng(2)
    state = FluidState.start(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), emitters=1)
    state.p = rng.uniform(0, 10, n)
    state.a_p = rng.normal(size=(n, 3))
    return state


def test_the_table_declares_every_array_of_the_state():
    arrays = [
        f.name for f in dataclasses.fields(FluidState) if f.type in ("np.ndarray", np.ndarray)
    ]
    assert arrays == [f.name for f in PARTICLE_FIELDS]
    state = _state(6)
    _check(state, 6)
    assert state.arrays().keys() == {f.name for f in PARTICLE_FIELDS}
    assert (state.next_id, state.emitted) == (6, (0,))
    np.testing.assert_array_equal(state.ids, np.arange(6))


def test_a_frame_gets_what_cache_write_frame_takes():
    params = list(inspect.signature(Cache.write_frame).parameters.values())[2:]  # self, frame
    # The keyword-only ones (color) the bake derives from the state and the scene.
    taken = [p.name for p in params if p.kind != inspect.Parameter.KEYWORD_ONLY]
    assert list(_state(3).frame_arrays()) == taken


def test_permute_remove_and_emit_keep_the_rows_together():
    state = _state(8)
    before = {k: v.copy() for k, v in state.arrays().items()}
    order = np.array([3, 1, 7, 0, 2, 6, 5, 4])
    state.permute(order)
    _check(state, 8)
    for name, arr in state.arrays().items():
        np.testing.assert_array_equal(arr, before[name][order])
    inside = state.ids % 3 != 0
    kept = {k: v[inside] for k, v in state.arrays().items()}
    state.keep(inside)
    _check(state, 5)
    for name, arr in state.arrays().items():
        np.testing.assert_array_equal(arr, kept[name])
    x_new, v_new = np.ones((2, 3)), np.full((2, 3), 2.0)
    state.append(x_new, v_new)
    _check(state, 7)
    np.testing.assert_array_equal(state.ids[-2:], [8, 9])  # after every id given, never reused
    assert state.next_id == 10
    np.testing.assert_array_equal(state.x[-2:], x_new)
    np.testing.assert_array_equal(state.v[-2:], v_new)
    for f in PARTICLE_FIELDS:
        if f.name not in ("x", "v", "ids"):  # source 0 and age 0 included
            assert not getattr(state, f.name)[-2:].any(), f.name  # no pressure history yet


def test_the_constants_follow_the_simulation(tmp_path):
    """A bench that switches gravity off for a while (bench/drop_scale.py --relax) or scales the
    mass changes the simulation's attributes; the passes must see it at the next step."""
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    sim = Simulation(scene_io.load(path)[0], tmp_path)
    const = sim.constants
    assert const.gravity == (0.0, 0.0, -9.81) and const.m == sim.mass
    # One compiled signature of every pass: Python floats and a bool, whatever the scene held.
    scalars = (const.m, const.rho0, const.h, const.mu, const.nu, const.cohesion, const.curvature)
    assert all(type(v) is float for v in (*scalars, *const.gravity, const.relaxation))
    assert type(const.density_spline) is bool
    sim.gravity[:] = 0.0
    sim.mass *= 2.0
    assert sim.constants.gravity == (0.0, 0.0, 0.0) and sim.constants.m == 2.0 * const.m
