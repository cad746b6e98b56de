"""What set each step's dt (stats.jsonl's dt_limit, baker/timestep.py's LIMITS), and how `capilla
info` and `capilla plot` show it (docs/cache-commands.md).

Two real bakes of a few seconds each: a water drop (sigma = 0.072 N/m, r = 0.35 mm) whose
capillary bound sets dt (docs/method.md: 0.42 ms there against the CFL bound's 3.1 ms), and a
small dam break without surface tension whose falling column soon makes the CFL bound the least.
"""

from __future__ import annotations

import json
import math
import re

import pytest
from physics_util import drop_scene

from baker import timestep
from baker.scene import TimeStep
from plugin.cli import main

DAM = """
[scene]
name = "small dam break"
fps = 24
frames = [1, 8]
domain = { min = [-0.1, -0.1, -0.1], max = [0.6, 0.1, 0.5] }

[fluid]
particle_radius = 0.005
surface_tension = { cohesion = 0.0, curvature = 0.0 }

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.06, 0.04, 0.3]

[[boundary]]
name = "tank"
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.5, 0.04, 0.4]
inside = true
"""


def _time_step(**changes):
    return TimeStep().model_copy(update=changes)


def test_choose_names_the_least_bound_and_a_step_cut_for_a_frame():
    ts = _time_step()  # cfl 0.2, force 0.25, dt_max 5 ms
    h, far = 0.02, 1.0  # a frame a second away: no landing to shorten the step
    assert timestep.choose(ts, h, 2.0, 1.0, far).limit == "cfl"  # 2 ms against 35 ms
    assert timestep.choose(ts, h, 0.1, 1e4, far).limit == "force"  # 0.35 ms against 40 ms
    assert timestep.choose(ts, h, 0.1, 1.0, far, omega_capillary=1e4).limit == "capillary"
    assert timestep.choose(ts, h, 0.1, 1.0, far, omega_viscous=1e5).limit == "viscous"
    assert timestep.choose(ts, h, 0.0, 0.0, far).limit == "dt_max"  # at rest
    assert timestep.choose(_time_step(mode="fixed", dt=1e-3), h, 9.0, 9.0, far).limit == "fixed"
    # 1.2 ms left to the frame at a 2 ms CFL bound: one step of 1.2 ms, still over half the
    # bound, is named after it; 0.5 ms left is a step cut short by the frame.
    assert timestep.choose(ts, h, 2.0, 1.0, 1.2e-3).limit == "cfl"
    assert timestep.choose(ts, h, 2.0, 1.0, 0.5e-3).limit == "frame"
    # Whole steps filling the frame evenly (3 of 1.67 ms for 5 ms at a 2 ms bound): the bound.
    size = timestep.choose(ts, h, 2.0, 1.0, 5e-3)
    assert size.dt == pytest.approx(5e-3 / 3) and size.limit == "cfl"
    assert set(timestep.LIMITS) >= {"cfl", "force", "capillary", "viscous", "dt_max", "frame"}


def _bake(tmp_path, name: str, scene: str, suffix: str) -> str:
    path = tmp_path / f"{name}.{suffix}"
    path.write_text(scene)
    cache = tmp_path / name
    args = ["bake", str(path), "--cache", str(cache), "--threads", "1", "--progress", "none"]
    assert main(args) == 0
    return str(cache)


def _info(cache: str, capsys) -> tuple[dict, str]:
    capsys.readouterr()
    assert main(["info", cache, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert main(["info", cache]) == 0
    return d, capsys.readouterr().out


def _svg_curves(path) -> dict[str, int]:
    """gid -> vertex count of the first path in that group of the SVG plot writes."""
    text = path.read_text()
    curves = {}
    for m in re.finditer(r'<g id="(dt|bound-[a-z_]+)">\s*<path d="([^"]*)"', text):
        curves[m.group(1)] = len(re.findall(r"[ML] ", m.group(2)))
    return curves


def test_water_drop_is_set_by_the_capillary_bound(tmp_path, capsys, one_thread):
    doc = drop_scene(0.00035, sigma=0.072)
    doc["scene"].update({"name": "water drop", "fps": 24, "frames": [1, 2]})
    cache = _bake(tmp_path, "drop", json.dumps(doc), "json")
    d, text = _info(cache, capsys)
    limits = d["dt_limit"]
    assert limits["main"] == "capillary" and limits["steps"] == d["steps"] > 50
    # Measured 99 % (one force-bound step in the first jolt of the lattice-filled ball).
    assert limits["share"] > 0.9
    assert re.search(r"time step  set by the capillary bound in \d+ % of \d+ steps", text)

    out = tmp_path / "drop.svg"
    assert main(["plot", cache, "-o", str(out), "--size", "800x500"]) == 0
    curves = _svg_curves(out)
    # Each bound beside dt; the CFL bound is finite from the first step on (gravity moves it).
    for gid in ("dt", "bound-cfl_bound", "bound-force_bound", "bound-capillary_bound"):
        assert curves.get(gid, 0) >= 2, (gid, curves)
    text = out.read_text()
    assert "<!-- capillary bound -->" in text  # the legend's entry
    assert re.search(r"<!-- .*dt set by the capillary bound in \d+ % of steps", text)


def test_dam_break_is_set_by_the_cfl_bound_and_old_stats_still_read(tmp_path, capsys, one_thread):
    cache = _bake(tmp_path, "dam", DAM, "toml")
    d, text = _info(cache, capsys)
    limits = d["dt_limit"]
    # Measured 93 %: dt_max holds the first steps, while the column is still slow.
    assert limits["main"] == "cfl" and limits["share"] > 0.7
    assert set(limits["counts"]) <= set(timestep.LIMITS)
    assert sum(limits["counts"].values()) == limits["steps"] == d["steps"]
    assert "set by the CFL bound in" in text

    # stats.jsonl of a bake from before dt_limit: info says so, plot still draws the bounds.
    stats = tmp_path / "dam" / "stats.jsonl"
    lines = [json.loads(x) for x in stats.read_text().splitlines()]
    stats.write_text(
        "".join(json.dumps({k: v for k, v in x.items() if k != "dt_limit"}) + "\n" for x in lines)
    )
    d, text = _info(cache, capsys)
    assert d["dt_limit"] is None and "not recorded" in text and d["problems"] == []
    out = tmp_path / "dam.svg"
    assert main(["plot", cache, "-o", str(out), "--size", "800x500"]) == 0
    curves = _svg_curves(out)
    assert curves.get("bound-cfl_bound", 0) >= 2 and "bound-capillary_bound" not in curves
    assert "dt set by" not in out.read_text()
    assert all(math.isfinite(x["dt"]) for x in lines)
