"""Hostile input to `capilla bake` and to the cache readers: every case is the command a user
runs, and ends in exit 2 (bad input) or 3 (failed simulation) with one line naming the file and
the key, never a hang, a runaway read or a traceback, and with nothing already baked lost.

Most run in-process through the CLI's `main` (an unknown exception would surface here as it
would end a process); the reads that used to hang or exhaust memory run in a subprocess with a
time and memory limit, so that the old behaviour fails the test instead of the test run.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from harness import tank_scene
from hypothesis import given, settings
from hypothesis import strategies as st

from baker import cache as cache_io
from baker import memory, scene_io
from baker.errors import SceneError
from baker.limits import MAX_FRAME, SCENE_BYTES
from plugin.cli import main

try:
    from tests.test_cache_synthetic import build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import build_cache


def _scenefile():
    """The extension's TOML writer, by its file: plugin/blender/__init__.py imports bpy."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "capilla_blender_scenefile", ROOT / "plugin" / "blender" / "scenefile.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


scenefile = _scenefile()

# A tank with 105 particles of fluid: a frame bakes in milliseconds.
TANK = tank_scene("tank", 6)
BOARD_MESH = '\n[[boundary]]\nname = "board"\nshape = "mesh"\npath = "{path}"\n'
DEEP = 3000  # levels: past Python's recursion limit of 1000, where the parsers gave up


def capilla(argv: list[str], capsys) -> tuple[int, str]:
    """`capilla ARGV` in-process: (exit status, stderr). argparse's errors exit 2 too."""
    capsys.readouterr()
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    return status, capsys.readouterr().err


def one_message(err: str, *needles: str) -> None:
    message = err.strip()
    assert message.startswith("capilla: error: ") and "\n" not in message, err
    for needle in needles:
        assert needle in message, (needle, message)


