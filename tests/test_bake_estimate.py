"""`capilla bake`'s first line: the fluid and boundary particle counts and the memory estimate
(baker/memory.py), as a line or as the first `--progress json` event, and `--estimate`, which
prints only that. The counts are checked against what the bake then makes."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
from conftest import run_capilla as capilla

from baker import cache as cache_io

# A cube of fluid (a closed mesh, 0.2 m) and a box of fluid above a board, neither touching it,
# so no wall removes a particle and the sources' lattice is what the bake makes.
CUBE_OBJ = """v -0.1 -0.1 0.3
v 0.1 -0.1 0.3
v 0.1 0.1 0.3
v -0.1 0.1 0.3
v -0.1 -0.1 0.5
v 0.1 -0.1 0.5
v 0.1 0.1 0.5
v -0.1 0.1 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""
SCENE = """
[scene]
name = "estimate"
fps = 24
frames = [1, 2]
domain = { min = [-0.5, -0.5, 0.0], max = [0.5, 0.5, 1.0] }

[fluid]
particle_radius = 0.02

[[fluid.source]]
shape = "mesh"
path = "cube.obj"

[[fluid.source]]
shape = "box"
min = [0.15, 0.15, 0.3]
max = [0.31, 0.31, 0.46]

[[boundary]]
name = "board"
shape = "box"
min = [-0.4, -0.4, 0.05]
max = [0.4, 0.4, 0.1]
"""


def _scene(tmp_path: Path) -> Path:
    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def test_the_bake_prints_its_estimate_first_and_makes_that_many(tmp_path):
    scene = _scene(tmp_path)
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--cache", str(cache), "--progress", "json")
    assert res.returncode == 0, res.stderr
    events = [json.loads(line) for line in res.stdout.splitlines()]
    est = events[0]
    assert est["event"] == "estimate" and est["emitted_particles"] == 0
    fluid = len(cache_io.read_frame(cache, 1)["position"])
    with np.load(cache / "boundary.npz") as b:
        walls = len(b["position"])
    # The mesh cube node for node (4^3: the lattice's lower layer lies on its faces) and the box
    # (4^3); boundaries from their area, with baker/memory.py's SAMPLING_OVERHEAD of 1.3 to spare.
    assert est["fluid_particles"] == fluid == 2 * 4**3
    assert walls <= est["boundary_particles"] <= 1.3 * walls + 1
    assert est["bytes"] > 0 and est["message"].startswith(
        f"capilla: estimate: {fluid} fluid particles at the start, "
        f"{est['boundary_particles']:,} boundary particles, about "
    )

    again = capilla("bake", str(scene), "--cache", str(tmp_path / "c2"), "--progress", "none")
    assert again.returncode == 0, again.stderr
    assert again.stdout.splitlines()[0] == est["message"]


def test_estimate_only_prints_the_line_and_writes_nothing(tmp_path):
    scene = _scene(tmp_path)
    cache = tmp_path / "cache"
    res = capilla("bake", str(scene), "--cache", str(cache), "--estimate")
    assert res.returncode == 0, res.stderr
    (line,) = res.stdout.splitlines()
    assert line.startswith("capilla: estimate: 128 fluid particles at the start, ")
    assert line.endswith(" MiB of memory")
    assert not cache.exists()
    (tmp_path / "cube.obj").unlink()
    missing = capilla("bake", str(scene), "--estimate")
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert str(scene) in missing.stderr and "fluid.source[0].path" in missing.stderr


def test_the_line_names_what_the_emitters_add_and_what_no_machine_holds(tmp_path):
    from baker import memory, scene_io

    doc = scene_io.read_document(_scene(tmp_path))
    doc["fluid"]["emitter"] = [
        {"shape": "disk", "center": [0, 0, 0.8], "normal": [0, 0, -1.0], "radius": 0.05}
        | {"speed": 1.0}
    ]
    est = memory.estimate(scene_io.validate(doc), tmp_path)
    assert est.emitted_particles > 0
    start = int(est.fluid_particles - est.emitted_particles)
    assert est.line().startswith(
        f"capilla: estimate: {start} fluid particles at the start and "
        f"{int(est.emitted_particles):,} from the emitters, "
    )
    assert est.fields()["emitted_particles"] == int(est.emitted_particles)
    doc["fluid"]["particle_radius"] = 1e-300
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no NumPy overflow warning on a user's stderr
        huge = memory.estimate(scene_io.validate(doc), tmp_path)
    assert huge.line().endswith(", more memory than any machine has")
    assert huge.fields()["fluid_particles"] is None and huge.fields()["bytes"] is None
