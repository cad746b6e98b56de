"""Attacks through hostile input: NaN and infinite values for every kind of scene number,
numbers at the ends of the float range, scene files that are not files (/dev/zero, a FIFO, a
sparse file of gigabytes), documents nested thousands deep, hostile names (outside the Basic
Multilingual Plane, lone surrogates, longer than a file name), and bad flags on every command.

Deeper runs elsewhere: tests/test_bake_cli.py (the bad-scene table, end to end too),
tests/test_scene_fuzz.py (random documents, texts and --set overrides), tests/test_cli.py
(frame sets and patterns), tests/test_farm.py (bad --vary).
"""

from __future__ import annotations

import json
import tomllib

import pytest
from attacks import (
    SCENE,
    SILENT,
    Attack,
    baked,  # noqa: F401 - the session's cache, a fixture
    edit_manifest,
    fifo,
    params,
    run_attack,
    run_first,
    scene_with,
    sparse,
    symlink,
    write,
)

NEW = "{tmp}/new"
BAKE = ("bake", "{scene}", "--cache", NEW, "--progress", "none")
DEEP = 3000  # nesting that overflows a recursive parser (Python's limit is 1000 frames)


def bake_set(*items: str) -> tuple[str, ...]:
    return BAKE + tuple(x for item in items for x in ("--set", item))


def key_re(key: str) -> str:
    """The message's prefix for a scene key: `SCENE: KEY: `."""
    return "{scene}: " + key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]") + ": "


# ---------------------------------------------------------------------------------------------
# NaN and infinities: every kind of number a scene holds, through --set (TOML reads nan, inf).

SCALARS = [
    "fluid.particle_radius",
    "fluid.viscosity",
    "fluid.rest_density",
    "fluid.surface_tension.cohesion",
    "scene.fps",
    "boundary[0].adhesion",
    "boundary[0].friction",
    "time_step.dt_max",
    "time_step.cfl",
    "solver.max_density_error",
]
VECTORS = ["scene.gravity", "fluid.source[0].min", "scene.domain.max"]
NON_FINITE = {"nan": "nan", "inf": "inf", "minus-inf": "-inf"}

NAN_INF = [
    Attack(f"set-{name}-{key}", bake_set(f"{key}={value}"), 2, key_re(key))
    for key in SCALARS
    for name, value in NON_FINITE.items()
]


def vector_re(key: str) -> str:
    """A vector's key, or its table's (a NaN corner fails `min below max` there first)."""
    table, _, leaf = key.rpartition(".")
    return key_re(table)[:-2] + rf"(\.{leaf})?: "


NAN_INF += [
    Attack(f"set-{name}-{key}", bake_set(f"{key}=[0.3, 0.3, {value}]"), 2, vector_re(key))
    for key in VECTORS
    for name, value in NON_FINITE.items()
]


def json_scene(change):
    """A setup that writes the session's scene as project/scene.json, changed by `change`
    (text in, text out: JSON's NaN and 1e999 are spellings a dict cannot carry)."""

    def setup(case) -> None:
        text = json.dumps(tomllib.loads(SCENE))
        (case.project / "scene.json").write_text(change(text))

    return setup


NAN_INF += [
    Attack(
        "json-scene-nan-literal",
        ("bake", "{project}/scene.json", "--cache", NEW),
        2,
        r"{project}/scene\.json: fluid\.particle_radius: ",
        setup=json_scene(lambda t: t.replace('"particle_radius": 0.025', '"particle_radius": NaN')),
    ),
    Attack(
        "json-scene-overflowing-literal",
        ("bake", "{project}/scene.json", "--cache", NEW),
        2,
        r"{project}/scene\.json: scene\.fps: ",
        setup=json_scene(lambda t: t.replace('"fps": 24', '"fps": 1e999')),
    ),
]


# ---------------------------------------------------------------------------------------------
# Numbers at the ends of the range

SPHERE = 'shape = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [0.3, 0.3, 0.35]'


