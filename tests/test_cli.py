"""The `capilla` command itself: --version, lazy imports (--help, info and free start without
numba, trimesh, pydantic), frame sets, `free` without a flag, and `scene-schema`."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import jsonschema
import pytest
from conftest import ROOT
from conftest import run_capilla as capilla

from plugin.cli import main
from plugin.errors import UsageError
from plugin.frames import (
    MAX_FRAME,
    frame_path,
    has_frame_pattern,
    parse_frame_selection,
    parse_frame_set,
    parse_frames,
)

try:
    from tests.test_cache_synthetic import build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import build_cache

HEAVY = ("numba", "trimesh", "pydantic", "scipy", "matplotlib", "pxr", "dask", "openvdb")


def test_version_is_the_package_metadata():
    res = capilla("--version")
    assert res.returncode == 0 and res.stdout == f"capilla {version('capilla')}\n"


def _heavy_modules_after(argv: list[str]) -> list[str]:
    """Run `capilla ARGV` in a fresh interpreter; the heavy packages it imported."""
    code = (
        "import sys\n"
        "from plugin.cli import main\n"
        "try:\n"
        f"    status = main({argv!r})\n"
        "except SystemExit as e:\n"
        "    status = e.code\n"
        f"print(repr(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))\n"
        "sys.exit(status)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert res.returncode in (0, 2), res.stderr
    return eval(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["bake", "--help"], ["mesh", "-h"]])
def test_help_imports_nothing_heavy(argv):
    assert _heavy_modules_after(argv) == []


def test_info_and_free_import_nothing_heavy(tmp_path):
    cache = build_cache(tmp_path / "c", n_frames=3)
    assert _heavy_modules_after(["info", str(cache)]) == []
    assert _heavy_modules_after(["free", str(cache)]) == []
    assert _heavy_modules_after(["free", str(cache), "--from-frame", "3"]) == []


def test_free_without_a_flag_removes_nothing_and_names_the_flags(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    (cache / "notes.txt").write_text("mine")
    before = sorted((p.relative_to(cache), p.stat().st_size) for p in cache.rglob("*"))
    assert main(["free", str(cache)]) == 2
    err = capsys.readouterr().err
    assert str(cache) in err and all(flag in err for flag in ("--all", "--from-frame", "--meshes"))
    assert sorted((p.relative_to(cache), p.stat().st_size) for p in cache.rglob("*")) == before


@pytest.mark.parametrize(
    "text,frames",
    [
        ("1:4", [1, 2, 3, 4]),
        ("7", [7]),
        (" 2 : 5 ", [2, 3, 4, 5]),
        ("0-2", [0, 1, 2]),
        ("1-9x2", [1, 3, 5, 7, 9]),
        ("1-72x24", [1, 25, 49]),
        ("1-3,10-11", [1, 2, 3, 10, 11]),
        ("5,3,3,1", [1, 3, 5]),
    ],
)
def test_frame_sets(text, frames):
    assert parse_frame_set(text) == frames


@pytest.mark.parametrize(
    "text,needle",
    [
        ("5:1", "the first frame is after the last"),
        ("9-2", "the first frame is after the last"),
        ("x", "expected A:B"),
        ("1:", "expected A:B"),
        ("1:2:3", "expected A:B"),
        ("1.5", "whole frames"),
        ("1-3x0", "expected A:B"),
        ("-3", "not negative"),
        ("", "expected A:B"),
        (f"1-{MAX_FRAME + 1}", f"frame numbers go up to {MAX_FRAME}"),
    ],
)
def test_bad_frame_sets_are_usage_errors(text, needle):
    with pytest.raises(UsageError, match="--frames") as err:
        parse_frame_set(text)
    assert needle in str(err.value) and len(str(err.value)) < 200


def test_ranges_refuse_gaps():
    assert parse_frames("3:8") == (3, 8) and parse_frames("4-6") == (4, 6)
    with pytest.raises(UsageError, match="without gaps"):
        parse_frames("1-9x2")


def test_bad_frames_on_the_command_line_exit_2(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    assert main(["mesh", str(cache), "--frames", "1:2:3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("capilla: error: --frames '1:2:3'") and "Traceback" not in err


# -------------------------------------------------------------------------------------------
# scene-schema


@pytest.fixture(scope="module")
def schema_run() -> subprocess.CompletedProcess:
    return capilla("scene-schema")


@pytest.fixture(scope="module")
def schema(schema_run) -> dict:
    assert schema_run.returncode == 0, schema_run.stderr
    return json.loads(schema_run.stdout)


def test_scene_schema_is_a_stable_valid_json_schema(schema_run, schema):
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema_run.stdout == json.dumps(schema, indent=2, sort_keys=True) + "\n"
    assert capilla("scene-schema").stdout == schema_run.stdout
    from plugin import commands

    assert commands.scene_schema() == schema  # the Python API gives the same


def _fields(schema: dict):
    """(model name, field name, field schema) for every declared field."""
    for model, sub in schema["$defs"].items():
        for name, field in sub.get("properties", {}).items():
            yield model, name, field
    for name, field in schema["properties"].items():
        yield "Scene", name, field


def test_every_field_has_a_doc_a_unit_and_its_default(schema):
    from baker import scene as scene_model

    for model, name, field in _fields(schema):
        if name == "shape":  # the tag of a union member: a constant, documented by its union
            continue
        assert field["description"].strip(), (model, name)
        assert "\n" not in field["description"], (model, name)
        assert isinstance(field["unit"], str), (model, name)
        declared = getattr(scene_model, model).model_fields[name]
        if declared.is_required():
            assert "default" not in field, (model, name)
        else:
            dumped = declared.default
            if hasattr(dumped, "model_dump"):
                dumped = dumped.model_dump(mode="json")
            assert field["default"] == json.loads(json.dumps(dumped)), (model, name)


def test_schema_units_and_limits_are_the_models(schema):
    tension = schema["$defs"]["SurfaceTension"]["properties"]
    assert tension["cohesion"]["unit"] == "m^4/(kg s^2)"
    assert tension["curvature"]["unit"] == "m/s^2"
    for boundary in ("BoxBoundary", "MeshBoundary"):
        props = schema["$defs"][boundary]["properties"]
        assert props["adhesion"]["unit"] == "m^4/(kg s^2)"
        assert props["adhesion"]["minimum"] == 0 and props["adhesion"]["type"] == "number"
    fluid = schema["$defs"]["Fluid"]["properties"]
    radius = fluid["particle_radius"]
    assert radius == {
        "default": 0.05,
        "description": radius["description"],
        "exclusiveMinimum": 0,
        "maximum": 10,
        "title": "Particle Radius",
        "type": "number",
        "unit": "m",
    }
    assert fluid["viscosity"]["unit"] == "m^2/s"
    mode = schema["$defs"]["TimeStep"]["properties"]["mode"]
    assert mode["enum"] == ["adaptive", "fixed"] and mode["default"] == "adaptive"


def test_schema_agrees_with_the_model_on_scenes(schema):
    """Every example scene passes the schema; mistakes the model refuses, the schema refuses."""
    validator = jsonschema.Draft202012Validator(schema)
    examples = sorted(ROOT.glob("examples/*/*.toml"))
    assert len(examples) >= 3
    for path in examples:
        doc = tomllib.loads(path.read_text())
        assert not list(validator.iter_errors(doc)), path
    doc = tomllib.loads((ROOT / "examples/drop_on_board/scene.toml").read_text())
    for key, value in [
        ("viscosity", -1.0),
        ("particle_radius", 0),
        ("particle_radius", "big"),
        ("colour", 3),
        ("surface_tension", {"cohesion": 1.0, "tension": 2.0}),
    ]:
        bad = json.loads(json.dumps(doc))
        bad["fluid"][key] = value
        assert list(validator.iter_errors(bad)), (key, value)


def test_frame_selections_are_ranges_or_sets():
    assert parse_frame_selection("2:6") == (2, 6)
    assert parse_frame_selection("1-9x4") == frozenset({1, 5, 9})
    assert parse_frame_selection("1-3,5") == frozenset({1, 2, 3, 5})


@pytest.mark.parametrize(
    "pattern,path",
    [
        ("out/f_$F4.png", "out/f_0012.png"),
        ("out/f_$F.png", "out/f_12.png"),
        ("out/shot.####.png", "out/shot.0012.png"),
        ("out/f#.png", "out/f12.png"),
        ("out/f_%04d.png", "out/f_0012.png"),
        ("out/f_%d.png", "out/f_12.png"),
        ("out/f_$F6.png", "out/f_000012.png"),
    ],
)
def test_frame_patterns(pattern, path):
    assert has_frame_pattern(pattern)
    assert frame_path(pattern, 12) == Path(path)


def test_bad_frame_patterns():
    assert not has_frame_pattern("out/f.png") and not has_frame_pattern("out_####/f.png")
    with pytest.raises(UsageError, match="once"):
        frame_path("out/f_##_%04d.png", 3)
    with pytest.raises(UsageError, match="no frame pattern"):
        frame_path("out/f.png", 3)


@pytest.mark.slow
def test_stepped_frames_and_patterns_end_to_end(tmp_path, capsys):
    """`mesh --frames 1-5x2` meshes frames 1, 3 and 5 only; `preview --frames 1-5x2 -o
    f_$F4.png` names each picture after its frame; `export --frames 1-5x2` exports those three."""
    from baker.cache import read_manifest
    from plugin.tools.cachetools import meshed_frames

    cache = build_cache(tmp_path / "c", n_frames=5, meshed=())
    assert meshed_frames(cache) == []
    assert main(["mesh", str(cache), "--frames", "1-5x2"]) == 0
    assert meshed_frames(cache) == [1, 3, 5]
    out = tmp_path / "shots"
    assert main(["preview", str(cache), "--frames", "1-5x2", "-o", str(out / "f_$F4.png")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["f_0001.png", "f_0003.png", "f_0005.png"]
    assert main(["preview", str(cache), "--frame", "4", "-o", str(out / "one.%03d.png")]) == 0
    assert (out / "one.004.png").is_file()
    assert main(["export", str(cache), "--frames", "1-5x2", "--usd", str(tmp_path / "x.usda")]) == 0
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "x.usda"))
    points = UsdGeom.Points(stage.GetPrimAtPath("/Fluid/Particles"))
    assert points.GetPointsAttr().GetTimeSamples() == [1.0, 3.0, 5.0]
    assert read_manifest(cache)["frame_stats"]  # the cache itself is untouched
    capsys.readouterr()
    assert main(["preview", str(cache), "--frames", "1-3", "-o", str(out / "f_$F4.exr")]) == 2
    assert "PNG" in capsys.readouterr().err