def write_scene(folder: Path, text: str = TANK, name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def capilla_limited(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """`capilla ARGS` in a subprocess that may use 2 GiB of address space and `timeout` s."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))

    return subprocess.run(
        [sys.executable, "-m", "plugin.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        preexec_fn=limit,
    )


# -- files that are not files ---------------------------------------------------------------


def test_bake_dev_zero_is_refused_without_reading_it():
    res = capilla_limited("bake", "/dev/zero")
    assert res.returncode == 2, res.stderr[-2000:]
    one_message(res.stderr, "/dev/zero", "a device, not a regular file")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_fifo_or_folder_as_the_scene_is_refused_without_waiting(tmp_path, capsys, kind):
    path = tmp_path / "scene.toml"
    os.mkfifo(path) if kind == "fifo" else path.mkdir()
    status, err = capilla(["bake", path], capsys)
    assert status == 2
    one_message(err, str(path), "not a regular file")


def test_a_scene_over_the_size_limit_is_refused(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    with open(path, "wb") as f:
        f.truncate(SCENE_BYTES + 1)  # sparse: no disk written
    status, err = capilla(["bake", path], capsys)
    assert status == 2
    one_message(err, str(path), f"more than {SCENE_BYTES // 2**20} MiB")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["fifo", "/dev/zero", "folder"])
def test_a_mesh_path_that_is_not_a_file_says_so(tmp_path, capsys, kind):
    mesh = Path(kind) if kind.startswith("/") else tmp_path / "board.obj"
    if kind == "fifo":
        os.mkfifo(mesh)
    elif kind == "folder":
        mesh.mkdir()
    scene = write_scene(tmp_path, TANK + BOARD_MESH.format(path=mesh))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    one_message(err, str(scene), "boundary[1].path", str(mesh), "not a regular file")
    assert "not found" not in err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("name", ["garbage.obj", "garbage.stl"])
def test_a_garbage_mesh_is_not_a_valid_mesh(tmp_path, capsys, name):
    (tmp_path / name).write_bytes(np.random.default_rng(1).bytes(3000))  # not UTF-8 either
    scene = write_scene(tmp_path, TANK + BOARD_MESH.format(path=name))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    suffix = name.split(".")[1]
    one_message(err, "boundary[1].path", f"is not a valid .{suffix} mesh")
    assert "No module named" not in err


def test_a_mesh_path_without_an_extension_lists_the_accepted_ones(tmp_path, capsys):
    (tmp_path / "board").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    scene = write_scene(tmp_path, TANK + BOARD_MESH.format(path="board"))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    one_message(err, "boundary[1].path", "no extension", ".obj", ".stl", ".ply")
    assert "mesh mesh" not in err and "file_type" not in err


# -- nesting ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,text",
    [
        ("scene.toml", "a = " + "[" * DEEP + "]" * DEEP + "\n"),
        ("scene.json", '{"a": ' + "[" * DEEP + "]" * DEEP + "}"),
    ],
)
def test_a_scene_nested_thousands_deep_is_refused(tmp_path, capsys, name, text):
    scene = write_scene(tmp_path, text, name)
    status, err = capilla(["bake", scene], capsys)
    assert status == 2
    one_message(err, str(scene), "nested too deeply")


def test_a_set_value_nested_thousands_deep_is_refused(tmp_path, capsys):
    scene = write_scene(tmp_path)
    deep = "fluid.viscosity=" + "[" * DEEP + "]" * DEEP
    status, err = capilla(["bake", scene, "--set", deep], capsys)
    assert status == 2
    one_message(err, "fluid.viscosity", "nested too deeply")


def test_a_manifest_nested_thousands_deep_is_a_damaged_cache(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    text = cache_io.Cache(cache).manifest_path.read_text()
    deep = text.replace('"format"', '"notes": ' + "[" * DEEP + "]" * DEEP + ', "format"', 1)
    cache_io.Cache(cache).manifest_path.write_text(deep)
    status, err = capilla(["info", cache], capsys)
    assert status == 2
    one_message(err, "manifest.json", "nested too deeply")


# -- numbers that overflow ---------------------------------------------------------------------


TINY = ("particle_radius = 0.025", "particle_radius = 1e-300")
HUGE_SPHERE = (
    'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.2, 0.4, 0.3]',
    'shape = "sphere"\ncenter = [0.1, 0.1, 0.1]\nradius = 1e200',
)
NOZZLE = (
    "[[fluid.source]]",
    "[[fluid.emitter]]\nshape = 'disk'\ncenter = [0.1, 0.1, 0.5]\nnormal = [0.0, 0.0, -1.0]\n"
    "radius = 0.05\nspeed = 1.0\n\n[[fluid.source]]",
)


@pytest.mark.parametrize(
    "changes,key",
    [([TINY], "fluid.source[0]"), ([HUGE_SPHERE], "fluid.source[0]"), ([NOZZLE, TINY], "")],
    ids=["radius 1e-300", "sphere 1e200", "emitter at radius 1e-300"],
)
def test_the_memory_estimate_of_absurd_sizes_refuses_naming_the_key(tmp_path, capsys, changes, key):
    text = TANK
    for old, new in changes:
        text = text.replace(old, new)
    scene = write_scene(tmp_path, text)
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    # The key of the part with the most particles: with several at inf, the first.
    key = key or "fluid.emitter[0]"
    one_message(err, str(scene), f"{key}: this scene needs more memory than any machine has")
    assert not (tmp_path / "c").exists()


def test_the_memory_estimate_counts_in_floats_and_reaches_inf(tmp_path):
    """The estimate itself: no ZeroDivisionError (r^3 / s^3 underflowing to 0 / 0), no
    OverflowError (1e200 ** 3), no allocation of a nozzle lattice of (R / s)^2 nodes."""
    doc = tomllib.loads(TANK)
    doc["fluid"]["particle_radius"] = 1e-300
    doc["fluid"]["emitter"] = [
        {
            "shape": "disk",
            "center": [0.1, 0.1, 0.5],
            "normal": [0, 0, -1.0],
            "radius": 0.05,
            "speed": 1.0,
        }
    ]
    doc["fluid"]["source"].append({"shape": "sphere", "center": [0.1, 0.1, 0.1], "radius": 1e200})
    est = memory.estimate(scene_io.validate(doc), tmp_path)
    assert math.isinf(est.fluid_particles) and math.isinf(est.bytes)
    assert est.boundary_particles > 1e300


# -- mesh vertices ------------------------------------------------------------------------------

TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv {x} 0 1\nf 1 2 3\nf 1 2 4\nf 2 3 4\nf 1 3 4\n"


@pytest.mark.parametrize("x", ["nan", "inf", "-1e300"])
def test_a_mesh_vertex_that_is_not_a_finite_number_is_named(tmp_path, capsys, x):
    (tmp_path / "board.obj").write_text(TETRA.format(x=x))
    scene = write_scene(tmp_path, TANK + BOARD_MESH.format(path="board.obj"))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    one_message(err, "boundary[1].path", "board.obj", "vertex 3 ")
    assert not (tmp_path / "c").exists()


# -- text a TOML file cannot hold ---------------------------------------------------------------

NAMES = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=20)


@settings(max_examples=300, deadline=None)
@given(NAMES)
def test_both_toml_writers_round_trip_any_text(text):
    """The cache's scene.toml (scene_io) and the Blender extension's scene (scenefile) write
    the same TOML for any text; tomllib reads it back. Within the Basic Multilingual Plane it is
    JSON's escaping as before, so existing caches keep their scene hashes."""
    ours = scene_io.toml_string(text)
    assert scenefile.to_toml({"v": text}) == f"v = {ours}\n"
    assert tomllib.loads(f"v = {ours}")["v"] == text
    if all(ord(c) <= 0xFFFF for c in text):
        assert ours == json.dumps(text)


def test_an_emoji_name_gives_a_cache_that_resumes(tmp_path, capsys):
    scene = write_scene(tmp_path, TANK.replace('name = "tank"\nfps', 'name = "drop 💧"\nfps'))
    cache = tmp_path / "c"
    status, err = capilla(["bake", scene, "--cache", cache, "--frames", "1:2"], capsys)
    assert status == 0, err
    own = cache / "scene.toml"
    assert tomllib.loads(own.read_text(encoding="utf-8"))["scene"]["name"] == "drop 💧"
    status, err = capilla(["bake", own, "--resume", "--frames", "1:3"], capsys)
    assert status == 0, err
    assert cache_io.baked_frames(cache) == [1, 2, 3]


@pytest.mark.parametrize("how", ["json escape", "command-line byte"], ids=["json", "argv"])
def test_a_lone_surrogate_in_a_name_is_refused_naming_the_key(tmp_path, capsys, how):
    if how == "json escape":
        doc = tomllib.loads(TANK)
        scene = write_scene(tmp_path, json.dumps(doc).replace('"tank"', '"t\\ud800"', 1), "s.json")
        extra = []
    else:
        scene = write_scene(tmp_path)
        extra = ["--set", "boundary[0].name=" + os.fsdecode(b"t\xff")]  # as argv decodes it
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c", *extra], capsys)
    assert status == 2
    key = "scene.name" if how == "json escape" else "boundary[0].name"
    one_message(err, str(scene), key, "lone surrogate")


# -- frames --------------------------------------------------------------------------------------


def test_the_scene_and_the_cli_share_one_frame_limit():
    from baker import scene as scene_model
    from plugin import frames

    assert frames.MAX_FRAME is scene_model.MAX_FRAME is MAX_FRAME
    doc = tomllib.loads(TANK)
    doc["scene"]["frames"] = [1, MAX_FRAME]
    scene_io.validate(doc)
    doc["scene"]["frames"] = [1, MAX_FRAME + 1]
    with pytest.raises(SceneError) as e:
        scene_io.validate(doc, "s.toml")
    assert e.value.key == "scene.frames" and str(MAX_FRAME) in e.value.problem


@pytest.mark.timeout(60)
def test_frames_to_two_billion_are_refused_by_bake_and_info(tmp_path, capsys):
    scene = write_scene(tmp_path, TANK.replace("frames = [1, 6]", "frames = [1, 2000000000]"))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    one_message(err, str(scene), "scene.frames", f"go up to {MAX_FRAME}")
    cache = build_cache(tmp_path / "made", n_frames=2)
    doc = json.loads((cache / "manifest.json").read_text())
    doc["frames"] = [1, 2000000000]
    (cache / "manifest.json").write_text(json.dumps(doc))
    status, err = capilla(["info", cache], capsys)
    assert status == 2
    one_message(err, "manifest.json", "frames")


# -- --threads -----------------------------------------------------------------------------------


@pytest.mark.parametrize("n", ["0", "-3"])
def test_threads_below_one_is_refused(tmp_path, capsys, n):
    status, err = capilla(["bake", write_scene(tmp_path), f"--threads={n}"], capsys)
    assert status == 2
    assert "--threads" in err and "at least 1" in err
    assert not (tmp_path / "cache").exists()


def test_threads_beyond_the_cores_warns_once(tmp_path, capsys):
    import numba

    cores = numba.config.NUMBA_NUM_THREADS
    scene = write_scene(tmp_path, TANK.replace("frames = [1, 6]", "frames = [1, 2]"))
    status, err = capilla(["bake", scene, "--threads", "100000", "--progress", "none"], capsys)
    assert status == 0, err
    assert err.count("warning") == 1 and f"--threads 100000: only {cores} available" in err


# -- the density error ---------------------------------------------------------------------------


def test_a_ten_second_fixed_step_stops_on_its_density_error(tmp_path, capsys):
    scene = write_scene(
        tmp_path, TANK + '\n[time_step]\nmode = "fixed"\ndt = 10.0\ndt_max = 10.0\n'
    )
    cache = tmp_path / "c"
    status, err = capilla(["bake", scene, "--cache", cache, "--progress", "none"], capsys)
    assert status == 3, err
    one_message(err, "unstable at frame 3", "mean density error of -33", "more than 10%")
    assert "time_step.dt" in err
    assert cache_io.baked_frames(cache) == [1, 2]  # the frames before it, whole
    for frame in (1, 2):
        assert np.isfinite(cache_io.read_frame(cache, frame)["position"]).all()


# -- resume ---------------------------------------------------------------------------------------


def test_resume_after_free_with_an_edited_scene_is_refused(tmp_path, capsys):
    """bake, free --from-frame, change the viscosity, bake --resume --frames: refused naming the
    key, and the cache is as it was (the old frames stay, the manifest holds the old scene)."""
    scene = write_scene(tmp_path)
    cache = tmp_path / "c"
    assert capilla(["bake", scene, "--cache", cache, "--progress", "none"], capsys)[0] == 0
    assert capilla(["free", cache, "--from-frame", "5"], capsys)[0] == 0
    before = {p: p.read_bytes() for p in sorted(cache.rglob("*")) if p.is_file()}
    scene.write_text(
        TANK.replace("particle_radius = 0.025", "particle_radius = 0.025\nviscosity = 0.02")
    )
    status, err = capilla(
        ["bake", scene, "--cache", cache, "--resume", "--frames", "1:3", "--progress", "none"],
        capsys,
    )
    assert status == 2, err
    one_message(err, "fluid.viscosity", "0.02", "mix two simulations")
    after = {
        p: p.read_bytes()
        for p in sorted(cache.rglob("*"))
        if p.is_file() and p.name != ".manifest.lock"
    }
    assert after == {p: b for p, b in before.items() if p.name != ".manifest.lock"}


# -- cache records ---------------------------------------------------------------------------------


def test_a_non_numeric_meshing_key_is_refused_before_free_deletes_anything(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    doc = json.loads((cache / "manifest.json").read_text())
    doc["meshing"]["frames"]["abc"] = {"triangles": 1}
    (cache / "manifest.json").write_text(json.dumps(doc))
    before = sorted(cache.rglob("*"))
    status, err = capilla(["free", cache, "--from-frame", "2"], capsys)
    assert status == 2
    one_message(err, "manifest.json", "meshing.frames", '"abc"')
    assert sorted(cache.rglob("*")) == before


def _claim_rows(path: Path, rows: int) -> None:
    """Rewrite a frame's archive so that its arrays' headers claim `rows` rows."""
    import io
    import zipfile

    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    for name, raw in members.items():
        f = io.BytesIO(raw)
        version = np.lib.format.read_magic(f)
        shape, fortran, dtype = np.lib.format._read_array_header(f, version)
        header = {
            "descr": np.lib.format.dtype_to_descr(dtype),
            "fortran_order": fortran,
            "shape": (rows, *shape[1:]),
        }
        out = io.BytesIO()
        np.lib.format._write_array_header(out, header, version)
        members[name] = out.getvalue() + raw[f.tell() :]
    with zipfile.ZipFile(path, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)


@pytest.mark.parametrize("command", ["mesh", "export"])
def test_a_particle_header_claiming_1e12_rows_is_a_damaged_file(tmp_path, capsys, command):
    cache = build_cache(tmp_path / "c", n_frames=2, meshed=())
    frame = cache_io.particles_path(cache, 2)
    _claim_rows(frame, 10**12)
    status, err = capilla([command, cache], capsys)
    assert status == 2, err
    one_message(err, str(frame), "claims shape (1000000000000, 3)")


@pytest.mark.timeout(60)
def test_a_fifo_manifest_is_refused_without_waiting(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    (cache / "manifest.json").unlink()
    os.mkfifo(cache / "manifest.json")
    status, err = capilla(["info", cache], capsys)
    assert status == 2
    one_message(err, "manifest.json", "not a regular file")


# -- names that become paths --------------------------------------------------------------------

LONG = "a" * 256


@pytest.mark.parametrize(
    "extra,key",
    [
        (["--cache", f"{{dir}}/{LONG}"], "--cache"),
        (["--set", f"output.cache={LONG}"], "output.cache"),
        (["--set", f"output.cache=x/{LONG}/y"], "output.cache"),
    ],
    ids=["--cache", "output.cache", "nested output.cache"],
)
def test_a_name_over_255_bytes_is_refused_naming_the_key(tmp_path, capsys, extra, key):
    scene = write_scene(tmp_path)
    args = [a.replace("{dir}", str(tmp_path)) for a in extra]
    status, err = capilla(["bake", scene, *args], capsys)
    assert status == 2, err
    one_message(err, key, "255 bytes")


def test_a_mesh_path_with_a_name_over_255_bytes_names_the_key(tmp_path, capsys):
    scene = write_scene(tmp_path, TANK + BOARD_MESH.format(path=LONG + ".obj"))
    status, err = capilla(["bake", scene, "--cache", tmp_path / "c"], capsys)
    assert status == 2
    one_message(err, str(scene), "boundary[1].path", "255 bytes")
