"""Property: loading any scene document succeeds or raises SceneError, never anything else."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baker import scene_io
from baker.errors import SceneError

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
)
vec = st.one_of(st.lists(st.floats(-5, 5), min_size=0, max_size=4), scalars)
source = st.fixed_dictionaries(
    {"shape": st.sampled_from(["box", "sphere", "mesh", "cone", 3])},
    optional={
        "min": vec,
        "max": vec,
        "center": vec,
        "radius": scalars,
        "path": scalars,
        "velocity": vec,
        "extra": scalars,
    },
)
documents = st.fixed_dictionaries(
    {},
    optional={
        "scene": st.fixed_dictionaries(
            {},
            optional={
                "fps": scalars,
                "frames": vec,
                "gravity": vec,
                "name": scalars,
                "domain": scalars,
            },
        ),
        "fluid": st.fixed_dictionaries(
            {},
            optional={
                "particle_radius": scalars,
                "viscosity": scalars,
                "rest_density": scalars,
                "source": st.one_of(st.lists(source, max_size=3), scalars),
                "surface_tension": st.one_of(
                    scalars,
                    st.fixed_dictionaries({}, optional={"cohesion": scalars, "curvature": scalars}),
                ),
            },
        ),
        "boundary": st.one_of(st.lists(source, max_size=2), scalars),
        "solver": st.dictionaries(
            st.sampled_from(["min_iterations", "max_iterations", "x"]), scalars
        ),
        "time_step": st.dictionaries(st.sampled_from(["mode", "cfl", "dt", "dt_max"]), scalars),
        "junk": scalars,
    },
)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_any_document_loads_or_raises_scene_error(doc):
    try:
        scene = scene_io.validate(doc, "fuzz.toml")
    except SceneError as e:
        assert str(e).startswith("fuzz.toml: ")
    else:
        assert scene.fluid.particle_radius > 0


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=80), st.sampled_from([".toml", ".json"]))
def test_any_text_parses_or_raises_scene_error(text, suffix):
    try:
        doc = scene_io.parse_document(text, suffix, "fuzz" + suffix)
    except SceneError:
        return
    try:
        scene_io.validate(doc, "fuzz" + suffix)
    except SceneError:
        pass
    json.dumps(doc, default=str)
