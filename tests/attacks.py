"""The attack table's harness: each case runs one `capilla` command the way a hostile user or a
crashing machine would, against a copy of a small baked cache with a decoy folder beside it,
and checks what the user sees and what is left on disk.

A case's tmp_path:

    cache/     a copy of the session's baked cache (3 frames, meshed, exported), unless the case
               asks for none
    decoy/     the user's own files (known content, names the cache format also uses); attacks
               point symlinks and scene paths at it
    project/   scene.toml and meshes/tank.obj: the scene the cache was baked from
    cwd/       the command's working folder
    out/       where commands are told to write; a case names what it may write in `outputs`

Every case asserts: the exit status is one of those expected; stdout + stderr match the case's
regular expression (the file, the key, the problem); no "Traceback" anywhere; the command ends
within its timeout (a hang is a failure); the decoy's files are there unchanged and nothing
was added to it; and every file and folder under tmp_path outside the cache (name, type, size,
sha256, mtime) is as it was, except the case's declared outputs.

Commands run in this process through `plugin.cli.main` (capsys captures its output; an exception
that escapes it is what a user would see as a traceback) unless the case needs a process of its
own: kills, signals, FIFOs, unbounded reads (under an address-space limit), locks held by others.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import resource
import shutil
import signal
import stat
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from harness import tmpfs

ROOT = Path(__file__).resolve().parents[1]

# The session's scene: a block of 150 particles in a tank given as a mesh (so the cache keeps a
# copy in input/), three frames: a bake of it takes a fraction of a second once Numba's kernels
# are loaded.
SCENE = """\
[scene]
name = "attack"
fps = 24
frames = [1, 3]
domain = { min = [-0.1, -0.1, -0.1], max = [0.5, 0.5, 0.7] }

[fluid]
particle_radius = 0.025

[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.3, 0.3, 0.35]