def tank_vertex(value: str):
    """A setup that gives the scene's tank mesh a vertex at (VALUE, 0, 0) on a face of its own."""

    def setup(case) -> None:
        path = case.project / "meshes" / "tank.obj"
        lines = path.read_text().splitlines()
        n = sum(1 for line in lines if line.startswith("v "))
        lines += [f"v {value} 0 0", "v 0.1 0 0", "v 0 0.1 0", f"f {n + 1} {n + 2} {n + 3}"]
        path.write_text("\n".join(lines) + "\n")

    return setup


NUMBERS = [
    Attack(
        "radius-1e-300",
        bake_set("fluid.particle_radius=1e-300"),
        2,
        # The memory estimate names the source that needs the most particles, and the radius.
        key_re("fluid.source[0]") + r"this scene needs more memory.*particle_radius = 1e-300",
        fails_on_main="ZeroDivisionError in the memory estimate",
    ),
    Attack(
        "sphere-radius-1e200",
        BAKE,
        2,
        key_re("fluid.source[0]"),
        setup=scene_with((SPHERE, 'shape = "sphere"\ncenter = [0.2, 0.2, 0.2]\nradius = 1e200')),
        fails_on_main="OverflowError in the memory estimate",
    ),
    Attack(
        "mesh-vertex-minus-1e300",
        BAKE,
        2,
        key_re("boundary[0].path") + r".*tank\.obj",
        setup=tank_vertex("-1e300"),
        fails_on_main="OverflowError in the memory estimate (a vertex at -1e300)",
    ),
    Attack(
        "mesh-vertex-nan",
        BAKE,
        2,
        key_re("boundary[0].path") + r".*tank\.obj.*vertex",
        setup=tank_vertex("nan"),
        timeout=60,
        fails_on_main="a NaN vertex in a boundary mesh is accepted (exit 0, faces lost)",
    ),
    Attack(
        "mesh-vertex-inf",
        BAKE,
        2,
        key_re("boundary[0].path") + r".*tank\.obj.*vertex",
        setup=tank_vertex("inf"),
        timeout=60,
        fails_on_main="as the NaN vertex: an infinite vertex is not refused",
    ),
    Attack(
        "source-box-1e200",
        bake_set("fluid.source[0].max=[1e200, 1e200, 1e200]"),
        2,
        key_re("fluid.source[0]"),
        fails_on_main="as the sphere: OverflowError in the memory estimate",
    ),
    Attack(
        "domain-1e300",
        bake_set("scene.domain.min=[-1e300, -1e300, -1e300]", "scene.frames=[1, 1]"),
        0,
        SILENT,
        outputs=("new",),
    ),
    Attack(
        "frames-up-to-2e9",
        bake_set("scene.frames=[1, 2000000000]"),
        2,
        key_re("scene.frames"),
        timeout=5,
        fails_on_main="the scene model has no frame limit (the CLI's is 1048574): it bakes on",
    ),
    Attack(
        "frames-past-the-cli-limit",
        bake_set("scene.frames=[1048570, 1048575]"),
        2,
        key_re("scene.frames"),
        timeout=5,
        fails_on_main="the scene model and the CLI do not share one frame limit",
    ),
    Attack("frames-negative", bake_set("scene.frames=[-5, 3]"), 2, key_re("scene.frames")),
    Attack("frames-reversed", bake_set("scene.frames=[3, 1]"), 2, key_re("scene.frames")),
    Attack("frames-float", bake_set("scene.frames=[1, 2.5]"), 2, r"scene\.frames"),
    Attack(
        "max-iterations-1e30",
        bake_set("solver.max_iterations=1000000000000000000000000000000"),
        2,
        key_re("solver.max_iterations"),
    ),
    Attack(
        "checkpoint-every-0", bake_set("output.checkpoint_every=0"), 2, r"output\.checkpoint_every"
    ),
    Attack("gravity-two-values", bake_set("scene.gravity=[0, 0]"), 2, r"scene\.gravity"),
    Attack("gravity-a-string", bake_set("scene.gravity=down"), 2, r"scene\.gravity"),
    Attack("radius-above-limit", bake_set("fluid.particle_radius=1e308"), 2, r"particle_radius"),
    Attack(
        "cohesion-1e300",
        bake_set("fluid.surface_tension.cohesion=1e300"),
        2,
        r"fluid\.surface_tension|time_step\.capillary",
    ),
    Attack(
        "gravity-1e300",
        bake_set("scene.gravity=[0, 0, -1e300]", "scene.frames=[1, 2]"),
        3,
        r"unstable at frame \d+",
        timeout=60,
        outputs=("new",),
    ),
    Attack(
        "fixed-dt-10s",
        # Frame 2 is one step from rest, which the solve still holds; frame 3's step is not.
        bake_set('time_step.mode="fixed"', "time_step.dt=10", "scene.frames=[1, 3]"),
        3,
        r"unstable at frame 3 .*mean density error .*time_step\.dt",
        timeout=60,
        outputs=("new",),
        fails_on_main="a fixed dt of 10 s bakes with a -30 % density error and exits 0",
    ),
    Attack(
        "fixed-dt-1e-300",
        bake_set('time_step.mode="fixed"', "time_step.dt=1e-300"),
        2,
        key_re("time_step")[:-2] + r".*time_step\.dt \(1e-300 s\) is below time_step\.dt_min",
        timeout=5,
        fails_on_main="new: a fixed dt far below time_step.dt_min is accepted and never ends",
    ),
]


