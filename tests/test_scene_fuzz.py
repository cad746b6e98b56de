"""Properties: loading any scene document, text or `--set` override succeeds or raises
SceneError (never anything else); a scene that loads survives its resolved TOML unchanged."""

from __future__ import annotations

import copy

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


def _round_trips(scene) -> None:
    """The cache's scene.toml is the scene: read back, it is equal and hashes the same."""
    text = scene_io.resolved_toml(scene)
    again = scene_io.validate(scene_io.parse_document(text, ".toml", "scene.toml"), "scene.toml")
    assert again == scene
    assert scene_io.scene_sha256(again) == scene_io.scene_sha256(scene)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=80), st.sampled_from([".toml", ".json"]))
def test_any_text_parses_or_raises_scene_error(text, suffix):
    try:
        doc = scene_io.parse_document(text, suffix, "fuzz" + suffix)
    except SceneError as e:
        assert str(e).startswith("fuzz" + suffix + ": ")
        return
    assert isinstance(doc, dict)
    try:
        scene = scene_io.validate(doc, "fuzz" + suffix)
    except SceneError as e:
        assert str(e).startswith("fuzz" + suffix + ": ")
        return
    _round_trips(scene)


def _leaf_keys(model, prefix: str = "") -> list[str]:
    """Every key path the model declares, one index into each list of tables."""
    out = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        ann = field.annotation
        is_list = getattr(ann, "__origin__", None) is list
        subs = scene_io._models_of(ann.__args__[0] if is_list else ann)
        if subs:
            for sub in subs:
                out += _leaf_keys(sub, f"{key}[0]." if is_list else f"{key}.")
        out.append(key)
    return sorted(set(out))


KEYS = _leaf_keys(scene_io.Scene)
VALUES = st.sampled_from(
    [
        "1",
        "-1",
        "0",
        "0.5",
        "1e400",
        "nan",
        "true",
        '"text"',
        "[1, 2]",
        "[1, 2, 3]",
        "{ a = 1 }",
        "[[1]]",
        "unquoted words",
        "",
        "=",
        "[",
        '{ shape = "box" }',
        "2024-01-01",
    ]
)
KEY_TEXT = st.one_of(
    st.sampled_from(KEYS),
    st.sampled_from(KEYS).map(lambda k: k.replace("[0]", "[7]")),
    st.sampled_from(
        [
            "",
            ".",
            "fluid.",
            "[0]",
            "fluid..viscosity",
            "boundary[-1].adhesion",
            "boundary[x].name",
            "fluid.viscosity[0]",
            "scene.frames[0]",
            "nope",
        ]
    ),
    st.text(max_size=12),
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents, st.lists(st.tuples(KEY_TEXT, VALUES), min_size=1, max_size=3))
def test_any_override_applies_or_raises_scene_error(doc, overrides):
    doc = copy.deepcopy(doc)
    try:
        for key, value in overrides:
            scene_io.apply_override(doc, f"{key}={value}", "fuzz.toml")
        scene = scene_io.validate(doc, "fuzz.toml")
    except SceneError as e:
        assert str(e).startswith("fuzz.toml: ")
    else:
        _round_trips(scene)


VALID = {
    "fluid": {"source": [{"shape": "sphere", "center": [0, 0, 1], "radius": 0.3}]},
    "boundary": [{"shape": "box", "min": [-1, -1, 0], "max": [1, 1, 0.2]}],
}


def _accepts(key: str, value: str) -> bool:
    doc = copy.deepcopy(VALID)
    try:
        scene_io.apply_override(doc, f"{key}={value}")
        scene_io.validate(doc)
    except SceneError:
        return False
    return True


# The keys that take a number (in the valid scene above): where random numbers often validate.
NUMERIC_KEYS = [k for k in KEYS if _accepts(k, "0.5") or _accepts(k, "1")]
NUMBERS = st.one_of(
    st.floats(1e-6, 1e3, allow_nan=False), st.integers(1, 1000), st.floats(-1e3, 1e3)
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(NUMERIC_KEYS), NUMBERS), max_size=4))
def test_a_valid_scene_with_numeric_overrides_round_trips(overrides):
    doc = copy.deepcopy(VALID)
    try:
        for key, value in overrides:
            scene_io.apply_override(doc, f"{key}={value!r}", "fuzz.toml")
        scene = scene_io.validate(doc, "fuzz.toml")
    except SceneError as e:
        assert str(e).startswith("fuzz.toml: ")
        return
    _round_trips(scene)
    for key, value in overrides[-1:]:
        got = scene
        for part in scene_io._split_key(key):
            got = got[part] if isinstance(part, int) else getattr(got, part)
        assert got == value, (key, got, value)


def test_set_through_a_value_that_is_not_a_table_names_the_key():
    """`fluid = 3` with `--set fluid.viscosity=1` was once a TypeError; the error names the key."""
    for doc, item, needle in [
        ({"fluid": 3}, "fluid.viscosity=1", "fluid.viscosity: --set: fluid is 3"),
        ({"fluid": [1]}, "fluid.viscosity=1", "fluid.viscosity: --set: fluid is a list"),
        ({"boundary": {}}, "boundary[0].adhesion=1", "boundary in the scene is not a list"),
        ({"boundary": []}, "boundary[0].adhesion=1", "boundary has 0 element(s), no [0]"),
        ({}, "fluid..viscosity=1", "malformed key"),
        ({}, "boundary[-1].adhesion=1", "malformed key"),
    ]:
        try:
            scene_io.apply_override(doc, item, "s.toml")
        except SceneError as e:
            assert str(e).startswith("s.toml: ") and needle in str(e), str(e)
        else:
            raise AssertionError(f"{item} on {doc} was accepted")
