"""Farm scale on Dask (DESIGN.md "Scaling out", issue 11): wedges of bakes, and the connection
helpers that `mesh --scheduler` and `export --per-frame --scheduler` use.

A wedge is the cartesian product of `--vary KEY=V1,V2,...` lists over one scene; each
combination is one bake into its own cache, `OUT/<key>-<value>_<key>-<value>/`, then optionally
meshed and exported, and rendered to a preview of its last frame (OUT/previews/). Each
combination is one Dask task that runs the `capilla` commands in a child process (a bake
installs signal handlers, which only a main thread may do) and dies with it: a worker that is
killed or pre-empted takes its bake along, Dask gives the task to another worker, and that one
resumes the bake from its last checkpoint (resumes are bitwise equal to uninterrupted bakes).
OUT/wedge.json and OUT/index.html are rewritten as each combination ends; OUT/logs/NAME.log
holds what each attempt did. A re-run skips finished combinations and resumes the others.

Workers must see the scene and OUT at the same paths (a shared file system on a farm).
Importing this module costs nothing: dask loads inside the functions that use it.
"""

from __future__ import annotations

import contextlib
import html
import itertools
import json
import logging
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

from plugin.errors import UsageError

CONNECT_TIMEOUT_S = 5.0  # an unreachable scheduler is an error after this long
LOCK_WAIT_S = 60.0  # a retried bake waits this long for a dying earlier attempt's lock
PREVIEW_SIZE = "480x270"
MESSAGE_LIMIT = 300  # characters of a child's error text kept in the report
WEDGE_JSON = "wedge.json"
WEDGE_HTML = "index.html"


# ---------------------------------------------------------------------------------------------
# Dask connections


@contextlib.contextmanager
def connect(address: str, timeout: float = CONNECT_TIMEOUT_S) -> Iterator[object]:
    """A dask.distributed Client of the scheduler at `address`; UsageError (exit 2) when none
    answers within `timeout` seconds or the address is not one."""
    from dask.distributed import Client

    try:
        client = Client(address, timeout=timeout)
    except (OSError, ValueError, TimeoutError) as e:
        raise UsageError(
            f"--scheduler {address}: no Dask scheduler reachable there ({e})"
        ) from None
    try:
        yield client
    finally:
        client.close()


@contextlib.contextmanager
def cluster(scheduler: str | None, workers: int) -> Iterator[object]:
    """A Client of `scheduler`, or of a LocalCluster of `workers` processes with one thread
    each (each task is one bake that uses its own threads)."""
    if scheduler is not None:
        with connect(scheduler) as client:
            yield client
        return
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,  # not the nannies' notes on slow worker shutdowns
        ) as local,
        Client(local) as client,
    ):
        yield client


def finished(futures) -> Iterator[tuple[object, object]]:
    """(future, result) as each future finishes; the first failure raises its exception."""
    from dask.distributed import as_completed

    for fut in as_completed(list(futures)):
        yield fut, fut.result()


# ---------------------------------------------------------------------------------------------
# Wedge combinations


def parse_vary(items: list[str]) -> list[tuple[str, list[str]]]:
    """`KEY=V1,V2,...` items to [(key, [values])]; UsageError names the bad item."""
    out: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        vals = [v.strip() for v in values.split(",")]
        if not sep or not key or not all(vals):
            raise UsageError(
                f"--vary {item!r}: expected KEY=V1,V2,... e.g. fluid.viscosity=0.01,0.02"
            )
        if any(k == key for k, _ in out):
            raise UsageError(f"--vary {key}: the key is given twice")
        if len(set(vals)) != len(vals):
            raise UsageError(f"--vary {item!r}: a value is given twice")
        out.append((key, vals))
    if not out:
        raise UsageError("farm wedge: give at least one --vary KEY=V1,V2,...")
    return out