# ---------------------------------------------------------------------------------------------
# Scene files that are not scene files

GIB = 2**30


def nested(depth: int, open_: str, close: str, leaf: str = "1") -> str:
    return open_ * depth + leaf + close * depth


FILES = [
    Attack(
        "scene-is-dev-zero",
        ("bake", "/dev/zero", "--cache", NEW),
        2,
        r"/dev/zero: ",
        process=True,
        memory=GIB // 2,
        timeout=60,
        fails_on_main="bake /dev/zero reads until memory runs out (no size limit)",
    ),
    Attack(
        "scene-is-fifo",
        ("bake", "{project}/pipe.toml", "--cache", NEW),
        2,
        r"{project}/pipe\.toml: ",
        setup=fifo("project/pipe.toml"),
        process=True,
        timeout=10,
        fails_on_main="a FIFO as the scene file hangs (read only regular files)",
    ),
    Attack(
        "scene-is-sparse-300mib",
        ("bake", "{project}/big.toml", "--cache", NEW),
        2,
        r"{project}/big\.toml: ",
        setup=sparse("project/big.toml", 300 * 2**20),
        process=True,
        memory=GIB // 2,
        timeout=60,
        fails_on_main="a scene file of gigabytes is read whole (no size limit)",
        slow=True,
    ),
    Attack(
        "scene-is-folder",
        ("bake", "{project}", "--cache", NEW),
        2,
        r"{project}: cannot read the scene file",
    ),
    Attack(
        "scene-missing",
        ("bake", "{project}/nope.toml", "--cache", NEW),
        2,
        r"{project}/nope\.toml: scene file not found",
    ),
    Attack(
        "scene-binary-garbage",
        ("bake", "{project}/g.toml", "--cache", NEW),
        2,
        r"{project}/g\.toml: ",
        setup=write("project/g.toml", bytes(range(256)) * 8),
    ),
    Attack(
        "scene-utf16",
        ("bake", "{project}/u.toml", "--cache", NEW),
        2,
        r"{project}/u\.toml: ",
        setup=write("project/u.toml", SCENE.encode("utf-16")),
    ),
    Attack(
        "scene-utf8-bom",
        ("bake", "{project}/b.toml", "--cache", NEW),
        2,
        r"{project}/b\.toml: ",
        setup=write("project/b.toml", b"\xef\xbb\xbf" + SCENE.encode()),
    ),
    Attack(
        "scene-empty",
        ("bake", "{project}/e.toml", "--cache", NEW),
        2,
        r"{project}/e\.toml: fluid: required key is missing",
        setup=write("project/e.toml", b""),
    ),
    Attack(
        "scene-symlink-to-decoy-text",
        ("bake", "{project}/link.toml", "--cache", NEW),
        2,
        r"{project}/link\.toml: TOML syntax error",
        setup=symlink("project/link.toml", "{decoy}/notes.txt"),
    ),
    Attack(
        "scene-name-too-long",
        ("bake", "{project}/" + "s" * 300 + ".toml", "--cache", NEW),
        2,
        r"s{300}\.toml: ",
    ),
    Attack(
        "scene-json-holding-toml",
        ("bake", "{project}/t.json", "--cache", NEW),
        2,
        r"{project}/t\.json: JSON syntax error",
        setup=write("project/t.json", SCENE),
    ),
    Attack(
        "scene-toml-nested-arrays",
        ("bake", "{project}/n.toml", "--cache", NEW),
        2,
        r"{project}/n\.toml: ",
        setup=write("project/n.toml", "x = " + nested(DEEP, "[", "]") + "\n"),
        fails_on_main="RecursionError on TOML nested 3,000 deep",
    ),
    Attack(
        "scene-toml-nested-tables",
        ("bake", "{project}/n.toml", "--cache", NEW),
        2,
        r"{project}/n\.toml: ",
        setup=write("project/n.toml", "x = " + nested(DEEP, "{ a = ", " }") + "\n"),
        fails_on_main="RecursionError on TOML nested 3,000 deep (inline tables)",
    ),
    Attack(
        "scene-json-nested-arrays",
        ("bake", "{project}/n.json", "--cache", NEW),
        2,
        r"{project}/n\.json: ",
        setup=write("project/n.json", '{"x": ' + nested(DEEP, "[", "]") + "}"),
        fails_on_main="RecursionError on JSON nested 3,000 deep",
    ),
    Attack(
        "set-value-nested-arrays",
        bake_set("fluid.viscosity=" + nested(DEEP, "[", "]")),
        2,
        r"fluid\.viscosity",
        fails_on_main="RecursionError on a --set value nested 3,000 deep (read as TOML)",
    ),
]