[[boundary]]
name = "tank"
shape = "mesh"
path = "meshes/tank.obj"
inside = true
"""
FRAMES = (1, 2, 3)

# The user's files beside the cache. Several carry names the cache format owns, so that a
# command that follows a symlink into the decoy and treats it as cache would remove or rewrite
# them.
DECOY = {
    "notes.txt": b"the user's notes, not capilla's\n",
    "manifest.json": b'{"name": "my-app", "version": "1.0.0"}\n',
    "scene.toml": b'# the user\'s own scene\n[scene]\nname = "mine"\n',
    "stats.jsonl": b'{"frame": 1, "mine": true}\n',
    "state.npz": b"the user's archive\n",
    "fluid.usdc": b"the user's stage\n",
    "tank.obj": b"# the user's mesh notes\n",
    "fluid_0001.npz": b"user data 1\n",
    "fluid_0002.npz": b"user data 2\n",
    "fluid_0003.npz": b"user data 3\n",
    "fluid_0001.ply": b"user mesh 1\n",
    "fluid_0002.ply": b"user mesh 2\n",
    "fluid_0003.ply": b"user mesh 3\n",
    "fluid_0001.vdb": b"user volume 1\n",
    "fluid_0002.vdb": b"user volume 2\n",
    "fluid_0003.vdb": b"user volume 3\n",
    "fluid_0003.png": b"user picture 3\n",
    "sub/keep.txt": b"a file in a folder of the user's\n",
}

MESSAGE_LIMIT = 4000  # characters of output a failing command may print: a page, not a dump


class AttackTimeout(BaseException):
    """Raised in the command when its time is up; a BaseException, so that no `except
    Exception` in the code under test can take it for an error of its own."""


# ---------------------------------------------------------------------------------------------
# A case


@dataclass
class Case:
    """The folders of one case, and what its setup started."""

    tmp: Path
    cache: Path
    decoy: Path
    project: Path
    cwd: Path
    out: Path
    reference: Path  # the session's baked cache, read-only by convention: never a target
    source: Path | None = None  # the session's cache the case's cache is a copy of
    cleanups: list[Callable[[], None]] = field(default_factory=list)
    in_process: bool = True
    values: dict[str, str] = field(default_factory=dict)  # more {NAME}s a setup fills in

    @property
    def scene(self) -> Path:
        return self.project / "scene.toml"

    @property
    def pid(self) -> int:
        """The pid the command runs as, for temporaries (NAME.tmp-PID); in-process only."""
        assert self.in_process, "a subprocess's pid is not known before it starts"
        return os.getpid()

    def fill(self, text: str, escape: bool = False) -> str:
        """Replace {cache}, {decoy}, {project}, {scene}, {cwd}, {out}, {tmp}, {pid} in `text`
        (regular-expression-escaped when `escape`)."""
        names = {
            "{cache}": self.cache,
            "{decoy}": self.decoy,
            "{project}": self.project,
            "{scene}": self.scene,
            "{cwd}": self.cwd,
            "{out}": self.out,
            "{tmp}": self.tmp,
        }
        if self.in_process:
            names["{pid}"] = os.getpid()
        names.update({f"{{{k}}}": v for k, v in self.values.items()})
        for token, value in names.items():
            text = text.replace(token, re.escape(str(value)) if escape else str(value))
        return text


@dataclass
class Result:
    status: int | None
    out: str
    err: str
    seconds: float
    timed_out: bool = False
    escaped: str = ""  # the traceback of an exception that left main()

    @property
    def text(self) -> str:
        return self.out + self.err + self.escaped


@dataclass(frozen=True)
class Attack:
    """One row of the table.

    argv: the arguments of `capilla` (templates, see Case.fill), or a function of the case.
    status: the exit status, or the statuses, that are right (a negative one: killed by that
        signal). message: a regular expression that stdout + stderr must match (templates are
        filled in escaped; SILENT where nothing may be printed). forbid: one they must not
        match (e.g. a misleading reason).
    setup(case): prepares the attack before the "before" snapshot. during(case, proc): for a
        subprocess, what happens to it while it runs (a kill, a signal). check(case, result):
        further assertions after the command.
    outputs: paths relative to tmp_path, outside the cache, that the command may write (a folder
        covers everything in it).
    process: run as `python -m plugin.cli` in a process of its own. memory: that process's
        address-space limit in bytes (an unbounded read then ends as MemoryError, not an OOM
        kill of the machine). stdout_closed: that process's stdout is a pipe whose reader has
        gone. root: the attack mounts a tmpfs (skipped when not root).
    cache: which of the session's caches to copy in: "baked" (frames 1-3, meshed, exported),
        "partial" (frames 1-2 of the same bake, its checkpoint at frame 3), or None.
    fails_on_main: why the case fails before the fixes are merged (the lead's checklist); empty
        when it holds. It marks nothing: the case runs and fails until the fix lands.
    """

    id: str
    argv: tuple[str, ...] | Callable[[Case], list[str]]
    status: int | tuple[int, ...]
    message: str = ""
    forbid: str = ""
    setup: Callable[[Case], None] | None = None
    during: Callable[[Case, subprocess.Popen], None] | None = None
    check: Callable[[Case, Result], None] | None = None
    outputs: tuple[str, ...] = ()
    cache: str | None = "baked"
    process: bool = False
    memory: int | None = None
    stdout_closed: bool = False
    timeout: float = 60.0
    root: bool = False
    slow: bool = False
    fails_on_main: str = ""

    def param(self):
        marks = [pytest.mark.slow] if self.slow else []
        return pytest.param(self, id=self.id, marks=marks)


SILENT = r"^$"  # the message of a command that must print nothing (a bake with --progress none)


def params(table: list[Attack]) -> list:
    """The table as pytest parameters; every id once, every case with a message to match."""
    ids = [a.id for a in table]
    duplicated = sorted({i for i in ids if ids.count(i) > 1})
    assert not duplicated, f"attack ids given twice: {duplicated}"
    silent = [a.id for a in table if not a.message]
    assert not silent, f"attacks without a message to match (SILENT for none): {silent}"
    return [a.param() for a in table]


# ---------------------------------------------------------------------------------------------
# The session's cache


def write_project(folder: Path, text: str = SCENE) -> Path:
    """scene.toml and meshes/tank.obj (a closed 0.4 x 0.4 x 0.6 m box) in `folder`."""
    import trimesh

    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    tank = trimesh.creation.box(extents=[0.4, 0.4, 0.6])
    tank.apply_translation([0.2, 0.2, 0.3])
    tank.export(folder / "meshes" / "tank.obj")
    scene = folder / "scene.toml"
    scene.write_text(text)
    return scene


def capilla_main(argv: list[str]) -> int:
    """`capilla ARGV` in this process; Numba's thread count, which a bake sets for the whole
    process (baker/threads.py), is given back to the tests that run after."""
    import numba

    from plugin.cli import main

    before = numba.get_num_threads()
    try:
        return main(argv)
    finally:
        numba.set_num_threads(before)


@pytest.fixture(scope="session")
def baked(tmp_path_factory) -> Path:
    """The session's caches, made once: SESSION/cache (baked on one thread, as the table's
    resumes bake, then meshed and exported) and SESSION/partial (frames 1-2 of the same bake).
    Each test module imports this fixture, so it keys the work on a folder of the session's base
    temp: whichever module asks first bakes, the others find it done."""
    root = tmp_path_factory.getbasetemp() / "attack-session"
    cache = root / "cache"
    done = root / "done"
    if done.exists():
        return cache
    shutil.rmtree(root, ignore_errors=True)
    scene = write_project(root / "project")
    bake = ["bake", str(scene), "--threads", "1", "--progress", "none"]
    for argv in (
        [*bake, "--cache", str(cache)],
        ["mesh", str(cache), "--progress", "none"],
        ["export", str(cache), "--progress", "none"],
        [*bake, "--cache", str(root / "partial"), "--frames", "1:2"],
    ):
        assert capilla_main(argv) == 0, argv
    done.touch()
    return cache


# ---------------------------------------------------------------------------------------------
# Snapshots


def snapshot(root: Path, skip: Path) -> dict[str, tuple]:
    """Every entry under `root` but `skip` (not followed through symlinks, FIFOs never opened):
    relative path -> (type, size, sha256, mtime) for files, the target for links, the type for
    folders and special files."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        dirnames[:] = [n for n in dirnames if d / n != skip]
        for name in dirnames + filenames:
            p = d / name
            if p == skip:
                continue
            rel = p.relative_to(root).as_posix()
            st = p.lstat()
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("folder",)
            elif stat.S_ISREG(st.st_mode):
                digest = hashlib.sha256(p.read_bytes()).hexdigest()
                out[rel] = ("file", st.st_size, digest, st.st_mtime_ns)
            else:
                out[rel] = ("special", stat.S_IFMT(st.st_mode))
    return out