def _label(text: str) -> str:
    """A value or key as a piece of a folder name: letters, digits, '.', '+', '-' only."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "~", text).strip("~") or "~"


def combinations(varies: list[tuple[str, list[str]]]) -> list[dict]:
    """The cartesian product: [{"name", "values": {key: value}}], named after the last part of
    each key (the whole key where two keys end alike): cohesion-0.5_viscosity-0.02."""
    short = [k.rsplit(".", 1)[-1] for k, _ in varies]
    names = [s if short.count(s) == 1 else k for s, (k, _) in zip(short, varies, strict=True)]
    out = []
    for vals in itertools.product(*(v for _, v in varies)):
        name = "_".join(f"{_label(n)}-{_label(v)}" for n, v in zip(names, vals, strict=True))
        out.append({"name": name, "values": dict(zip((k for k, _ in varies), vals, strict=True))})
    return out


# ---------------------------------------------------------------------------------------------
# One combination (runs on a worker)


def _code_root() -> Path:
    """The folder that holds this copy of the plugin package, so children run the same code."""
    return Path(__file__).resolve().parents[1]


def _capilla(args: list[str], threads: int, log) -> tuple[int, str]:
    """Run `capilla ARGS` as a child that dies with this process (PR_SET_PDEATHSIG), with
    --progress json; returns (exit status, the error message if any)."""
    env = dict(os.environ)
    env["NUMBA_NUM_THREADS"] = str(threads)
    env["PYTHONPATH"] = os.pathsep.join([str(_code_root()), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep
    )
    cmd = [sys.executable, "-m", "plugin.farm", str(os.getpid()), *args, "--progress", "json"]
    log(f"$ capilla {' '.join(args)}")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=_code_root())
    message = ""
    for line in proc.stdout.splitlines():
        with contextlib.suppress(ValueError):
            event = json.loads(line)
            if isinstance(event, dict) and event.get("event") == "error":
                message = str(event.get("message", ""))
    for line in proc.stderr.splitlines()[-20:]:
        log(f"  {line}")
    if proc.returncode != 0 and not message:
        tail = proc.stderr.strip().splitlines()
        message = tail[-1] if tail else f"exit status {proc.returncode}"
    if len(message) > MESSAGE_LIMIT:
        message = message[:MESSAGE_LIMIT] + "..."
    log(f"  exit {proc.returncode}")
    return proc.returncode, message


def _cache_stats(cache: Path) -> dict:
    from baker.cache import Cache

    m = Cache(cache).manifest()
    frames = sorted(m.frame_stats, key=int)
    last = m.frame_stats[frames[-1]] if frames else {}
    return {
        "frames_baked": len(frames),
        "steps": int(sum(int(s.get("steps", 0)) for s in m.frame_stats.values())),
        "particles": last.get("particles"),
        "bake_wall_s": round(float(m.wall_s), 3),
        "complete": bool(m.complete),
    }


def _state(spec: dict) -> dict:
    """What is done already: {"complete", "meshed", "exported", "previewed"}."""
    from baker.cache import PARTICLES, Cache
    from baker.errors import CacheError

    c = Cache(spec["cache"])
    out = {"complete": False, "meshed": False, "exported": False, "previewed": False}
    if not c.is_cache():
        return out
    try:
        m = c.manifest()
    except CacheError:
        return out
    out["complete"] = bool(m.complete)
    baked = c.frames(PARTICLES)
    out["meshed"] = bool(baked) and {int(k) for k in m.meshed()} >= set(baked)
    out["exported"] = m.export is not None and m.export.get("frames") == [baked[0], baked[-1]]
    out["previewed"] = Path(spec["preview"]).is_file()
    return out


def finished_already(spec: dict) -> bool:
    s = _state(spec)
    return (
        s["complete"]
        and (s["meshed"] or not spec["mesh"])
        and (s["exported"] or not spec["export"])
        and s["previewed"]
    )


def _in_process(what: str, call: Callable[[], object], log) -> tuple[int, str]:
    """Run a cache command in this worker (numba, OpenVDB and USD need no main thread); a known
    error becomes (its exit status, its message) like the CLI's."""
    from plugin.errors import exit_status

    log(f"capilla {what}")
    try:
        call()
    except Exception as e:  # noqa: BLE001 - known errors become a failed record
        status = exit_status(e)
        if status is None:
            raise
        log(f"  exit {status}: {e}")
        return status, str(e)[:MESSAGE_LIMIT]
    return 0, ""