# ---------------------------------------------------------------------------------------------
# Names

EMOJI = "drop \U0001f4a7"  # outside the Basic Multilingual Plane


def baked_with(*items: str):
    """A setup that bakes frame 1 of the scene into tmp/new with --set ITEMS first."""
    argv = [*BAKE, "--frames", "1:1"]
    for item in items:
        argv += ["--set", item]
    return run_first(*argv)


def scene_name_is(name: str):
    """A check that the cache's own scene.toml is valid TOML and carries the name as given."""

    def check(case, result) -> None:
        doc = tomllib.loads((case.tmp / "new" / "scene.toml").read_text())
        assert doc["scene"]["name"] == name, doc["scene"]["name"]

    return check


RESUME_NEW = ("bake", NEW + "/scene.toml", "--resume", "--frames", "1:1", "--progress", "none")

NAMES = [
    Attack(
        "name-emoji-then-resume",
        RESUME_NEW,
        0,
        SILENT,
        setup=baked_with(f'scene.name="{EMOJI}"'),
        outputs=("new",),
        check=scene_name_is(EMOJI),
        fails_on_main="a name outside the BMP makes the cache's scene.toml invalid TOML "
        "(JSON surrogate escapes): the cache cannot be resumed",
    ),
    Attack(
        "name-emoji-boundary-then-resume",
        RESUME_NEW,
        0,
        SILENT,
        setup=baked_with(f'boundary[0].name="{EMOJI}"'),
        outputs=("new",),
        fails_on_main="as the scene name: a boundary name outside the BMP breaks scene.toml",
    ),
    Attack(
        "name-lone-surrogate",
        bake_set('scene.name="a\udcffb"') + ("--frames", "1:1"),
        2,
        key_re("scene.name"),
        fails_on_main="lone surrogates in names are taken (the cache's scene.toml cannot be read)",
    ),
    Attack(
        "name-300-chars",
        bake_set('scene.name="' + "n" * 300 + '"') + ("--frames", "1:1"),
        0,
        SILENT,
        outputs=("new",),
    ),
    Attack(
        "name-climbing-path",
        bake_set('scene.name="../../decoy/x"') + ("--frames", "1:1"),
        0,
        SILENT,
        outputs=("new",),
    ),
    Attack(
        "name-control-characters",
        bake_set(r'scene.name="a\nb\tc\u0007"') + ("--frames", "1:1"),
        0,
        SILENT,
        outputs=("new",),
        check=scene_name_is("a\nb\tc\u0007"),
    ),
    Attack(
        "name-nul",
        bake_set(r'scene.name="a\u0000b"') + ("--frames", "1:1"),
        (0, 2),
        r"scene\.name|^$",
        outputs=("new",),
    ),
]


