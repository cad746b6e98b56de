"""Farm scale on Dask (docs/farm.md), with a real LocalCluster of 2 worker processes: wedges bitwise
equal to serial bakes, a bad combination reported while the others finish, a killed worker's
bake resumed from its checkpoint, a finished wedge re-run doing nothing, per-frame export on
the workers equal to a local one, and an unreachable scheduler refused within seconds."""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import dask.distributed as distributed  # a dependency: missing, it fails rather than skips
import numpy as np
import pytest
from conftest import run_capilla

from baker.cache import Cache
from plugin.cli import main
from plugin.farm import wedge as farm

SCENE = """
[scene]
name = "wedge_drop"
fps = 24
frames = [1, {last}]
domain = {{ min = [-0.3, -0.3, -0.05], max = [0.3, 0.3, 0.4] }}

[fluid]
particle_radius = 0.012

[[fluid.source]]
shape = "sphere"
center = [0.0, 0.0, 0.1]
radius = 0.08
velocity = [0.0, 0.0, -1.0]

[[boundary]]
name = "board"
shape = "box"
min = [-0.25, -0.25, -0.04]
max = [0.25, 0.25, 0.0]
"""
VARY = ["fluid.viscosity=0.01,0.02", "fluid.surface_tension.cohesion=0.5,1"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        yield c


def write_scene(folder: Path, last: int = 4) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scene.toml"
    path.write_text(SCENE.format(last=last))
    return path


def serial_bake(scene: Path, cache: Path, values: dict) -> Path:
    sets = [a for k, v in values.items() for a in ("--set", f"{k}={v}")]
    res = run_capilla(
        "bake", str(scene), "--cache", str(cache), "--threads", "1", "--progress", "none", *sets
    )
    assert res.returncode == 0, res.stderr
    return cache


def assert_same_particles(a: Path, b: Path) -> None:
    fa, fb = Cache(a).frames(), Cache(b).frames()
    assert fa == fb and fa
    for f in fa:
        x, y = Cache(a).read_frame(f), Cache(b).read_frame(f)
        for k in ("position", "velocity", "id"):
            assert x[k].tobytes() == y[k].tobytes(), (a, f, k)
        assert Cache(a).particles(f).read_bytes() == Cache(b).particles(f).read_bytes()


@pytest.fixture(scope="module")
def wedged(cluster, tmp_path_factory):
    """A 2 x 2 wedge, meshed and exported, and serial bakes of the same four scenes."""
    root = tmp_path_factory.mktemp("wedge")
    scene = write_scene(root)
    res = run_capilla(
        "farm", "wedge", str(scene), "--vary", VARY[0], "--vary", VARY[1],
        "--scheduler", cluster.scheduler_address, "--threads-per-bake", "1",
        "--mesh", "--export", "--progress", "json",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    combos = farm.combinations(farm.parse_vary(VARY))
    with ThreadPoolExecutor(2) as ex:
        serial = list(
            ex.map(lambda c: serial_bake(scene, root / "serial" / c["name"], c["values"]), combos)
        )
    return root, res, combos, serial


@pytest.mark.slow
def test_wedge_equals_serial_bakes_and_reports(wedged):
    root, res, combos, serial = wedged
    out = root / "wedge"
    names = sorted(c["name"] for c in combos)
    assert names == sorted(
        [
            "viscosity-0.01_cohesion-0.5",
            "viscosity-0.01_cohesion-1",
            "viscosity-0.02_cohesion-0.5",
            "viscosity-0.02_cohesion-1",
        ]
    )
    for c, ref in zip(combos, serial, strict=True):
        assert_same_particles(out / c["name"], ref)
    doc = json.loads((out / "wedge.json").read_text())
    assert doc["vary"] == {
        "fluid.viscosity": ["0.01", "0.02"],
        "fluid.surface_tension.cohesion": ["0.5", "1"],
    }
    recs = {r["name"]: r for r in doc["combinations"]}
    assert sorted(recs) == names
    for name, r in recs.items():
        assert r["status"] == "done" and r["exit"] == 0 and r["error"] == ""
        assert r["frames_baked"] == 4 and r["steps"] > 0 and r["particles"] > 100
        m = Cache(out / name).manifest()
        assert m.complete and set(m.meshed()) == {"0001", "0002", "0003", "0004"}
        assert m.export is not None and (out / name / "fluid.usdc").is_file()
        assert r["steps"] == sum(s["steps"] for s in m.frame_stats.values())
        assert (out / r["preview"]).stat().st_size > 1000
    # The viscosity reached the bakes: the two viscosities give different particles.
    a = Cache(out / "viscosity-0.01_cohesion-1").read_frame(4)["position"]
    b = Cache(out / "viscosity-0.02_cohesion-1").read_frame(4)["position"]
    assert not np.array_equal(a, b)
    page = (out / "index.html").read_text()
    for name in names:
        assert f'src="previews/{name}.png"' in page
    events = [json.loads(x) for x in res.stdout.splitlines()]
    assert [e["event"] for e in events] == ["combination"] * 4 + ["done"]
    assert sorted(e["name"] for e in events[:4]) == names
    assert [e["of"] for e in events[:4]] == [4] * 4


@pytest.mark.slow
def test_rerun_of_a_finished_wedge_does_nothing(wedged):
    root, _, combos, _ = wedged
    out = root / "wedge"
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    t = time.monotonic()
    # No scheduler is contacted when nothing is left to do (this address has none).
    doc = farm.wedge(
        root / "scene.toml",
        VARY,
        scheduler="tcp://127.0.0.1:9",
        work=farm.Work(mesh=True, export=True),
    )
    assert time.monotonic() - t < 20
    assert all(r["status"] == "done" and r["skipped"] for r in doc["combinations"])
    after = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    changed = {p.name for p in after if before.get(p) != after[p]}
    assert changed == {"wedge.json", "index.html"}


@pytest.mark.slow
def test_bad_combination_is_reported_while_the_others_finish(cluster, tmp_path):
    scene = write_scene(tmp_path, last=2)
    doc = farm.wedge(scene, ["fluid.viscosity=0.01,-1"], scheduler=cluster.scheduler_address)
    recs = {r["name"]: r for r in doc["combinations"]}
    assert recs["viscosity-0.01"]["status"] == "done"
    ref = serial_bake(scene, tmp_path / "serial", {"fluid.viscosity": "0.01"})
    assert_same_particles(tmp_path / "wedge" / "viscosity-0.01", ref)
    bad = recs["viscosity--1"]
    assert bad["status"] == "failed" and bad["exit"] == 2
    assert "fluid.viscosity" in bad["error"]
    saved = json.loads((tmp_path / "wedge" / "wedge.json").read_text())
    assert {r["name"]: r["status"] for r in saved["combinations"]} == {
        "viscosity-0.01": "done",
        "viscosity--1": "failed",
    }
    assert "fluid.viscosity" in (tmp_path / "wedge" / "index.html").read_text()
    res = run_capilla(
        "farm", "wedge", str(scene), "--vary", "fluid.viscosity=0.01,-1",
        "--scheduler", cluster.scheduler_address, "--progress", "none",
    )  # fmt: skip
    assert res.returncode == 3 and "viscosity--1 failed" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def _parent(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


@pytest.mark.slow
def test_killed_worker_resumes_from_checkpoint(cluster, tmp_path):
    """SIGKILL the worker process that runs a bake (its bake frozen mid-way first, so the kill
    lands inside it): Dask runs the task again and the bake resumes from its checkpoint; every
    cache ends complete and bitwise equal to a serial bake."""
    scene = write_scene(tmp_path, last=16)
    vary = ["fluid.viscosity=0.01,0.02"]
    result: dict = {}
    run = threading.Thread(
        target=lambda: result.update(
            doc=farm.wedge(scene, vary, scheduler=cluster.scheduler_address)
        )
    )
    run.start()
    victim = tmp_path / "wedge" / "viscosity-0.01"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        pid = Cache(victim).baking_pid()
        if pid is not None and len(Cache(victim).frames()) >= 3:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the bake never got to frame 3")
    os.kill(pid, signal.SIGSTOP)
    assert not Cache(victim).manifest().complete
    frozen_at = len(Cache(victim).frames())
    os.kill(_parent(pid), signal.SIGKILL)  # the worker; its bake dies with it
    run.join(timeout=240)
    assert not run.is_alive()
    recs = {r["name"]: r for r in result["doc"]["combinations"]}
    assert all(r["status"] == "done" for r in recs.values()), recs
    resumed = recs["viscosity-0.01"]["resumed_from_frame"]
    assert resumed is not None and 2 <= resumed <= frozen_at + 1
    log = (tmp_path / "wedge" / "logs" / "viscosity-0.01.log").read_text()
    assert log.count("attempt on") == 2
    assert f"resuming the bake from its checkpoint at frame {resumed}" in log
    for name, value in (("viscosity-0.01", "0.01"), ("viscosity-0.02", "0.02")):
        ref = serial_bake(scene, tmp_path / "serial" / name, {"fluid.viscosity": value})
        assert_same_particles(tmp_path / "wedge" / name, ref)


@pytest.mark.slow
def test_distributed_per_frame_export_equals_local(cluster, tmp_path):
    try:
        from tests.test_cache_synthetic import build_cache
    except ImportError:
        from test_cache_synthetic import build_cache

    a = build_cache(tmp_path / "a", n_frames=4, meshed=(1, 2, 3))
    b = tmp_path / "b"
    shutil.copytree(a, b)
    assert main(["export", str(a), "--per-frame", "--progress", "none"]) == 0
    res = run_capilla(
        "export", str(b), "--per-frame", "--scheduler", cluster.scheduler_address,
        "--progress", "json",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    events = [json.loads(x) for x in res.stdout.splitlines()]
    assert sorted(e["frame"] for e in events if e["event"] == "frame") == [1, 2, 3, 4]
    files = sorted(p.relative_to(a) for p in a.rglob("*usd*") if p.is_file())
    assert len(files) >= 4 + 3  # the clip layers, the top, topology and manifest layers
    from pxr import Sdf

    for rel in files:
        if (a / rel).read_bytes() != (b / rel).read_bytes():
            # USD's crate writer may order its tables differently in processes with another
            # history (here: the test process against a fresh one); the layers must still say
            # the same thing, to the last value.
            text = [Sdf.Layer.OpenAsAnonymous(str(x / rel)).ExportToString() for x in (a, b)]
            assert text[0] == text[1], rel


@pytest.mark.slow
def test_unreachable_scheduler_exits_2_within_seconds(tmp_path):
    try:
        from tests.test_cache_synthetic import build_cache
    except ImportError:
        from test_cache_synthetic import build_cache

    scene = write_scene(tmp_path)
    cache = build_cache(tmp_path / "cache", n_frames=2, meshed=())
    for args in (
        ["farm", "wedge", str(scene), "--vary", "fluid.viscosity=0.01,0.02"],
        ["mesh", str(cache)],
        ["export", str(cache), "--per-frame"],
    ):
        t = time.monotonic()
        res = run_capilla(*args, "--scheduler", "tcp://127.0.0.1:9", "--progress", "none")
        assert time.monotonic() - t < 30
        assert res.returncode == 2, res.stderr
        assert "no Dask scheduler reachable" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize(
    "vary, text",
    [
        (["fluid.viscosity"], "expected KEY=V1,V2"),
        (["fluid.viscosity=0.1,,0.2"], "expected KEY=V1,V2"),
        (["fluid.viscosity=1", "fluid.viscosity=2"], "given twice"),
        (["fluid.viscosity=1,1"], "given twice"),
    ],
)
def test_bad_vary_exits_2(tmp_path, capsys, vary, text):
    scene = write_scene(tmp_path)
    args = ["farm", "wedge", str(scene)] + [a for v in vary for a in ("--vary", v)]
    assert main([*args, "--progress", "none"]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "wedge").exists()


def test_names_of_combinations():
    combos = farm.combinations(
        farm.parse_vary(["fluid.viscosity=0.01,2e-3", "boundary[0].adhesion=0.5", "a.x=1", "b.x=2"])
    )
    assert [c["name"] for c in combos] == [
        "viscosity-0.01_adhesion-0.5_a.x-1_b.x-2",
        "viscosity-2e-3_adhesion-0.5_a.x-1_b.x-2",
    ]
    assert combos[1]["values"]["fluid.viscosity"] == "2e-3"


def test_wedge_children_run_this_copy_of_the_code():
    """A wedge's child process gets this checkout on its path (not whatever is installed)."""
    from plugin.farm.wedge import _code_root

    assert (_code_root() / "plugin" / "farm" / "wedge.py").samefile(farm.__file__)