def _declared(rel: str, outputs: tuple[str, ...]) -> bool:
    return any(rel == o or rel.startswith(o.rstrip("/") + "/") for o in outputs)


def changes(before: dict, after: dict, outputs: tuple[str, ...]) -> list[str]:
    out = []
    for rel in sorted(set(before) | set(after)):
        if before.get(rel) != after.get(rel) and not _declared(rel, outputs):
            what = "created" if rel not in before else "removed" if rel not in after else "changed"
            out.append(f"{rel} {what}")
    return out


def decoy_problems(decoy: Path, present: set[str]) -> list[str]:
    """What differs in the decoy: a known file missing or changed, or an entry that was not
    `present` before the command (the setup may add its own, a FIFO say)."""
    problems = []
    for rel, data in DECOY.items():
        p = decoy / rel
        if p.is_symlink() or not p.is_file():
            problems.append(f"decoy/{rel} is gone")
        elif p.read_bytes() != data:
            problems.append(f"decoy/{rel} was rewritten")
    for rel in sorted(decoy_entries(decoy) - present):
        problems.append(f"decoy/{rel} was added")
    return problems


def decoy_entries(decoy: Path) -> set[str]:
    return {p.relative_to(decoy).as_posix() for p in decoy.rglob("*")}


# ---------------------------------------------------------------------------------------------
# Running


