"""Attacks on what commands write: -o and --usd paths that are folders, the wrong kind of file,
empty or too long; a cache on a read-only disk; a full disk under every writer (the kernel's
own ENOSPC, /dev/full linked in at the temporary's name, or a tmpfs that fills); previews a
command writes into the cache, which `free --all` must count as the cache's (the README's demo
runs twice); a killed export's temporary.

Deeper runs elsewhere: tests/test_survival.py (a full disk inside a bake, then a bitwise
resume), tests/test_meshing.py and tests/test_export_usd.py (a tmpfs that fills under mesh and
export, then finishing with room again; USD writes its layers through its own temporary, so
/dev/full cannot be linked in under export).
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from attacks import (
    Attack,
    baked,  # noqa: F401 - the session's cache, a fixture
    cache_unchanged,
    capilla_main,
    dead_pid,
    frames_equal_reference,
    full_at,
    mounted,
    no_temporaries,
    params,
    run_attack,
    run_first,
    write,
)

LONG = "o" * 300  # longer than a file name may be
SMALL = ("--size", "64x36")
PLOT = ("plot", "{cache}", "--size", "160x100")
PREVIEW = ("preview", "{cache}", *SMALL)
EXPORT = ("export", "{cache}", "--progress", "none")


def _is_png(path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"


def folder(rel: str):
    return lambda case: (case.tmp / case.fill(rel)).mkdir(parents=True)


PATHS = [
    Attack(  # docs/cache-commands.md: a folder as -o gets stats.png in it
        "plot-o-folder",
        PLOT + ("-o", "{out}"),
        0,
        r"wrote {out}/stats\.png",
        outputs=("out/stats.png",),
        check=lambda case, result: _is_png(case.out / "stats.png"),
        fails_on_main="plot -o DIR is an OSError traceback",
    ),
    Attack(
        "plot-o-txt",
        PLOT + ("-o", "{out}/x.txt"),
        2,
        r"x\.txt",
        fails_on_main="plot -o x.txt is accepted",
    ),
    Attack(
        "plot-o-decoy-notes",
        PLOT + ("-o", "{decoy}/notes.txt"),
        2,
        r"notes\.txt",
        fails_on_main="as plot -o x.txt: a non-PNG name is taken (and the user's file replaced)",
    ),
    Attack("plot-o-empty", PLOT + ("-o", ""), 2, r"-o", fails_on_main="new: plot -o '' is taken"),
    Attack(
        "plot-o-name-too-long",
        PLOT + ("-o", "{out}/" + LONG + ".png"),
        2,
        LONG,
        fails_on_main="names over 255 characters: OSError traceback in plot",
    ),
    Attack(
        "plot-o-missing-folder",
        PLOT + ("-o", "{out}/a/b/s.png"),
        (0, 2),
        r"s\.png",
        outputs=("out",),
    ),
    Attack(
        "preview-o-empty",
        PREVIEW + ("-o", ""),
        2,
        r"-o",
        fails_on_main="preview -o '' writes into the current folder",
    ),
    Attack("preview-o-txt", PREVIEW + ("-o", "{out}/p.txt"), 2, r"PNG|png"),
    Attack(
        "preview-o-name-too-long",
        PREVIEW + ("-o", "{out}/" + LONG + ".png"),
        2,
        LONG,
        fails_on_main="names over 255 characters: OSError traceback in preview",
    ),
    Attack(
        "preview-o-folder-one-frame", PREVIEW + ("-o", "{out}"), (0, 2), r"{out}", outputs=("out",)
    ),
    Attack(
        "preview-frames-into-new-folder",
        PREVIEW + ("--frames", "1:3", "-o", "{out}/seq"),
        0,
        r"wrote 3 images",
        outputs=("out",),
    ),
    Attack(
        "export-usd-is-folder",
        EXPORT + ("--usd", "{out}/x.usdc"),
        2,
        r"x\.usdc",
        setup=folder("out/x.usdc"),
        fails_on_main="export --usd DIR.usdc is an OSError traceback",
    ),
    Attack("export-usd-txt", EXPORT + ("--usd", "{out}/x.txt"), 2, r"x\.txt"),
    Attack(
        "export-usd-name-too-long",
        EXPORT + ("--usd", "{out}/" + LONG + ".usdc"),
        2,
        LONG,
        fails_on_main="names over 255 characters: OSError traceback in export",
    ),
    Attack(
        "export-usd-missing-folder",
        EXPORT + ("--usd", "{out}/a/b/x.usdc"),
        (0, 2),
        r"x\.usdc",
        outputs=("out",),
    ),
]


# ---------------------------------------------------------------------------------------------
# A read-only cache (a tmpfs remounted read-only: root's permissions do not stop root).

RO = mounted(64 * 2**20, read_only=True)
READ_ONLY = "(?i)read-only"


def read_only(label: str, argv, status=2, message=READ_ONLY, outputs=(), fails="") -> Attack:
    return Attack(
        f"read-only-cache-{label}",
        argv,
        status,
        message,
        setup=RO,
        outputs=outputs,
        root=True,
        check=cache_unchanged,
        fails_on_main=fails,
    )


RO_TRACEBACK = "OSError traceback on a read-only cache"
READ_ONLY_CASES = [
    read_only(
        "mesh",
        ("mesh", "{cache}", "--force", "--frames", "2", "--progress", "none"),
        fails=RO_TRACEBACK,
    ),
    read_only("export", EXPORT, fails=RO_TRACEBACK),
    read_only(
        "export-elsewhere",
        EXPORT + ("--usd", "{out}/x.usdc"),
        status=(0, 2),
        outputs=("out",),
        fails="export --usd ELSEWHERE on a read-only cache writes its file, then crashes on "
        "the lock",
    ),
    read_only("preview", PREVIEW, fails=RO_TRACEBACK),
    read_only("preview-elsewhere", PREVIEW + ("-o", "{out}/p.png"), 0, r"wrote", ("out",)),
    read_only("plot", PLOT, fails=RO_TRACEBACK),
    read_only("plot-elsewhere", PLOT + ("-o", "{out}/s.png"), 0, r"wrote", ("out",)),
    read_only("free-all", ("free", "{cache}", "--all"), fails=RO_TRACEBACK),
    read_only("free-meshes", ("free", "{cache}", "--meshes"), fails=RO_TRACEBACK),
    read_only("free-from-frame", ("free", "{cache}", "--from-frame", "2"), fails=RO_TRACEBACK),
    read_only("info", ("info", "{cache}"), 0, r"frames 1-3"),
    read_only(
        "resume",
        ("bake", "{cache}/scene.toml", "--resume", "--frames", "3:3", "--progress", "none"),
        (0, 2),
        r"{cache}",
    ),
]


# ---------------------------------------------------------------------------------------------
# A full disk

DISK_FULL = r"the disk is full"


def full(label: str, argv, rel: str, check=None, outputs=(), fails="") -> Attack:
    return Attack(
        f"full-disk-{label}",
        argv,
        3,
        DISK_FULL,
        setup=full_at(rel),
        outputs=outputs,
        check=check or no_temporaries,
        fails_on_main=fails,
    )


def unchanged_and_clean(case, result) -> None:
    no_temporaries(case, result)
    cache_unchanged(case, result)


FULL = [
    full("plot-default", PLOT, "{cache}/stats.png", unchanged_and_clean),
    full(
        "plot-elsewhere",
        PLOT + ("-o", "{out}/s.png"),
        "{out}/s.png",
        unchanged_and_clean,
        outputs=("out",),
    ),
    full(
        "preview-elsewhere",
        PREVIEW + ("-o", "{out}/p.png"),
        "{out}/p.png",
        unchanged_and_clean,
        outputs=("out",),
    ),
    full("preview-default", PREVIEW, "{cache}/preview/fluid_0003.png", no_temporaries),
    full(
        "mesh-ply",
        ("mesh", "{cache}", "--force", "--frames", "2", "--progress", "none"),
        "{cache}/mesh/fluid_0002.ply",
        no_temporaries,
    ),
    full(
        "free-from-frame-stats",
        ("free", "{cache}", "--from-frame", "3"),
        "{cache}/stats.jsonl",
        no_temporaries,
    ),
]


def whole_then_resumes_bitwise(case, result) -> None:
    """What a full disk leaves: every frame under its final name loads, the checkpoint (if one
    was written) loads, no temporary is left; with room again, --resume ends the bake with the
    frames of an uninterrupted one, bit for bit."""
    no_temporaries(case, result)
    for p in sorted((case.cache / "particles").glob("fluid_*.npz")):
        with np.load(p) as d:
            assert len(d["position"]) == len(d["id"]) > 0, p
    checkpoint = case.cache / "checkpoint" / "state.npz"
    if checkpoint.exists():
        with np.load(checkpoint) as d:
            assert "next_frame" in str(d["meta"]) and len(d["x"]) == len(d["ids"]) > 0
    subprocess.run(["mount", "-o", "remount,size=64m", str(case.cache.parent)], check=True)
    resume = [case.fill(a) for a in BAKE_INTO_CACHE] + ["--resume"]
    assert capilla_main(resume) == 0, resume
    frames_equal_reference(case, result)


# The bake's files go to disk in this order: lock, input/tank.obj, scene.toml, boundary.npz,
# manifest.json, then per frame the particles, stats lines, manifest and checkpoint (its
# temporary beside the old one). Disks of these sizes fill at each of those points in turn.
FILL_POINTS_FAILING = {
    4: "new: a disk full at the writer's name tag (.writing-PID) is an OSError traceback",
    8: "new: a disk full at the first input copy leaves an empty input/ that --resume refuses "
    "as 'not a capilla cache'",
    40: "new: a disk full at a frame's manifest update says neither the frame nor --resume",
    72: "new: as at 40 KiB (the manifest update of frame 2)",
}
BAKE_INTO_CACHE = ("bake", "{scene}", "--cache", "{cache}", "--threads", "1", "--progress", "none")
FULL += [
    Attack(
        f"full-disk-bake-on-a-{kib}k-tmpfs",
        BAKE_INTO_CACHE,
        3,
        DISK_FULL + r".*--resume",
        cache=None,
        setup=mounted(kib * 1024),
        root=True,
        check=whole_then_resumes_bitwise,
        fails_on_main=FILL_POINTS_FAILING.get(kib, ""),
    )
    for kib in range(4, 88, 4)  # 4 KiB pages; at 96 KiB and more the bake fits
]


# ---------------------------------------------------------------------------------------------
# What the cache's own commands write into it is the cache's


def cache_gone(case, result) -> None:
    assert not case.cache.exists(), sorted(p.name for p in case.cache.iterdir())


def killed_temporary(rel: str, size: int):
    """A setup that leaves REL.tmp-PID of `size` bytes, as a writer killed mid-write would
    (PID: a process that has ended)."""

    def setup(case) -> None:
        write(f"{rel}.tmp-{dead_pid()}", b"\0" * size)(case)

    return setup


def users_file_kept(case, result) -> None:
    assert (case.cache / "notes.txt").read_text() == "mine"
    assert [p.name for p in case.cache.iterdir()] == ["notes.txt"], list(case.cache.iterdir())


FREE_ALL = ("free", "{cache}", "--all")
OWN = [
    Attack(
        "demo-twice-preview-written-into-cache",
        FREE_ALL,
        0,
        r"removed {cache}",
        setup=run_first(
            "preview", "{cache}", "--frame", "3", *SMALL, "-o", "{cache}/preview_0003.png"
        ),
        check=cache_gone,
        fails_on_main="free --all keeps a preview that `capilla preview -o` wrote into the cache "
        "(make demo a second time exits 2)",
    ),
    Attack(
        "free-all-after-default-preview",
        FREE_ALL,
        0,
        r"removed {cache}",
        setup=run_first("preview", "{cache}", *SMALL),
        check=cache_gone,
    ),
    Attack(
        "free-all-after-preview-sequence",
        FREE_ALL,
        0,
        r"removed {cache}",
        setup=run_first("preview", "{cache}", "--frames", "1:3", *SMALL),
        check=cache_gone,
    ),
    Attack(
        "free-all-after-default-plot",
        FREE_ALL,
        0,
        r"removed {cache}",
        setup=run_first("plot", "{cache}", "--size", "160x100"),
        check=cache_gone,
    ),
    Attack(
        "free-all-after-per-frame-export",
        FREE_ALL,
        0,
        r"removed {cache}",
        setup=run_first("export", "{cache}", "--per-frame", "--progress", "none"),
        check=cache_gone,
    ),
    Attack(
        "free-all-keeps-the-users-file",
        FREE_ALL,
        0,
        r"the folder stays.*notes\.txt",
        setup=write("{cache}/notes.txt", "mine"),
        check=users_file_kept,
    ),
    Attack(
        "export-cleans-a-killed-exports-temporary",
        EXPORT,
        0,
        r"wrote {cache}/fluid\.usdc",
        setup=killed_temporary("{cache}/fluid.usdc", 2**21),
        check=no_temporaries,
        fails_on_main="a killed export leaves a 2 MB .tmp-PID layer that nothing cleans",
    ),
    Attack(
        "export-per-frame-cleans-a-killed-layer",
        EXPORT + ("--per-frame",),
        0,
        r"wrote {cache}/fluid\.usdc",
        setup=killed_temporary("{cache}/fluid_frames/fluid_0002.usdc", 4096),
        check=no_temporaries,
        fails_on_main="as for the stage: a killed export's layer temporary stays",
    ),
]

# stdout a pipe whose reader has quit (`capilla info --json | head -c 1`): the command may stop
# early, quietly, but its work is done or not begun, and no traceback shows on the terminal.
GONE_READER = r"^$|[Pp]ipe"
CLOSED_PIPE_STATUSES = (0, 1, 2, 120, 141)
PIPES = [
    Attack(
        f"stdout-closed-{label}",
        argv,
        CLOSED_PIPE_STATUSES,
        GONE_READER,
        process=True,
        stdout_closed=True,
        check=check,
        fails_on_main=fails,
        slow=label.startswith("scene-"),  # info's cause again: the fast tier keeps info's
    )
    for label, argv, check, fails in [
        ("info", ("info", "{cache}"), None, "new: BrokenPipeError traceback"),
        ("info-json", ("info", "{cache}", "--json"), None, "new: BrokenPipeError traceback"),
        ("scene-schema", ("scene-schema",), None, "new: BrokenPipeError traceback"),
        ("scene-docs", ("scene-docs",), None, "new: BrokenPipeError traceback"),
        (
            "free-meshes",
            ("free", "{cache}", "--meshes"),
            lambda case, result: _freed_meshes(case),
            "new: BrokenPipeError traceback after the files went",
        ),
    ]
]


def _freed_meshes(case) -> None:
    """free's summary met the closed pipe after the work: the meshes and their record are gone
    together (the manifest does not list meshes that are not there)."""
    import json

    doc = json.loads((case.cache / "manifest.json").read_text())
    assert not (case.cache / "mesh").exists() and not doc.get("meshing"), doc.get("meshing")


TABLE = PATHS + READ_ONLY_CASES + FULL + OWN + PIPES


@pytest.mark.parametrize("attack", params(TABLE))
def test_outputs(attack, tmp_path, baked, capsys):  # noqa: F811 - the fixture
    run_attack(attack, tmp_path, baked, capsys)
