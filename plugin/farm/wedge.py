"""Farm scale on Dask (docs/farm.md): wedges of bakes. The Dask connections, which
`mesh --scheduler` and `export --per-frame --scheduler` use too, are plugin/farm/cluster.py's.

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
import hashlib
import html
import itertools
import json
import os
import re
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from plugin.errors import UsageError
from plugin.farm.cluster import dask_client

LOCK_WAIT_S = 60.0  # a retried bake waits this long for a dying earlier attempt's lock
PREVIEW_SIZE = "480x270"
MESSAGE_LIMIT = 300  # characters of a child's error text kept in the report
NAME_LIMIT = 200  # characters of a combination's name: NAME.log stays under 255 bytes in ASCII
WEDGE_JSON = "wedge.json"
WEDGE_HTML = "index.html"


# ---------------------------------------------------------------------------------------------
# Wedge combinations


def split_values(text: str) -> list[str]:
    """`V1,V2,...` split at the commas outside brackets, braces and quotes, so a vector is one
    value as on `bake --set`: `[0,0,1],[0,0,2]` -> ['[0,0,1]', '[0,0,2]']."""
    values, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            values.append(text[start:i].strip())
            start = i + 1
    values.append(text[start:].strip())
    return values


def parse_vary(items: list[str]) -> list[tuple[str, list[str]]]:
    """`KEY=V1,V2,...` items to [(key, [values])]; UsageError names the bad item. A value is
    written as on `bake --set` (TOML, else a string): a vector as `[0,0,-1]`."""
    out: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        vals = split_values(values)
        if not sep or not key or not all(vals):
            raise UsageError(
                f"--vary {item!r}: expected KEY=V1,V2,... e.g. fluid.viscosity=0.01,0.02 "
                "(a vector in brackets: fluid.source[0].velocity=[0,0,-1],[0,0,-2])"
            )
        if any(k == key for k, _ in out):
            raise UsageError(f"--vary {key}: the key is given twice")
        twice = sorted({v for v in vals if vals.count(v) > 1})
        if twice:
            raise UsageError(
                f"--vary {item!r}: {twice[0]} is given twice (values are separated by commas; "
                "a vector is one value in brackets, e.g. [0,0,-1],[0,0,-2])"
            )
        out.append((key, vals))
    if not out:
        raise UsageError("farm wedge: give at least one --vary KEY=V1,V2,...")
    return out


def _label(text: str) -> str:
    """A value or key as a piece of a folder name: letters, digits, '.', '+', '-' only."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "~", text).strip("~") or "~"


def _fit(name: str) -> str:
    """A name short enough for a folder and for the NAME.png and NAME.log beside it (a file
    system allows 255 bytes): a long one is cut and ends in a hash of the whole."""
    if len(name) <= NAME_LIMIT:
        return name
    digest = hashlib.sha256(name.encode("utf-8")).hexdigest()[:12]
    return f"{name[: NAME_LIMIT - len(digest) - 1]}~{digest}"


def combinations(varies: list[tuple[str, list[str]]]) -> list[dict]:
    """The cartesian product: [{"name", "values": {key: value}}], named after the last part of
    each key (the whole key where two keys end alike): cohesion-0.5_viscosity-0.02. Names are
    unique, ignoring case (a folder of a case-blind file system): values that make the same
    name (`a b` and `a/b` both make `a~b`) get `~2`, `~3` in the order given, and the record
    says so under "renamed_from"."""
    short = [k.rsplit(".", 1)[-1] for k, _ in varies]
    names = [s if short.count(s) == 1 else k for s, (k, _) in zip(short, varies, strict=True)]
    out = []
    taken: set[str] = set()
    for vals in itertools.product(*(v for _, v in varies)):
        name = _fit("_".join(f"{_label(n)}-{_label(v)}" for n, v in zip(names, vals, strict=True)))
        combo = {"name": name, "values": dict(zip((k for k, _ in varies), vals, strict=True))}
        k = 1
        while combo["name"].casefold() in taken:
            k += 1
            combo["name"] = f"{name[: NAME_LIMIT - len(str(k)) - 1]}~{k}"
        if combo["name"] != name:
            combo["renamed_from"] = name
        taken.add(combo["name"].casefold())
        out.append(combo)
    return out


# ---------------------------------------------------------------------------------------------
# One combination (runs on a worker)


def _code_root() -> Path:
    """The folder that holds this copy of the plugin package, so children run the same code."""
    return Path(__file__).resolve().parents[2]  # plugin/farm/wedge.py -> the repository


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
    out["meshed"] = bool(baked) and not c.unmeshed(baked, manifest=m)
    out["exported"] = c.export_current(m)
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
    from plugin.tools.guards import as_user_error

    log(f"capilla {what}")
    try:
        call()
    except Exception as e:  # noqa: BLE001 - known errors become a failed record
        if isinstance(e, OSError):
            e = as_user_error(e, what)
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
    from plugin.export.usd import export_usd

    export_usd(spec["cache"])


