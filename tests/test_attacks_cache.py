"""Attacks through a damaged cache: particle files that claim a trillion rows, are FIFOs or
/dev/zero, manifests nested thousands deep or holding a frame range of two billion, records
with keys that are not frames, checkpoints that do not fit the scene, locks that are not what
they claim, a frame whose VDB and mesh come from two meshings.

Deeper runs elsewhere: tests/test_damaged_cache.py (every cache file truncated, random or empty,
under every command), tests/test_cache_commands.py (info's report of disagreements).
"""

from __future__ import annotations

import io
import json
import shutil
import zipfile

import numpy as np
import pytest
from attacks import (
    SILENT,
    Attack,
    baked,  # noqa: F401 - the session's cache, a fixture
    cache_unchanged_but,
    capilla_main,
    dead_pid,
    edit_manifest,
    fifo,
    frames_equal_reference,
    live_holder,
    params,
    run_attack,
    run_first,
    steps,
    symlink,
    write,
)

GIB = 2**30
DEEP = 3000
PREVIEW = ("preview", "{cache}", "--frame", "2", "--size", "64x36", "-o", "{out}/p.png")
EXPORT = ("export", "{cache}", "--usd", "{out}/x.usdc", "--progress", "none")
MESH2 = ("mesh", "{cache}", "--frames", "2", "--force", "--progress", "none")
RESUME = ("bake", "{cache}/scene.toml", "--resume", "--threads", "1", "--progress", "none")
FRAME2 = "particles/fluid_0002.npz"