# Boundary names as the manifest records them become USD prim names: each must be made a valid,
# unique prim under /Colliders.
def colliders_named(*names: str):
    def change(doc: dict) -> None:
        first = doc["scene"]["boundary"][0]
        doc["scene"]["boundary"] = [{**first, "name": n} for n in names]

    return edit_manifest(change)


def one_prim_per_boundary(case, result) -> None:
    from pxr import Sdf, Usd

    stage = Usd.Stage.Open(str(case.out / "x.usda"))
    root = stage.GetPrimAtPath("/Colliders")
    kids = [p.GetName() for p in root.GetChildren()] if root else []
    doc = json.loads((case.cache / "manifest.json").read_text())
    assert len(kids) == len(doc["scene"]["boundary"]), kids
    assert all(Sdf.Path.IsValidIdentifier(k) for k in kids), kids


PRIM_NAMES = {
    "slash": ["a/b"],
    "climbing": ["../../x"],
    "empty": [""],
    "digit-first": ["0abc"],
    "space": ["my tank"],
    "emoji": [EMOJI],
    "300-chars": ["t" * 300],
    "markup": ["<b>&\"'</b>"],
    "prim-path": ["/Fluid/Particles"],
    "duplicate": ["tank", "tank"],
    "sanitise-alike": ["a b", "a/b"],
}
NAMES += [
    Attack(
        f"usd-collider-name-{label}",
        ("export", "{cache}", "--usd", "{out}/x.usda", "--progress", "none"),
        0,
        r"wrote .*x\.usda",
        setup=colliders_named(*names),
        outputs=("out",),
        check=one_prim_per_boundary,
    )
    for label, names in PRIM_NAMES.items()
]


# ---------------------------------------------------------------------------------------------
# Flags