def _preview(spec: dict) -> None:
    from plugin.tools.plot import parse_size
    from plugin.tools.preview import preview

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


@dataclass(frozen=True)
class Work:
    """What each combination of a wedge does: its bake's threads (the same T gives the same
    bits as a serial bake), then, if asked, meshing and a USD export."""

    threads_per_bake: int = 1
    mesh: bool = False
    export: bool = False


def wedge(
    scene: str | Path,
    vary: list[str],
    out: str | Path | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    work: Work = Work(),
    on_done: Callable[[dict], None] | None = None,
) -> dict:
    """Bake every combination of `vary` (["KEY=V1,V2", ...]) of `scene` on Dask: a LocalCluster
    of `workers` processes, or the scheduler at `scheduler`. out: the wedge folder (default
    SCENE_DIR/wedge). Returns the report (what wedge.json holds). `on_done(record)` as each
    combination ends (skipped ones included). Raises UsageError (bad --vary, unreachable
    scheduler, --out a file) and SceneError (the scene itself is bad)."""
    from baker import scene_io

    scene = Path(scene).resolve()
    base, _ = scene_io.load(scene)  # a bad scene stops the whole wedge (exit 2)
    if workers < 1:
        raise UsageError(f"--workers {workers}: must be at least 1")
    if work.threads_per_bake < 1:
        raise UsageError(f"--threads-per-bake {work.threads_per_bake}: must be at least 1")
    varies = parse_vary(vary)
    out = (scene.parent / "wedge" if out is None else Path(out)).resolve()
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: a file; the wedge writes a folder there, give another")
    out.mkdir(parents=True, exist_ok=True)
    records, specs = _settle(scene, varies, out, work)
    doc = {
        "format": "capilla-wedge",
        "scene": str(scene),
        "out": str(out),
        "scene_name": base.scene.name,
        "vary": {k: v for k, v in varies},
        "threads_per_bake": work.threads_per_bake,
        "mesh": work.mesh,
        "export": work.export,
        "combinations": records,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }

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
        by_name = {r["name"]: r for r in records}
        with dask_client(scheduler, workers) as client:
            for name, result in _results(client, specs):
                rec = by_name[name]
                rec.update(result)
                if rec["status"] != "done" and not rec.get("error"):
                    rec["error"] = f"failed with exit status {rec.get('exit')} and no message"
                done(rec)
    return doc


def _settle(
    scene: Path, varies: list[tuple[str, list[str]]], out: Path, work: Work
) -> tuple[list[dict], dict[str, dict]]:
    """(a record per combination, the specs of those left to run): a combination the scene
    model refuses is failed here and never reaches a worker, a finished one is done."""
    from baker import scene_io
    from baker.errors import SceneError

    records = []
    specs = {}
    for combo in combinations(varies):
        name = combo["name"]
        spec = {
            "name": name,
            "values": combo["values"],
            "scene": str(scene),
            "cache": str(out / name),
            "threads": work.threads_per_bake,
            "mesh": work.mesh,
            "export": work.export,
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
        if "renamed_from" in combo:
            rec["renamed_from"] = combo["renamed_from"]
        try:
            scene_io.load(scene, [f"{k}={v}" for k, v in combo["values"].items()])
        except SceneError as e:
            rec.update(status="failed", exit=2, error=str(e))
        else:
            if finished_already(spec):
                rec.update(status="done", exit=0, skipped=True, **_cache_stats(out / name))
            else:
                specs[name] = spec
        records.append(rec)
    return records, specs


def _results(client, specs: dict[str, dict]):
    """(name, record update) of each combination as it ends on the cluster; a lost task is a
    failed record with its message, and the others go on."""
    from dask.distributed import as_completed

    run = uuid.uuid4().hex[:8]  # keys of this wedge only: a scheduler keeps finished keys
    futures = {
        client.submit(run_combination, spec, key=f"capilla-wedge-{run}-{name}"): name
        for name, spec in specs.items()
    }
    for fut in as_completed(list(futures)):
        try:
            result = fut.result()
        except Exception as e:  # noqa: BLE001 - a lost task is reported, the rest go on
            result = {"status": "failed", "exit": None, "error": _message(e)}
        yield futures[fut], result


def _message(e: BaseException) -> str:
    """An exception as a report's error text: never empty (a KilledWorker or a bare
    RuntimeError() says nothing of itself)."""
    text = str(e).strip()
    text = f"{type(e).__name__}: {text}" if text else type(e).__name__
    return text[:MESSAGE_LIMIT]