def npy(shape: tuple, descr: str, payload: bytes) -> bytes:
    buf = io.BytesIO()
    header = {"descr": descr, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_2_0(buf, header)
    return buf.getvalue() + payload


def claims_rows(rows: int):
    """A setup that rewrites frame 2's archive so that each array's header claims `rows` rows
    (the data stays the few hundred bytes it was)."""

    def setup(case) -> None:
        path = case.cache / FRAME2
        with np.load(path) as d:
            arrays = {k: d[k] for k in d.files}
        with zipfile.ZipFile(path, "w") as z:
            for name, a in arrays.items():
                shape = (rows, *a.shape[1:])
                z.writestr(f"{name}.npy", npy(shape, a.dtype.str, a.tobytes()))

    return setup


def frame2(**arrays):
    """A setup that writes frame 2 with these arrays in place of the baked ones."""

    def setup(case) -> None:
        path = case.cache / FRAME2
        with np.load(path) as d:
            doc = {k: d[k] for k in d.files}
        doc.update(arrays)
        buf = io.BytesIO()
        np.savez(buf, **doc)
        path.write_bytes(buf.getvalue())

    return setup


PARTICLES = [
    Attack(
        f"particles-claim-1e12-rows-{what}",
        argv,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=claims_rows(10**12),
        outputs=("out",),
        fails_on_main=fails,
    )
    for what, argv, fails in [
        ("mesh", MESH2, "a particle file whose header claims 1e12 rows: MemoryError in mesh"),
        ("preview", PREVIEW, "as in mesh: the header's 1e12 rows are allocated"),
        ("export", EXPORT, "as in mesh: the header's 1e12 rows are allocated"),
    ]
]
PARTICLES += [
    Attack(
        "particles-pickled-object-array",
        PREVIEW,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=frame2(id=np.array([object()] * 3, dtype=object)),
    ),
    Attack(
        "particles-nan-positions-mesh",
        MESH2,
        2,
        r"{cache}/particles/fluid_0002\.npz.*non-finite",
        setup=frame2(position=np.full((150, 3), np.nan, np.float32)),
    ),
    Attack(
        "particles-mismatched-shapes",
        PREVIEW,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=frame2(position=np.zeros((7, 3), np.float32)),
    ),
    Attack(
        "particles-file-is-folder",
        PREVIEW,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=steps(
            lambda case: (case.cache / FRAME2).unlink(),
            lambda case: (case.cache / FRAME2 / "x").mkdir(parents=True),
        ),
    ),
    Attack(
        "particles-file-is-fifo",
        PREVIEW,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=fifo("cache/" + FRAME2),
        process=True,
        timeout=10,
        fails_on_main="new: a FIFO as a particle file hangs preview (np.load opens it)",
        outputs=("out",),
    ),
    Attack(
        "particles-file-is-dev-zero",
        EXPORT,
        2,
        r"{cache}/particles/fluid_0002\.npz",
        setup=symlink("cache/" + FRAME2, "/dev/zero"),
        process=True,
        memory=2 * GIB,
        timeout=30,
        outputs=("out",),
        slow=True,
    ),
]


# ---------------------------------------------------------------------------------------------
# The manifest


def manifest_key(key: str, value):
    def change(doc: dict) -> None:
        doc[key] = value

    return edit_manifest(change)


def nested_json(depth: int) -> str:
    return "[" * depth + "]" * depth


INFO = ("info", "{cache}")
MANIFEST = [
    Attack(
        f"manifest-{label}-info",
        INFO,
        2,
        r"{cache}/manifest\.json: " + needle,
        setup=setup,
    )
    for label, setup, needle in [
        ("fps-string", manifest_key("fps", "24"), "fps"),
        ("fps-nan", manifest_key("fps", float("nan")), "fps"),
        ("fps-negative", manifest_key("fps", -24), "fps"),
        ("radius-zero", manifest_key("particle_radius", 0), "particle_radius"),
        ("frames-one-number", manifest_key("frames", [3]), "frames"),
        ("frames-words", manifest_key("frames", [1, "x"]), "frames"),
        ("complete-a-string", manifest_key("complete", "yes"), "complete"),
        ("frame-stats-key-words", manifest_key("frame_stats", {"abc": {}}), "frame_stats"),
        ("meshing-frames-a-list", manifest_key("meshing", {"frames": [1]}), "meshing"),
        ("other-format", manifest_key("format", "blender-cache"), "not a capilla cache"),
        ("a-list", write("cache/manifest.json", "[1, 2]"), "not a capilla cache"),
        ("empty", write("cache/manifest.json", ""), "unreadable manifest"),
        ("binary", write("cache/manifest.json", bytes(range(256))), "unreadable manifest"),
    ]
]
MANIFEST += [
    Attack(
        "manifest-nested-3000-info",
        INFO,
        2,
        r"{cache}/manifest\.json: ",
        setup=write(
            "cache/manifest.json", '{"format": "capilla-cache", "x": ' + nested_json(DEEP) + "}"
        ),
        fails_on_main="RecursionError on JSON nested 3,000 deep (the manifest)",
    ),
    Attack(
        "manifest-is-folder-info",
        INFO,
        2,
        r"{cache}",
        setup=steps(
            lambda case: (case.cache / "manifest.json").unlink(),
            lambda case: (case.cache / "manifest.json").mkdir(),
        ),
    ),
    # Past baker/limits.py MAX_FRAME: no bake writes it, so the manifest's check refuses it.
    Attack(
        "manifest-frames-2e9-info",
        INFO,
        2,
        r"{cache}/manifest\.json: frames \[1, 2000000000\]: .*1048574",
        setup=manifest_key("frames", [1, 2_000_000_000]),
        timeout=5,
        fails_on_main="info enumerates the missing frames of frames = [1, 2000000000] (minutes)",
    ),
    Attack(
        "manifest-frames-2e9-info-json",
        ("info", "{cache}", "--json"),
        2,
        r"{cache}/manifest\.json: frames \[1, 2000000000\]: .*1048574",
        setup=manifest_key("frames", [1, 2_000_000_000]),
        timeout=5,
        fails_on_main="as info: the missing frames of [1, 2000000000] are listed one by one",
    ),
    Attack(
        "manifest-meshing-key-words-free-from-frame",
        ("free", "{cache}", "--from-frame", "2"),
        2,
        r"{cache}/manifest\.json: meshing",
        setup=edit_manifest(lambda d: d["meshing"]["frames"].update({"abc": {}})),
        check=cache_unchanged_but("manifest.json"),
        fails_on_main="a non-numeric key in the meshing record: free deletes files, then crashes",
    ),
    Attack(
        "manifest-meshing-key-words-info",
        INFO,
        2,
        r"{cache}/manifest\.json: meshing",
        setup=edit_manifest(lambda d: d["meshing"]["frames"].update({"abc": {}})),
        fails_on_main="as free: a non-numeric meshing key is not refused when the manifest is read",
    ),
    Attack(
        "manifest-lone-surrogate-name-info",
        INFO,
        2,
        r"{cache}/manifest\.json: scene_name: holds a lone surrogate",
        setup=lambda case: (case.cache / "manifest.json").write_text(
            (case.cache / "manifest.json")
            .read_text()
            .replace('"scene_name": "attack"', '"scene_name": "a\\udcffb"')
        ),
        fails_on_main="lone surrogates in names: info prints the name and the encoder raises",
    ),
    Attack(
        "manifest-unknown-keys-kept",
        INFO,
        0,
        r"frames 1-3",
        setup=manifest_key("from_the_future", {"x": 1}),
    ),
    Attack(
        "stats-nested-3000-plot",
        ("plot", "{cache}", "--size", "160x100", "-o", "{out}/s.png"),
        2,
        r"{cache}/stats\.jsonl",
        setup=lambda case: (case.cache / "stats.jsonl").write_text(
            '{"frame": 1, "x": ' + nested_json(DEEP) + "}\n"
        ),
        fails_on_main="RecursionError on JSON nested 3,000 deep (a step line)",
    ),
    Attack(
        "stats-line-not-a-record-plot",
        ("plot", "{cache}", "--size", "160x100", "-o", "{out}/s.png"),
        2,
        r"{cache}/stats\.jsonl, line 1",
        setup=write("cache/stats.jsonl", '"just a string"\n{"frame": 1}\n'),
    ),
]


# ---------------------------------------------------------------------------------------------
# Checkpoints and resumes (on the partial cache: frames 1-2, checkpoint at frame 3)


def checkpoint_with(**changes):
    """A setup that rewrites the checkpoint's arrays; `meta` (a dict) updates its meta."""

    def setup(case) -> None:
        path = case.cache / "checkpoint" / "state.npz"
        with np.load(path) as d:
            doc = {k: d[k] for k in d.files}
        meta = json.loads(str(doc["meta"]))
        meta.update(changes.pop("meta", {}))
        for k in changes.pop("drop", ()):
            meta.pop(k)
        doc.update(changes, meta=np.array(json.dumps(meta)))
        buf = io.BytesIO()
        np.savez(buf, **doc)
        path.write_bytes(buf.getvalue())

    return setup


def _checkpoint_meta_text(case, text: str) -> None:
    """The checkpoint with its meta array replaced by `text` (JSON or not)."""
    path = case.cache / "checkpoint" / "state.npz"
    with np.load(path) as d:
        doc = {k: d[k] for k in d.files}
    doc["meta"] = np.array(text)
    buf = io.BytesIO()
    np.savez(buf, **doc)
    path.write_bytes(buf.getvalue())


CHECKPOINT = "{cache}/checkpoint/state\\.npz"
RESUMES = [
    Attack(
        "resume-partial-is-bitwise",
        RESUME,
        0,
        SILENT,
        cache="partial",
        check=frames_equal_reference,
    ),
    Attack(
        "resume-checkpoint-next-frame-words",
        RESUME,
        2,
        CHECKPOINT,
        cache="partial",
        setup=checkpoint_with(meta={"next_frame": "three"}),
    ),
    Attack(
        "resume-checkpoint-meta-lacks-time",
        RESUME,
        2,
        CHECKPOINT + ".*lacks",
        cache="partial",
        setup=checkpoint_with(drop=("t",)),
    ),
    Attack(
        "resume-checkpoint-meta-nested-3000",
        RESUME,
        2,
        CHECKPOINT + ".*nested too deeply",
        cache="partial",
        setup=lambda case: _checkpoint_meta_text(
            case, '{"next_frame": 3, "x": ' + nested_json(DEEP) + "}"
        ),
        fails_on_main="new: RecursionError on a checkpoint's meta nested 3,000 deep",
    ),
    Attack(
        "resume-checkpoint-time-words",
        RESUME,
        2,
        CHECKPOINT + ".*meta",
        cache="partial",
        setup=checkpoint_with(meta={"t": "soon"}),
        fails_on_main="new: a checkpoint's t that is not a number reaches the step (TypeError)",
    ),
    Attack(
        "resume-checkpoint-emitted-an-extra-emitter",
        RESUME,
        2,
        CHECKPOINT + ".*emitted",
        cache="partial",
        setup=checkpoint_with(meta={"emitted": [4]}),
        fails_on_main="new: a layer count for an emitter the scene lacks (zip's ValueError)",
    ),
    Attack(
        "resume-checkpoint-positions-2d",
        RESUME,
        2,
        CHECKPOINT,
        cache="partial",
        setup=checkpoint_with(x=np.zeros((4, 2))),
        process=True,  # the kernels read past the arrays' ends: a segfault here, not an error
        fails_on_main="new: a checkpoint whose arrays do not fit together reaches the kernels "
        "(segmentation fault)",
        slow=True,
    ),
    Attack(
        "resume-checkpoint-truncated",
        RESUME,
        2,
        CHECKPOINT,
        cache="partial",
        setup=lambda case: (case.cache / "checkpoint/state.npz").write_bytes(
            (case.cache / "checkpoint/state.npz").read_bytes()[:999]
        ),
    ),
    Attack(
        "resume-scene-edited",
        ("bake", "{scene}", "--cache", "{cache}", "--resume", "--threads", "1"),
        2,
        r"scene changed.*fluid\.viscosity",
        cache="partial",
        setup=lambda case: case.scene.write_text(
            case.scene.read_text().replace(
                "particle_radius = 0.025", "particle_radius = 0.025\nviscosity = 0.02"
            )
        ),
        check=cache_unchanged_but(),
    ),
    Attack(
        "resume-after-free-with-scene-edited",
        (
            "bake",
            "{scene}",
            "--cache",
            "{cache}",
            "--resume",
            "--frames",
            "1:1",
            "--set",
            "fluid.viscosity=0.02",
        ),
        2,
        r"fluid\.viscosity",
        setup=run_first("free", "{cache}", "--from-frame", "3"),
        check=lambda case, result: _frames_kept(case, (1, 2)),
        fails_on_main="a resume whose checkpoint was freed rebakes with the edited scene over "
        "the old frames (mixes two simulations)",
    ),
    Attack(
        "resume-cache-scene-damaged",
        RESUME,
        2,
        r"{cache}/scene\.toml: TOML syntax error",
        cache="partial",
        setup=write("{cache}/scene.toml", "[scene\n"),
    ),
    Attack(
        "resume-stats-symlinked-to-decoy",
        RESUME,
        (0, 2),
        SILENT + "|{cache}",
        cache="partial",
        setup=symlink("cache/stats.jsonl", "{decoy}/stats.jsonl"),
    ),
]


def _frames_kept(case, frames) -> None:
    for f in frames:
        name = f"particles/fluid_{f:04d}.npz"
        assert (case.cache / name).read_bytes() == (case.reference / name).read_bytes(), name


# ---------------------------------------------------------------------------------------------
# Locks

LOCKS = [
    Attack(
        "lock-garbage-resume",
        RESUME,
        0,
        r"taking over the lock",
        setup=write("{cache}/lock", "not a pid"),
    ),
    Attack(
        "lock-dead-process-resume",
        RESUME,
        0,
        r"taking over the lock .* left by dead process \d+",
        setup=lambda case: (case.cache / "lock").write_text(str(dead_pid())),
    ),
    Attack(
        "lock-live-process-resume",
        RESUME,
        2,
        r"{cache}: the cache is being baked by process {holder}",
        setup=live_holder(),
        check=cache_unchanged_but("lock"),
    ),
    Attack(
        "lock-live-process-free-all",
        ("free", "{cache}", "--all"),
        2,
        r"being baked by process {holder}",
        setup=live_holder(),
        check=cache_unchanged_but("lock"),
    ),
    Attack(
        "lock-live-process-free-from-frame",
        ("free", "{cache}", "--from-frame", "2"),
        2,
        r"being baked by process {holder}",
        setup=live_holder(),
        check=cache_unchanged_but("lock"),
    ),
    Attack(
        "lock-is-folder-resume",
        RESUME,
        (0, 2),
        r"{cache}/lock",
        setup=lambda case: (case.cache / "lock").mkdir(),
        fails_on_main="new: a folder named lock: the take-over unlinks it (IsADirectoryError)",
    ),
    Attack(
        "manifest-lock-is-folder-free-meshes",
        ("free", "{cache}", "--meshes"),
        2,
        r"{cache}/\.manifest\.lock",
        setup=steps(
            lambda case: (case.cache / ".manifest.lock").unlink(),
            lambda case: (case.cache / ".manifest.lock").mkdir(),
        ),
        check=cache_unchanged_but(".manifest.lock"),
        fails_on_main="new: a folder named .manifest.lock: free deletes the meshes, then the "
        "manifest update raises IsADirectoryError",
    ),
]


# ---------------------------------------------------------------------------------------------
# A frame whose two outputs come from two meshings: the VDB of a coarser re-meshing (renamed
# in before a crash) beside the mesh and record of the first.


def mixed_meshing(case) -> None:
    scratch = case.tmp / "scratch"
    shutil.copytree(case.cache, scratch)
    argv = ["mesh", str(scratch), "--frames", "2", "--voxel-size", "0.025", "--force"]
    assert capilla_main([*argv, "--progress", "none"]) == 0
    shutil.copyfile(scratch / "surface/fluid_0002.vdb", case.cache / "surface/fluid_0002.vdb")
    shutil.rmtree(scratch)


def vdb_voxel_size(path) -> float:
    from meshing import vdb

    meta = vdb.openvdb().readAllGridMetadata(str(path))
    return float(next(g for g in meta if g.name == "surface")["voxel_size"])


def frame2_meshed_whole(case, result) -> None:
    want = vdb_voxel_size(case.reference / "surface/fluid_0001.vdb")
    got = vdb_voxel_size(case.cache / "surface/fluid_0002.vdb")
    assert got == want, f"frame 2's VDB has voxel size {got}, its mesh and record {want}"


MESHING = [
    Attack(
        "mesh-after-crash-between-vdb-and-ply",
        ("mesh", "{cache}", "--progress", "none"),
        0,
        r"meshed 1 frame\(s\), skipped 2",
        setup=mixed_meshing,
        check=frame2_meshed_whole,
        fails_on_main="a VDB of one voxel size beside a mesh of another: re-meshing skips it",
    ),
]

TABLE = PARTICLES + MANIFEST + RESUMES + LOCKS + MESHING


@pytest.mark.parametrize("attack", params(TABLE))
def test_cache(attack, tmp_path, baked, capsys):  # noqa: F811 - the fixture
    run_attack(attack, tmp_path, baked, capsys)