def make_case(tmp: Path, reference: Path, which: str | None) -> Case:
    case = Case(
        tmp=tmp,
        cache=tmp / "cache",
        decoy=tmp / "decoy",
        project=tmp / "project",
        cwd=tmp / "cwd",
        out=tmp / "out",
        reference=reference,
    )
    for rel, data in DECOY.items():
        (case.decoy / rel).parent.mkdir(parents=True, exist_ok=True)
        (case.decoy / rel).write_bytes(data)
    shutil.copytree(reference.parent / "project", case.project)
    case.cwd.mkdir()
    case.out.mkdir()
    if which is not None:
        source = {"baked": reference, "partial": reference.parent / "partial"}[which]
        shutil.copytree(source, case.cache, symlinks=True)
        case.source = source
    return case


@contextlib.contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    def ring(_signum, _frame):
        raise AttackTimeout(f"no end after {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_in_process(argv: list[str], timeout: float, capsys) -> Result:
    capsys.readouterr()
    started = time.monotonic()
    status, timed_out, escaped = None, False, ""
    try:
        with _alarm(timeout):
            status = capilla_main(argv)
    except SystemExit as e:  # argparse's own errors and --help
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except AttackTimeout:
        timed_out = True
    except BaseException:  # noqa: BLE001 - what a user would see as a traceback
        escaped = traceback.format_exc()
    out, err = capsys.readouterr()
    return Result(status, out, err, time.monotonic() - started, timed_out, escaped)


def _limit_memory(limit: int | None) -> Callable[[], None] | None:
    if limit is None:
        return None

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return apply


def start_capilla(
    case: Case, argv: list[str], memory: int | None = None, stdout_closed: bool = False
) -> subprocess.Popen:
    """`python -m plugin.cli ARGV` in a session of its own (so a timeout can end its workers
    too), running this tree's code from the case's working folder. stdout_closed: its stdout is
    a pipe nobody reads (`capilla info | head -c 1` after head has quit)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    reader, writer = os.pipe() if stdout_closed else (None, None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", *argv],
        cwd=case.cwd,
        env=env,
        stdout=writer if stdout_closed else subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        start_new_session=True,
        preexec_fn=_limit_memory(memory),
    )
    if stdout_closed:
        os.close(reader)
        os.close(writer)
    case.cleanups.append(lambda: end_group(proc))
    return proc


def end_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group the harness started (the command and any workers it left)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)


def run_process(case: Case, attack: Attack, argv: list[str]) -> Result:
    started = time.monotonic()
    proc = start_capilla(case, argv, attack.memory, attack.stdout_closed)
    timed_out = False
    try:
        if attack.during is not None:
            attack.during(case, proc)
        out, err = proc.communicate(timeout=max(1.0, attack.timeout - (time.monotonic() - started)))
    except subprocess.TimeoutExpired:
        timed_out = True
        end_group(proc)
        out, err = proc.communicate()
    return Result(proc.returncode, out or "", err, time.monotonic() - started, timed_out)


def run_attack(attack: Attack, tmp_path: Path, baked: Path, capsys) -> None:
    """Set up, snapshot, run, snapshot, and assert everything a case promises."""
    if attack.root and os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    case = make_case(tmp_path, baked, attack.cache)
    case.in_process = not attack.process
    previous_cwd = Path.cwd()
    os.chdir(case.cwd)
    try:
        if attack.setup is not None:
            attack.setup(case)
        argv = attack.argv(case) if callable(attack.argv) else [case.fill(a) for a in attack.argv]
        before = snapshot(tmp_path, case.cache)
        present = decoy_entries(case.decoy)
        if attack.process:
            result = run_process(case, attack, argv)
        else:
            result = run_in_process(argv, attack.timeout, capsys)
        after = snapshot(tmp_path, case.cache)
        _assert_result(attack, case, argv, result)
        problems = decoy_problems(case.decoy, present) + changes(before, after, attack.outputs)
        assert not problems, f"{attack.id}: outside the cache: {problems}"
        if attack.check is not None:
            attack.check(case, result)
    finally:
        os.chdir(previous_cwd)
        for cleanup in reversed(case.cleanups):
            cleanup()


def _assert_result(attack: Attack, case: Case, argv: list[str], result: Result) -> None:
    shown = f"capilla {' '.join(argv)}\n--- exit {result.status}\n{result.text[-3000:]}"
    assert not result.timed_out, f"{attack.id}: hung (timeout {attack.timeout:g} s)\n{shown}"
    assert not result.escaped, f"{attack.id}: an exception left main()\n{shown}"
    assert "Traceback" not in result.text, f"{attack.id}: a traceback reached the user\n{shown}"
    expected = attack.status if isinstance(attack.status, tuple) else (attack.status,)
    assert result.status in expected, f"{attack.id}: exit {result.status}, not {expected}\n{shown}"
    if attack.message:
        pattern = case.fill(attack.message, escape=True)
        assert re.search(pattern, result.text, re.S), f"{attack.id}: no /{pattern}/\n{shown}"
    if attack.forbid:
        pattern = case.fill(attack.forbid, escape=True)
        assert not re.search(pattern, result.text, re.S), f"{attack.id}: /{pattern}/\n{shown}"
    assert len(result.err) < MESSAGE_LIMIT, f"{attack.id}: {len(result.err)} characters\n{shown}"


# ---------------------------------------------------------------------------------------------
# Building blocks for setups and checks


def scene_with(*replacements: tuple[str, str], name: str = "scene.toml") -> Callable[[Case], None]:
    """A setup that writes the session's scene with text replaced (each old text must occur) to
    project/NAME."""

    def setup(case: Case) -> None:
        text = SCENE
        for old, new in replacements:
            assert old in text, old
            text = text.replace(old, case.fill(new))
        (case.project / name).write_text(text)

    return setup


def write(rel: str, data: bytes | str | Callable[[Case], bytes]) -> Callable[[Case], None]:
    """A setup that writes `data` to tmp/REL (templates in REL filled)."""

    def setup(case: Case) -> None:
        p = Path(case.fill(rel))
        p = p if p.is_absolute() else case.tmp / p
        p.parent.mkdir(parents=True, exist_ok=True)
        value = data(case) if callable(data) else data
        p.write_bytes(value.encode() if isinstance(value, str) else value)

    return setup


def symlink(rel: str, target: str) -> Callable[[Case], None]:
    """A setup that replaces tmp/REL (a file or a folder) by a symlink to TARGET."""

    def setup(case: Case) -> None:
        p = case.tmp / case.fill(rel)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
        p.parent.mkdir(parents=True, exist_ok=True)
        p.symlink_to(case.fill(target))

    return setup


def fifo(rel: str) -> Callable[[Case], None]:
    """A setup that puts a FIFO (never written to: a reader blocks) at tmp/REL."""

    def setup(case: Case) -> None:
        p = case.tmp / case.fill(rel)
        if p.exists() or p.is_symlink():
            p.unlink()
        p.parent.mkdir(parents=True, exist_ok=True)
        os.mkfifo(p)

    return setup


def sparse(rel: str, size: int) -> Callable[[Case], None]:
    """A setup that makes tmp/REL a sparse file of `size` zero bytes (no disk used)."""

    def setup(case: Case) -> None:
        p = case.tmp / case.fill(rel)
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "wb") as f:
            f.truncate(size)

    return setup


def remove(rel: str) -> Callable[[Case], None]:
    def setup(case: Case) -> None:
        p = case.tmp / case.fill(rel)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()

    return setup


def edit_manifest(change: Callable[[dict], None]) -> Callable[[Case], None]:
    """A setup that rewrites the cache's manifest.json through `change(doc)` (plain JSON: the
    change may make it invalid on purpose)."""
    import json

    def setup(case: Case) -> None:
        path = case.cache / "manifest.json"
        doc = json.loads(path.read_text())
        change(doc)
        path.write_text(json.dumps(doc, indent=1))

    return setup


def run_first(*argv: str) -> Callable[[Case], None]:
    """A setup that runs another capilla command in this process first (it must succeed)."""

    def setup(case: Case) -> None:
        filled = [case.fill(a) for a in argv]
        assert capilla_main(filled) == 0, filled

    return setup


def steps(*setups: Callable[[Case], None]) -> Callable[[Case], None]:
    def setup(case: Case) -> None:
        for s in setups:
            s(case)

    return setup


def cache_unchanged(case: Case, result: Result, *, but: tuple[str, ...] = ()) -> None:
    """Every file of the session's cache the case copied is in the cache byte for byte (a
    refused command removed and rewrote nothing), except the relative paths in `but` (those the
    setup changed)."""
    for p in case.source.rglob("*"):
        rel = p.relative_to(case.source).as_posix()
        if p.is_file() and rel not in but:
            got = case.cache / rel
            assert got.is_file() and got.read_bytes() == p.read_bytes(), f"cache/{rel} changed"


def cache_unchanged_but(*rels: str) -> Callable[[Case, Result], None]:
    return lambda case, result: cache_unchanged(case, result, but=rels)


def dead_pid() -> int:
    """The pid of a process that has just ended (a lock it left is a dead writer's)."""
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    return int(proc.stdout)


def live_holder(rel: str = "cache/lock") -> Callable[[Case], None]:
    """A setup that starts a sleeping process, writes its pid to tmp/REL (a lock held by a live
    process) and names it {holder} for the case's templates; the process ends with the case."""

    def setup(case: Case) -> None:
        proc = subprocess.Popen(["sleep", "300"])
        case.cleanups.append(lambda: (proc.kill(), proc.wait()))
        (case.tmp / rel).write_text(str(proc.pid))
        case.values["holder"] = str(proc.pid)

    return setup


def full_at(rel: str) -> Callable[[Case], None]:
    """A setup that links /dev/full in at the temporary name this process writes tmp/REL under
    (REL.tmp-PID): the write meets the kernel's own ENOSPC. In-process cases only."""

    def setup(case: Case) -> None:
        final = case.tmp / case.fill(rel)
        final.parent.mkdir(parents=True, exist_ok=True)
        final.with_name(f"{final.name}.tmp-{case.pid}").symlink_to("/dev/full")

    return setup


def no_temporaries(case: Case, result: Result) -> None:
    left = [p for p in case.tmp.rglob("*") if ".tmp-" in p.name]
    assert not left, f"temporaries left behind: {left}"


def frames_equal_reference(case: Case, result: Result) -> None:
    """Every frame of the cache is bitwise the session's (an uninterrupted bake)."""
    for f in FRAMES:
        name = f"particles/fluid_{f:04d}.npz"
        got = (case.cache / name).read_bytes()
        assert got == (case.reference / name).read_bytes(), f"frame {f} differs"


def wait_for(condition: Callable[[], bool], proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            raise AssertionError(f"the command ended ({proc.returncode}) before the attack")
        if time.monotonic() > deadline:
            raise AssertionError("the attack's moment never came")
        time.sleep(0.005)


def descendants(pid: int) -> set[int]:
    """The pids of every live process below `pid` (from /proc's children lists)."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            with contextlib.suppress(OSError):
                for child in (task / "children").read_text().split():
                    if int(child) not in found:
                        found.add(int(child))
                        todo.append(int(child))
    return found


def mounted(size: int, read_only: bool = False) -> Callable[[Case], None]:
    """A setup that moves the case's cache (if it has one) onto a tmpfs of `size` bytes at
    tmp/disk, remounted read-only when asked: case.cache becomes tmp/disk/cache."""

    def setup(case: Case) -> None:
        disk = case.tmp / "disk"
        mount = tmpfs(disk, 64 * 2**20)
        mount.__enter__()
        case.cleanups.append(lambda: mount.__exit__(None, None, None))
        target = disk / "cache"
        if case.cache.exists():
            shutil.copytree(case.cache, target, symlinks=True)
            shutil.rmtree(case.cache)
        case.cache = target
        options = f"remount,size={size}" + (",ro" if read_only else "")
        subprocess.run(["mount", "-o", options, str(disk)], check=True)

    return setup
