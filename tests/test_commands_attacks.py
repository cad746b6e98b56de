"""The cache commands under attack: each case is a command a hostile user (or a crashing machine)
ran, on the same command line, and what must hold: exit 0/2/3 with a message naming the path,
never a traceback, and nothing outside the cache written or deleted (a decoy folder beside each
cache is compared file by file before and after).

- The README's `make demo` runs twice (its own preview inside the cache is the cache's).
- `free` never follows a folder of the cache that is a link (mesh/ -> decoy), in any mode.
- `free` is refused while `capilla export` (or mesh, or a bake) holds the cache's lock, and an
  export waits for no one: it is refused before it writes a byte.
- Wedge values that make one folder name get their own caches; vectors are values.
- OSError on the way (a read-only cache, a name over 255 bytes, a folder or file in the way)
  is exit 2 naming the path.
- `info` on the longest frame range prints its missing frames as spans; `plot -o x.txt` and
  `preview -o ""` are refused.
- Temporaries a killed export left are removed by the next export and by free; a live
  writer's are not.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT
from conftest import run_capilla as capilla

from baker.cache import Cache, read_manifest, write_manifest
from baker.limits import MAX_FRAME
from plugin.cli import main
from plugin.export.usd import export_usd
from plugin.farm import wedge as farm

try:
    from tests.test_cache_synthetic import build_cache
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from test_cache_synthetic import build_cache

NAME_MAX = 255  # bytes of one file name on Linux file systems (NAME_MAX in limits.h)


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under `folder` (links as links): relative path -> content hash or link
    target, to compare a decoy before and after an attack."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink():
            out[rel] = "link:" + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "folder"
    return out


def make_decoy(folder: Path) -> Path:
    """A folder of the user's holding files named like a cache's frames."""
    folder.mkdir(parents=True)
    for f in (1, 2, 3):
        (folder / f"fluid_{f:04d}.ply").write_bytes(b"mine " * 50)
        (folder / f"fluid_{f:04d}.npz").write_bytes(b"mine " * 50)
        (folder / f"fluid_{f:04d}.vdb").write_bytes(b"mine " * 50)
    (folder / "notes.txt").write_text("mine")
    return folder


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def dead_pid() -> int:
    """The pid of a process that has ended (a killed writer's)."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


# ---------------------------------------------------------------------------------------------
# make demo, twice


def demo_lines(scene: Path, cache: Path, frame: int) -> list[str]:
    """The capilla command lines of the Makefile's demo target, for a scene copy, as `make -n`
    expands them."""
    res = subprocess.run(
        ["make", "-n", "-s", "demo", f"DEMO_SCENE={scene}", f"DEMO_CACHE={cache}"]
        + [f"DEMO_FRAME={frame}", f"DEMO_PICTURE={cache}/preview_{frame:04d}.png", "PY=python"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return [line for line in res.stdout.splitlines() if "plugin.cli" in line]


def run_demo_line(line: str, capsys) -> None:
    guard = re.fullmatch(r"if \[ -d (\S+) \]; then (.*); fi", line)
    if guard:
        if not Path(guard[1]).is_dir():
            return
        line = guard[2]
    argv = shlex.split(line)
    argv = argv[argv.index("plugin.cli") + 1 :]
    status, out, err = run_main(capsys, *argv)
    assert status == 0, f"{line}: exit {status}\n{out}\n{err}"


@pytest.mark.slow
def test_make_demo_runs_twice(tmp_path, capsys, one_thread):
    """The demo's own lines on the demo scene cut to two frames: the second run frees what the
    first wrote (its preview inside the cache included) and bakes again."""
    demo = tmp_path / "drop_on_board"
    demo.mkdir()
    shutil.copy(ROOT / "examples/drop_on_board/board.obj", demo)
    text = (ROOT / "examples/drop_on_board/scene.toml").read_text()
    scene = demo / "scene.toml"
    scene.write_text(text.replace("frames = [1, 72]", "frames = [1, 2]"))
    cache = demo / "cache"
    lines = demo_lines(scene, cache, 2)
    assert [shlex.split(x.split("plugin.cli")[1])[0] for x in lines] == [
        "free",
        "bake",
        "mesh",
        "info",
        "preview",
    ]
    for attempt in (1, 2):
        for line in lines:
            run_demo_line(line, capsys)
        assert (cache / "preview_0002.png").is_file(), attempt
    assert read_manifest(cache)["pictures"] == ["preview_0002.png"]
    assert sorted(p.name for p in demo.iterdir()) == ["board.obj", "cache", "scene.toml"]


def test_free_all_removes_a_preview_written_into_the_cache(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    decoy = snapshot(make_decoy(tmp_path / "decoy"))
    small = ("--size", "160x90")  # what is drawn does not matter here
    for argv in (
        ("preview", str(cache), "--frame", "2", "-o", str(cache / "preview_0002.png")),
        ("preview", str(cache), "--frame", "1", "-o", str(cache / "shots" / "one.png")),
        ("plot", str(cache), "-o", str(cache / "stats.svg")),
    ):
        assert run_main(capsys, *argv, *small)[0] == 0
    assert read_manifest(cache)["pictures"] == ["preview_0002.png", "shots/one.png", "stats.svg"]
    status, out, _ = run_main(capsys, "free", str(cache), "--all")
    assert status == 0 and not cache.exists(), out
    assert snapshot(tmp_path / "decoy") == decoy


def test_free_keeps_a_recorded_picture_behind_a_link(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    decoy_dir = make_decoy(tmp_path / "decoy")
    before = snapshot(decoy_dir)
    doc = read_manifest(cache)
    doc["pictures"] = ["shots/notes.txt", "../decoy/notes.txt", "/etc/hostname"]
    write_manifest(cache, doc)
    (cache / "shots").symlink_to(decoy_dir)
    status, out, _ = run_main(capsys, "free", str(cache), "--all")
    assert status == 0 and "left alone" in out and "a link on the way" in out
    assert snapshot(decoy_dir) == before and (cache / "shots").is_symlink()


# ---------------------------------------------------------------------------------------------
# free and links


@pytest.mark.parametrize("folder", ["mesh", "particles", "surface"])
@pytest.mark.parametrize("flag", [["--from-frame", "1"], ["--all"], ["--meshes"], []])
def test_free_never_follows_a_linked_folder(tmp_path, capsys, folder, flag):
    """`rm -rf c/mesh; ln -s DECOY c/mesh; capilla free c --from-frame 1` deleted
    DECOY/fluid_0001.ply; --all and --meshes held."""
    cache = build_cache(tmp_path / "c", n_frames=3)
    decoy_dir = make_decoy(tmp_path / "decoy")
    before = snapshot(decoy_dir)
    shutil.rmtree(cache / folder)
    (cache / folder).symlink_to(decoy_dir)
    if not flag:
        status, _, err = run_main(capsys, "free", str(cache))
        assert status == 2 and "removed nothing" in err
    else:
        status, out, err = run_main(capsys, "free", str(cache), *flag)
        assert status == 0, err
        assert f"left alone: {folder}/ (a link" in out
    assert snapshot(decoy_dir) == before
    assert (cache / folder).is_symlink()


def test_free_from_frame_leaves_linked_stats_and_checkpoint_alone(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=3)
    decoy_dir = make_decoy(tmp_path / "decoy")
    (decoy_dir / "state.npz").write_bytes((cache / "checkpoint" / "state.npz").read_bytes())
    shutil.copy(cache / "stats.jsonl", decoy_dir / "stats.jsonl")
    before = snapshot(decoy_dir)
    shutil.rmtree(cache / "checkpoint")
    (cache / "checkpoint").symlink_to(decoy_dir)
    (cache / "stats.jsonl").unlink()
    (cache / "stats.jsonl").symlink_to(decoy_dir / "stats.jsonl")
    status, out, err = run_main(capsys, "free", str(cache), "--from-frame", "2")
    assert status == 0, err
    assert "left alone: checkpoint/" in out and "left alone: stats.jsonl" in out
    assert snapshot(decoy_dir) == before
    assert Cache(cache).frames() == [1]


# ---------------------------------------------------------------------------------------------
# free against a writer


def test_free_is_refused_while_export_runs(tmp_path, capsys):
    """`capilla export` in another process holds the writers' lock from before its first write:
    `free --all` meanwhile is exit 2 naming it, and removes nothing."""
    cache = build_cache(tmp_path / "c", n_frames=30)  # an export of about a second
    before = snapshot(cache)
    export = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "export", str(cache), "--progress", "none"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        while export.poll() is None and export.pid not in dict(Cache(cache).writers()):
            time.sleep(0.005)
        assert export.poll() is None, "the export ended without ever holding the lock"
        status, _, err = run_main(capsys, "free", str(cache), "--all")
    finally:
        out, export_err = export.communicate(timeout=120)
    assert export.returncode == 0, export_err
    assert status == 2, err
    assert f"the cache is being exported by process {export.pid}" in err
    assert set(before) <= set(snapshot(cache))  # free removed nothing
    assert not Cache(cache).writers()  # the export let it go


@pytest.fixture
def lock_holder(tmp_path):
    """A live process (a stand-in for `capilla bake`) whose pid is in CACHE/lock."""
    proc = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)", "bake"],
        stdout=subprocess.DEVNULL,
    )
    yield proc
    proc.kill()
    proc.wait()


def test_export_goes_on_beside_a_bake_and_free_waits_for_it(tmp_path, capsys, lock_holder):
    """Writers share the cache (an artist loads frames while the bake goes on: mesh and export
    beside the bake); free is refused while the bake holds its lock, naming it."""
    cache = build_cache(tmp_path / "c", n_frames=2)
    (cache / "lock").write_text(str(lock_holder.pid))
    elsewhere = tmp_path / "out" / "shot.usdc"
    status, _, err = run_main(capsys, "export", str(cache), "--usd", str(elsewhere))
    assert status == 0 and elsewhere.is_file(), err
    before = snapshot(cache)
    status, _, err = run_main(capsys, "free", str(cache), "--all")
    assert status == 2 and f"being baked by process {lock_holder.pid}" in err
    assert snapshot(cache) == before


def test_free_takes_over_a_dead_holders_lock(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    (cache / "lock").write_text(str(dead_pid()))
    status, out, err = run_main(capsys, "free", str(cache), "--all")
    assert status == 0 and "left by dead process" in err and not cache.exists(), out


def test_free_is_refused_while_mesh_runs(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=6, meshed=())
    mesh = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "mesh", str(cache), "--progress", "none"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        while mesh.poll() is None and mesh.pid not in dict(Cache(cache).writers()):
            time.sleep(0.005)
        assert mesh.poll() is None, "the mesh run ended without ever holding the lock"
        status, _, err = run_main(capsys, "free", str(cache), "--all")
    finally:
        mesh.communicate(timeout=300)
    assert status == 2 and f"being meshed by process {mesh.pid}" in err


# ---------------------------------------------------------------------------------------------
# Wedges


def test_vary_splits_values_outside_brackets():
    vary = farm.parse_vary(["fluid.source[0].velocity=[0,0,-1],[0,0,-2]", "scene.name=a b,a/b"])
    assert vary == [
        ("fluid.source[0].velocity", ["[0,0,-1]", "[0,0,-2]"]),
        ("scene.name", ["a b", "a/b"]),
    ]
    with pytest.raises(farm.UsageError, match=r"\[0,0,-1\] is given twice"):
        farm.parse_vary(["fluid.source[0].velocity=[0,0,-1],[0,0,-1]"])
    with pytest.raises(farm.UsageError, match=r"a vector in brackets"):
        farm.parse_vary(["fluid.viscosity=0.01,"])


def test_wedge_names_are_unique_and_fit_a_file_name():
    combos = farm.combinations([("scene.name", ["a b", "a/b", "A B", "x" * 400, "x" * 401])])
    names = [c["name"] for c in combos]
    assert len({n.casefold() for n in names}) == 5
    assert names[:3] == ["name-a~b", "name-a~b~2", "name-A~B~3"]
    assert [c.get("renamed_from") for c in combos[:3]] == [None, "name-a~b", "name-A~B"]
    # NAME.log and NAME.png sit beside the cache folder NAME.
    assert all(len(f"{n}.log".encode()) <= NAME_MAX for n in names)


def test_a_lost_task_always_has_a_message():
    assert farm._message(RuntimeError()) == "RuntimeError"
    assert (
        farm._message(OSError(5, "Input/output error")) == "OSError: [Errno 5] Input/output error"
    )


WEDGE_SCENE = """
[scene]
name = "w"
fps = 24
frames = [1, 1]
domain = { min = [-0.3, -0.3, -0.05], max = [0.3, 0.3, 0.4] }

[fluid]
particle_radius = 0.03

[[fluid.source]]
shape = "sphere"
center = [0.0, 0.0, 0.1]
radius = 0.09
velocity = [0.0, 0.0, -1.0]
"""


@pytest.mark.slow
def test_wedge_of_colliding_names_and_a_vector_bakes_each_combination(tmp_path, capsys):
    """`--vary 'scene.name=a b,a/b'` made both `name-a~b`: one ran, a re-run said both done; a
    vector value was cut at its commas (two vectors are parse_vary's test above)."""
    scene = tmp_path / "scene.toml"
    scene.write_text(WEDGE_SCENE)
    argv = ["farm", "wedge", str(scene), "--workers", "2", "--progress", "none"]
    argv += ["--vary", "scene.name=a b,a/b", "--vary", "fluid.source[0].velocity=[0,0,-2]"]
    status, out, err = run_main(capsys, *argv)
    assert status == 0, out + err
    assert "makes the folder name name-a~b_velocity-0~0~-2, as other values do" in err
    doc = json.loads((tmp_path / "wedge" / "wedge.json").read_text())
    recs = doc["combinations"]
    assert len({r["cache"] for r in recs}) == 2 and all(r["status"] == "done" for r in recs)
    for r in recs:
        m = read_manifest(tmp_path / "wedge" / r["cache"])
        assert m["scene"]["scene"]["name"] == r["values"]["scene.name"]
        assert m["scene"]["fluid"]["source"][0]["velocity"] == [0, 0, -2]
    status, out, err = run_main(capsys, *argv)
    assert status == 0 and "2 done (2 already were)" in out, out + err


def test_wedge_out_a_file_is_a_message(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(WEDGE_SCENE)
    (tmp_path / "taken").write_text("mine")
    argv = ["farm", "wedge", str(scene), "--vary", "fluid.viscosity=0.01,0.02"]
    status, _, err = run_main(capsys, *argv, "--out", str(tmp_path / "taken"))
    assert status == 2 and "taken: a file" in err
    assert (tmp_path / "taken").read_text() == "mine"
    status, _, err = run_main(capsys, *argv, "--out", str(tmp_path / ("w" * 300)))
    assert status == 2 and "File name too long" in err


# ---------------------------------------------------------------------------------------------
# OSError: a message naming the path


def _read_only_runner(folder: Path) -> list[str]:
    """The command prefix that runs a command with `folder` read-only: a read-only bind mount
    in a mount namespace of its own (root ignores file modes), else the folder's modes."""
    if os.geteuid() != 0:
        for p in [folder, *folder.rglob("*")]:
            p.chmod(0o555 if p.is_dir() else 0o444)
        return []
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"root without mount namespaces cannot make a folder read-only: {probe}")
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, str(folder)]


# Each command runs in one interpreter through plugin.cli.main, its stderr and any traceback
# recorded, so the table costs one start-up.
_DRIVER = """
import contextlib, io, json, sys, traceback
from plugin.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = main(argv)
        except BaseException:
            status, err = None, io.StringIO(traceback.format_exc())
    results.append([status, err.getvalue()])
print(json.dumps(results))
"""


def run_table(prefix: list[str], table: list[list[str]]) -> list[tuple[int | None, str]]:
    res = subprocess.run(
        [*prefix, sys.executable, "-c", _DRIVER, json.dumps(table)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[-1])


@pytest.mark.slow
def test_a_read_only_cache_gives_messages_and_keeps_everything(tmp_path):
    cache = build_cache(tmp_path / "c", n_frames=3)
    export_usd(cache)
    elsewhere = tmp_path / "elsewhere"
    before = snapshot(cache)
    c = str(cache)
    refused = [
        ["mesh", c, "--force", "--progress", "none"],
        ["export", c, "--progress", "none"],
        ["export", c, "--usd", str(elsewhere / "shot.usdc"), "--progress", "none"],
        ["preview", c, "--frame", "2", "--size", "160x90"],
        ["plot", c, "--size", "160x90"],
        ["free", c, "--all"],
        ["free", c, "--from-frame", "2"],
        ["free", c, "--meshes"],
    ]
    allowed = [
        ["info", c],
        ["preview", c, "--frame", "2", "-o", str(elsewhere / "p.png"), "--size", "160x90"],
        ["plot", c, "-o", str(elsewhere / "s.png"), "--size", "160x90"],
    ]
    results = run_table(_read_only_runner(cache), refused + allowed)
    for argv, (status, err) in zip(refused, results[: len(refused)], strict=True):
        assert status == 2, (argv, err)
        assert "Traceback" not in err and f"{c}" in err, (argv, err)
        assert "Read-only file system" in err or "Permission denied" in err, (argv, err)
    for argv, (status, err) in zip(allowed, results[len(refused) :], strict=True):
        assert status == 0, (argv, err)
    assert snapshot(cache) == before
    assert sorted(p.name for p in elsewhere.iterdir()) == ["p.png", "s.png"]  # no shot.usdc


def test_names_and_folders_in_the_way_are_messages(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    long_name = "n" * 300
    (tmp_path / "taken.usdc").mkdir()
    cases = [
        (["preview", str(cache), "-o", str(tmp_path / f"{long_name}.png")], "File name too long"),
        (["plot", str(cache), "-o", str(tmp_path / f"{long_name}.png")], "File name too long"),
        (["export", str(cache), "--usd", str(tmp_path / f"{long_name}.usdc")], "too long"),
        (["export", str(cache), "--usd", str(tmp_path / "taken.usdc")], "taken.usdc: a folder"),
        (["plot", str(cache), "-o", str(cache / "stats.png" / "x.png")], "stats.png"),
    ]
    (cache / "stats.png").write_bytes(b"")  # a file where the last case wants a folder
    for argv, needle in cases:
        status, _, err = run_main(
            capsys, *argv, *(["--progress", "none"] if "export" in argv else [])
        )
        assert status == 2 and needle in err, (argv, err)
    assert list((tmp_path / "taken.usdc").iterdir()) == []


def test_plot_into_a_folder_writes_stats_png_there(tmp_path, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    (tmp_path / "shots").mkdir()
    status, out, err = run_main(capsys, "plot", str(cache), "-o", str(tmp_path / "shots"))
    assert status == 0, err
    assert (tmp_path / "shots" / "stats.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------------
# info on a huge range; refused outputs


def test_info_on_the_longest_frame_range_prints_spans(tmp_path):
    """`frames = [1, 2000000000]` listed its missing frames one by one for over a minute; the
    range is now capped (baker/limits.py), and info finds the gaps from the baked frames."""
    cache = build_cache(tmp_path / "c", n_frames=4)
    m = Cache(cache).manifest()
    m.frames = [1, MAX_FRAME]
    Cache(cache).write_manifest(m)
    res = capilla("info", str(cache), timeout=60)
    assert res.returncode == 0, res.stderr
    assert f"missing    {MAX_FRAME - 4} frames: 5-{MAX_FRAME}" in res.stdout
    res = capilla("info", str(cache), "--json", timeout=60)
    assert json.loads(res.stdout)["frames"]["missing"] == [[5, MAX_FRAME]]
    m.frames = [1, 2_000_000_000]
    (cache / "manifest.json").write_text(json.dumps(m.to_json()))
    res = capilla("info", str(cache), timeout=60)
    assert res.returncode == 2 and "frames [1, 2000000000]" in res.stderr, res.stderr


def test_missing_spans_match_the_frame_by_frame_list():
    from plugin.tools.cachetools import missing_spans

    for first, last, present in [
        (1, 10, [1, 4, 6, 7]),
        (1, 3, []),
        (2, 5, [1, 2, 3, 4, 5, 9]),
        (1, 5, [1, 2, 3, 4, 5]),
    ]:
        spans = missing_spans(first, last, present)
        listed = [f for a, b in spans for f in range(a, b + 1)]
        assert listed == [f for f in range(first, last + 1) if f not in present]


def test_plot_and_preview_refuse_outputs_they_cannot_write(tmp_path, capsys, monkeypatch):
    cache = build_cache(tmp_path / "c", n_frames=2)
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    status, _, err = run_main(capsys, "plot", str(cache), "-o", str(tmp_path / "x.txt"))
    assert status == 2 and ".png, .svg, .pdf" in err and not (tmp_path / "x.txt").exists()
    for command in ("plot", "preview"):
        status, _, err = run_main(capsys, command, str(cache), "-o", "")
        assert status == 2 and "an empty path" in err, err
    assert list(here.iterdir()) == []
    status, _, err = run_main(capsys, "plot", str(cache), "-o", str(tmp_path / "s.pdf"))
    assert status == 0 and (tmp_path / "s.pdf").read_bytes()[:5] == b"%PDF-", err


# ---------------------------------------------------------------------------------------------
# Temporaries a killed export left


def test_export_and_free_remove_a_killed_exports_temporaries(tmp_path, capsys, lock_holder):
    cache = build_cache(tmp_path / "c", n_frames=2)
    dead, live = dead_pid(), lock_holder.pid
    layer = b"\0" * 2**21  # what a killed export leaves: a 2 MB layer under its temporary name
    stale = [
        cache / f"fluid.usdc.tmp-{dead}.usdc",
        cache / f"fluid.topology.usdc.tmp-{dead}.usdc",
        cache / "fluid_frames" / f"fluid_0001.usdc.tmp-{dead}.usdc",
    ]
    kept = [
        cache / f"fluid.usdc.tmp-{live}.usdc",  # a live writer's
        cache / f"notes.usdc.tmp-{dead}.usdc",  # not a name this export writes
    ]
    (cache / "fluid_frames").mkdir()
    for p in stale + kept:
        p.write_bytes(layer)
    status, out, err = run_main(capsys, "export", str(cache), "--per-frame", "--progress", "none")
    assert status == 0, err
    assert [p for p in stale if p.exists()] == [] and all(p.exists() for p in kept)

    # free removes a dead writer's temporaries anywhere in the cache, never a live one's.
    (cache / "particles" / f"fluid_0002.npz.tmp-{dead}").write_bytes(layer)
    status, out, err = run_main(capsys, "free", str(cache), "--meshes")
    assert status == 0, err
    assert not (cache / "particles" / f"fluid_0002.npz.tmp-{dead}").exists()
    assert kept[0].exists() and f"process {live} is writing it" in out