def run_combination(spec: dict) -> dict:
    """Bake (or resume), mesh, export and preview one combination; the record for the report.
    A failing command ends the combination with status "failed", its exit status and message.
    The bake runs in a child process (it installs signal handlers, which only a main thread
    may do); meshing, export and the preview run here."""
    from baker.cache import Cache

    started = time.monotonic()
    log_path = Path(spec["log"])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    record = {"status": "failed", "exit": None, "error": "", "resumed_from_frame": None}
    with open(log_path, "a", encoding="utf-8") as logf:

        def log(text: str) -> None:
            logf.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {text}\n")
            logf.flush()

        log(f"attempt on {os.uname().nodename} pid {os.getpid()}")
        cache = Cache(spec["cache"])
        waited = 0.0
        while cache.baking_pid() is not None and waited < LOCK_WAIT_S:
            time.sleep(0.5)  # an earlier attempt's child still checkpointing
            waited += 0.5
        state = _state(spec)
        threads = int(spec["threads"])
        steps: list[tuple[str, Callable[[], tuple[int, str]]]] = []
        if not state["complete"]:
            bake = ["bake", spec["scene"], "--cache", spec["cache"], "--threads", str(threads)]
            for key, value in spec["values"].items():
                bake += ["--set", f"{key}={value}"]
            if cache.is_cache():
                nxt = cache.checkpoint_next_frame()
                record["resumed_from_frame"] = nxt
                log(f"resuming the bake from its checkpoint at frame {nxt}")
                bake.append("--resume")
            steps.append(("bake", lambda: _capilla(bake, threads, log)))
        if spec["mesh"] and not state["meshed"]:
            steps.append(("mesh", lambda: _in_process("mesh", lambda: _mesh(spec), log)))
        if spec["export"] and not state["exported"]:
            steps.append(("export", lambda: _in_process("export", lambda: _export(spec), log)))
        if not state["previewed"] or steps:
            steps.append(("preview", lambda: _in_process("preview", lambda: _preview(spec), log)))
        for what, step in steps:
            status, message = step()
            if status != 0:
                record.update(exit=status, error=f"capilla {what}: {message}")
                break
        else:
            record.update(status="done", exit=0)
        if cache.is_cache():
            with contextlib.suppress(Exception):  # a refused scene leaves no cache to describe
                record.update(_cache_stats(cache.root))
        record["wall_s"] = round(time.monotonic() - started, 3)
        log(f"{record['status']} in {record['wall_s']} s {record['error']}".rstrip())
    return record


def _mesh(spec: dict) -> None:
    import numba

    from meshing.run import mesh_cache

    numba.set_num_threads(max(1, min(int(spec["threads"]), numba.config.NUMBA_NUM_THREADS)))
    mesh_cache(spec["cache"])


def _export(spec: dict) -> None:
    from plugin.usd import export_usd

    export_usd(spec["cache"])


def _preview(spec: dict) -> None:
    from plugin.cli_cache import parse_size
    from plugin.preview import preview

    Path(spec["preview"]).parent.mkdir(parents=True, exist_ok=True)
    preview(spec["cache"], spec["preview"], size=parse_size(PREVIEW_SIZE))


# ---------------------------------------------------------------------------------------------
# The wedge (runs on the submitting machine)


def _report(out: Path, doc: dict) -> None:
    from baker.cache import atomic_write

    atomic_write(out / WEDGE_JSON, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))
    atomic_write(out / WEDGE_HTML, _html(doc).encode("utf-8"))


def _html(doc: dict) -> str:
    keys = list(doc["vary"])
    e = html.escape
    head = "".join(f"<th>{e(k)}</th>" for k in keys)
    rows = []
    for c in doc["combinations"]:
        img = (
            f'<img src="{e(c["preview"])}" width="240" alt="{e(c["name"])}">'
            if c.get("status") == "done"
            else ""
        )
        vals = "".join(f"<td>{e(str(c['values'][k]))}</td>" for k in keys)
        stats = (
            f"{c.get('frames_baked', '')} frames, {c.get('steps', '')} steps, "
            f"{c.get('particles', '')} particles, {c.get('wall_s', '')} s"
            if c.get("status") == "done"
            else ""
        )
        resumed = c.get("resumed_from_frame")
        note = f"<br>resumed at frame {resumed}" if resumed else ""
        rows.append(
            f'<tr class="{e(c["status"])}"><td>{img}</td><td><b>{e(c["name"])}</b><br>'
            f"<code>{e(c['cache'])}</code></td>{vals}<td>{e(c['status'])}{note}</td>"
            f"<td>{e(stats)}</td><td>{e(c.get('error', ''))}</td></tr>"
        )
    return (
        '<!DOCTYPE html>\n<html><head><meta charset="utf-8">'
        f"<title>capilla wedge: {e(doc['scene_name'])}</title><style>"
        "body{font-family:sans-serif}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:4px;vertical-align:top}"
        "tr.failed{background:#fdd}tr.pending{color:#888}</style></head><body>"
        f"<h1>Wedge of {e(doc['scene_name'])}</h1><p>{e(doc['scene'])}, "
        f"{len(doc['combinations'])} combinations, threads per bake: {doc['threads_per_bake']}, "
        f"written {e(doc['written'])}</p>"
        f"<table><tr><th>last frame</th><th>combination</th>{head}<th>status</th>"
        f"<th>stats</th><th>error</th></tr>\n" + "\n".join(rows) + "\n</table></body></html>\n"
    )