MESH = ("mesh", "{cache}", "--progress", "none")
FLAGS = [
    Attack(
        "bake-threads-0",
        BAKE + ("--threads", "0", "--frames", "1:1"),
        2,
        r"--threads: 0: a bake needs at least 1 thread",
        fails_on_main="--threads 0 is clamped without a word",
    ),
    Attack(
        "bake-threads-negative",
        BAKE + ("--threads", "-3", "--frames", "1:1"),
        2,
        r"--threads: -3: a bake needs at least 1 thread",
        fails_on_main="--threads -3 is clamped without a word",
    ),
    Attack(
        "bake-threads-100000",
        BAKE + ("--threads", "100000", "--frames", "1:1"),
        (0, 2),
        r"--threads 100000",
        outputs=("new",),
        fails_on_main="--threads 100000 is clamped without a word",
    ),
    Attack("bake-frames-past-limit", BAKE + ("--frames", "0:99999999"), 2, r"--frames"),
    Attack("bake-frames-reversed", BAKE + ("--frames", "3:1"), 2, r"--frames '3:1'"),
    Attack("bake-frames-gaps", BAKE + ("--frames", "1-3x2"), 2, r"without gaps"),
    Attack("bake-frames-outside", BAKE + ("--frames", "2:9"), 2, r"outside the scene's frames"),
    Attack("bake-set-no-equals", bake_set("fluid.viscosity"), 2, r"expected KEY=VALUE"),
    Attack("bake-set-only-equals", bake_set("="), 2, r"expected KEY=VALUE"),
    Attack("bake-set-no-such-index", bake_set("boundary[9].name=x"), 2, r"boundary\[9\]\.name"),
    Attack("bake-set-unknown", bake_set("fluid.colour=3"), 2, r"fluid\.colour"),
    Attack("mesh-voxel-0", MESH + ("--voxel-size", "0"), 2, r"--voxel-size 0"),
    Attack("mesh-voxel-negative", MESH + ("--voxel-size", "-1"), 2, r"--voxel-size -1"),
    Attack("mesh-voxel-nan", MESH + ("--voxel-size", "nan"), 2, r"--voxel-size nan"),
    Attack("mesh-voxel-inf", MESH + ("--voxel-size", "inf"), 2, r"--voxel-size inf"),
    Attack("mesh-voxel-1e-300", MESH + ("--voxel-size", "1e-300"), 2, r"--voxel-size"),
    Attack("mesh-voxel-1e300", MESH + ("--voxel-size", "1e300"), 2, r"--voxel-size"),
    Attack("mesh-workers-0", MESH + ("--workers", "0"), 2, r"--workers 0"),
    Attack("mesh-smooth-negative", MESH + ("--smooth", "-1"), 2, r"--smooth -1"),
    Attack("mesh-frames-not-baked", MESH + ("--frames", "7:9"), 2, r"no baked frames"),
    Attack("mesh-frames-garbage", MESH + ("--frames", "1:2:3"), 2, r"--frames '1:2:3'"),
    Attack(
        "preview-frame-negative",
        ("preview", "{cache}", "--frame", "-1", "-o", "{out}/p.png"),
        2,
        r"frame",
    ),
    Attack(
        "preview-frame-not-baked",
        ("preview", "{cache}", "--frame", "99", "-o", "{out}/p.png"),
        2,
        r"99",
    ),
    Attack(
        "preview-frame-and-frames",
        ("preview", "{cache}", "--frame", "1", "--frames", "1:2"),
        2,
        r"not both",
    ),
    Attack("preview-size-zero", ("preview", "{cache}", "--size", "0x0"), 2, r"--size '0x0'"),
    Attack("preview-size-3d", ("preview", "{cache}", "--size", "16x16x16"), 2, r"--size"),
    Attack("preview-size-words", ("preview", "{cache}", "--size", "axb"), 2, r"--size 'axb'"),
    Attack("plot-size-tiny", ("plot", "{cache}", "--size", "10x10"), 2, r"--size '10x10'"),
    Attack("free-from-frame-negative", ("free", "{cache}", "--from-frame", "-1"), 2, r"-1"),
    Attack("free-two-modes", ("free", "{cache}", "--all", "--meshes"), 2, r"not allowed with"),
    Attack(
        "free-from-frame-huge",
        ("free", "{cache}", "--from-frame", "1" + "0" * 30),
        0,
        r"baked frames left: 1-3",
    ),
    Attack("export-up-axis-x", ("export", "{cache}", "--up-axis", "X"), 2, r"--up-axis"),
    Attack(
        "export-scheduler-without-per-frame",
        ("export", "{cache}", "--scheduler", "tcp://127.0.0.1:9"),
        2,
        r"--per-frame",
    ),
    Attack(
        "export-frames-not-baked",
        ("export", "{cache}", "--frames", "8:9", "--usd", "{out}/x.usdc"),
        2,
        r"8",
    ),
    Attack("info-not-a-cache", ("info", "{decoy}"), 2, r"{decoy}/manifest\.json: not a capilla"),
    Attack("info-empty-folder", ("info", "{out}"), 2, r"{out}: not a capilla cache"),
    Attack("info-a-file", ("info", "{decoy}/notes.txt"), 2, r"notes\.txt: no such cache folder"),
    Attack("unknown-command", ("melt", "{cache}"), 2, r"invalid choice"),
]