def wedge(
    scene: str | Path,
    vary: list[str],
    out: str | Path | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    threads_per_bake: int = 1,
    mesh: bool = False,
    export: bool = False,
    on_done: Callable[[dict], None] | None = None,
) -> dict:
    """Bake every combination of `vary` (["KEY=V1,V2", ...]) of `scene` on Dask: a LocalCluster
    of `workers` processes, or the scheduler at `scheduler`. out: the wedge folder (default
    SCENE_DIR/wedge). Returns the report (what wedge.json holds). `on_done(record)` as each
    combination ends (skipped ones included). Raises UsageError (bad --vary, unreachable
    scheduler) and SceneError (the scene itself is bad)."""
    from baker import scene_io
    from baker.errors import SceneError

    scene = Path(scene).resolve()
    base, _ = scene_io.load(scene)  # a bad scene stops the whole wedge (exit 2)
    if workers < 1:
        raise UsageError(f"--workers {workers}: must be at least 1")
    if threads_per_bake < 1:
        raise UsageError(f"--threads-per-bake {threads_per_bake}: must be at least 1")
    varies = parse_vary(vary)
    out = (scene.parent / "wedge" if out is None else Path(out)).resolve()
    out.mkdir(parents=True, exist_ok=True)
    records = []
    specs = {}
    for combo in combinations(varies):
        name = combo["name"]
        spec = {
            "name": name,
            "values": combo["values"],
            "scene": str(scene),
            "cache": str(out / name),
            "threads": threads_per_bake,
            "mesh": mesh,
            "export": export,
            "preview": str(out / "previews" / f"{name}.png"),
            "log": str(out / "logs" / f"{name}.log"),
        }
        rec = {
            "name": name,
            "values": combo["values"],
            "cache": name,
            "preview": f"previews/{name}.png",
            "log": f"logs/{name}.log",
            "status": "pending",
        }
        try:  # a combination the scene model refuses never reaches a worker
            scene_io.load(scene, [f"{k}={v}" for k, v in combo["values"].items()])
        except SceneError as e:
            rec.update(status="failed", exit=2, error=str(e))
        else:
            if finished_already(spec):
                rec.update(status="done", exit=0, skipped=True, **_cache_stats(out / name))
            else:
                specs[name] = spec
        records.append(rec)
    doc = {
        "format": "capilla-wedge",
        "scene": str(scene),
        "out": str(out),
        "scene_name": base.scene.name,
        "vary": {k: v for k, v in varies},
        "threads_per_bake": threads_per_bake,
        "mesh": mesh,
        "export": export,
        "combinations": records,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    by_name = {r["name"]: r for r in records}

    def done(rec: dict) -> None:
        doc["written"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        _report(out, doc)
        if on_done is not None:
            on_done(rec)

    _report(out, doc)  # once for every combination settled before any runs
    for rec in records:
        if rec["status"] != "pending" and on_done is not None:
            on_done(rec)
    if specs:
        run = uuid.uuid4().hex[:8]
        with cluster(scheduler, workers) as client:
            futures = {
                client.submit(run_combination, spec, key=f"capilla-wedge-{run}-{name}"): name
                for name, spec in specs.items()
            }
            from dask.distributed import as_completed

            for fut in as_completed(list(futures)):
                rec = by_name[futures[fut]]
                try:
                    rec.update(fut.result())
                except Exception as e:  # noqa: BLE001 - a lost task is reported, the rest go on
                    text = str(e)
                    rec.update(status="failed", exit=None, error=text[:MESSAGE_LIMIT])
                done(rec)
    return doc


def _die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent (a Dask worker) dies, so a killed
    worker never leaves a bake writing behind it; the retried task resumes from the
    checkpoint instead."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(137)


if __name__ == "__main__":  # the child of _capilla: `python -m plugin.farm PARENT_PID ARGS...`
    _die_with_parent(int(sys.argv[1]))
    from plugin.cli import main

    sys.exit(main(sys.argv[2:]))