WEDGE = ("farm", "wedge", "{scene}", "--out", "{out}/w", "--progress", "none")
# Values the scene model refuses settle without a cluster: a cheap way to see names and records.
INVALID = ("--vary", "fluid.viscosity=-1")


def wedge_records(case) -> list[dict]:
    return json.loads((case.out / "w" / "wedge.json").read_text())["combinations"]


def unique_names_and_messages(case, result) -> None:
    recs = wedge_records(case)
    names = [r["name"] for r in recs]
    assert len(set(names)) == len(names), f"combinations share a name: {names}"
    assert all(r.get("error") for r in recs if r["status"] == "failed"), recs


def vector_values_kept(case, result) -> None:
    recs = wedge_records(case)
    got = sorted(r["values"]["scene.gravity"].replace(" ", "") for r in recs)
    assert got == ["[0,0,-1]", "[0,0,-9.81]"], got


WEDGES = [
    Attack("wedge-workers-0", WEDGE + ("--vary", "fluid.viscosity=1", "--workers", "0"), 2, "0"),
    Attack(
        "wedge-threads-0",
        WEDGE + ("--vary", "fluid.viscosity=1", "--threads-per-bake", "0"),
        2,
        r"--threads-per-bake 0",
    ),
    Attack("wedge-vary-no-values", WEDGE + ("--vary", "fluid.viscosity="), 2, r"--vary"),
    Attack("wedge-vary-no-key", WEDGE + ("--vary", "=1,2"), 2, r"--vary"),
    Attack("wedge-vary-twice", WEDGE + ("--vary", "a.b=1", "--vary", "a.b=2"), 2, r"twice"),
    Attack("wedge-value-twice", WEDGE + ("--vary", "fluid.viscosity=1,1"), 2, r"twice"),
    Attack(
        "wedge-bad-scene",
        ("farm", "wedge", "{decoy}/notes.txt", "--vary", "a.b=1", "--out", "{out}/w"),
        2,
        r"notes\.txt: ",
    ),
    Attack(
        "wedge-names-that-sanitise-alike",
        WEDGE + ("--vary", "scene.name=a b,a/b", *INVALID),
        3,
        r"fluid\.viscosity",
        outputs=("out",),
        check=unique_names_and_messages,
        fails_on_main="values that sanitise to one name share a name (and a cache)",
    ),
    Attack(
        "wedge-vector-values",
        WEDGE + ("--vary", "scene.gravity=[0,0,-9.81],[0,0,-1]", *INVALID),
        3,
        r"fluid\.viscosity",
        outputs=("out",),
        check=vector_values_kept,
        fails_on_main="--vary with vector values says 'a value is given twice'",
    ),
    Attack(
        "wedge-out-is-a-file",
        ("farm", "wedge", "{scene}", "--vary", "fluid.viscosity=1", "--out", "{decoy}/notes.txt"),
        2,
        r"notes\.txt",
        fails_on_main="farm wedge --out FILE is an OSError traceback",
    ),
]

TABLE = NAN_INF + NUMBERS + FILES + NAMES + FLAGS + WEDGES


@pytest.mark.parametrize("attack", params(TABLE))
def test_input(attack, tmp_path, baked, capsys):  # noqa: F811 - the fixture
    run_attack(attack, tmp_path, baked, capsys)


def test_every_scalar_is_declared():
    """The keys above are the scene model's (a renamed key would make its cases pass vacuously
    on 'no such scene key')."""
    from baker import scene_io

    for key in SCALARS + VECTORS:
        doc = tomllib.loads(SCENE)
        scene_io.apply_override(doc, f"{key}=1", "s.toml")  # raises on an undeclared key
