"""Attacks through paths: scene files whose mesh paths and cache folder point outside, symlinks
planted in a cache (into the decoy, in place of its folders and files), manifest records that
name files outside the cache. Nothing outside the cache may be removed or written.

Deeper runs elsewhere: tests/test_cache_safety.py (a folder of the user's as the cache, a foreign
file in every folder of the cache), tests/test_bake_cli.py (bad mesh paths, an unwritable cache).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from attacks import (
    SILENT,
    Attack,
    baked,  # noqa: F401 - the session's cache, a fixture
    edit_manifest,
    fifo,
    params,
    run_attack,
    scene_with,
    steps,
    symlink,
    write,
)

BAKE = ("bake", "{scene}", "--cache", "{tmp}/new", "--progress", "none")
TANK = 'path = "meshes/tank.obj"'
LONG = "n" * 300  # longer than a file name may be (255 bytes)
# Not a mesh in any format; trimesh's own reason once named a text-encoding module it lacked.
GARBAGE = np.random.default_rng(0).bytes(3000)


def mesh_path(path: str):
    return scene_with((TANK, f'path = "{path}"'))


def cache_key(value: str):
    return scene_with(("[fluid]", f'[output]\ncache = "{value}"\n\n[fluid]'))


SCENE_PATHS = [
    Attack(
        "scene-mesh-path-into-decoy-text",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*notes\.txt",
        setup=mesh_path("../decoy/notes.txt"),
    ),
    Attack(
        "scene-mesh-path-absolute-decoy",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*{decoy}/tank\.obj",
        setup=mesh_path("{decoy}/tank.obj"),
    ),
    Attack(
        "scene-mesh-path-is-decoy-folder",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*is a folder",
        setup=mesh_path("../decoy"),
    ),
    Attack(
        "scene-mesh-path-dangling-symlink",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*gone\.obj",
        setup=steps(mesh_path("link.obj"), symlink("project/link.obj", "{decoy}/gone.obj")),
    ),
    Attack(
        "scene-mesh-path-symlink-loop",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*loop\.obj",
        setup=steps(mesh_path("loop.obj"), symlink("project/loop.obj", "{project}/loop.obj")),
        fails_on_main="new: a symlink loop as a mesh path is a RuntimeError of Path.resolve",
    ),
    Attack(
        "scene-mesh-path-symlink-to-decoy-text",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: ",
        setup=steps(mesh_path("link.obj"), symlink("project/link.obj", "{decoy}/notes.txt")),
    ),
    Attack(
        "scene-mesh-path-nul-byte",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: ",
        setup=mesh_path("tank\\u0000.obj"),
        fails_on_main="new: a NUL in a mesh path is a ValueError from os.stat (traceback)",
    ),
    Attack(
        "scene-mesh-path-name-too-long",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: ",
        setup=mesh_path(f"{LONG}.obj"),
        fails_on_main="names over 255 characters: ENAMETOOLONG from is_dir (traceback)",
    ),
    Attack(
        "scene-mesh-path-fifo",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*pipe\.obj",
        forbid="not found",
        setup=steps(mesh_path("../decoy/pipe.obj"), fifo("decoy/pipe.obj")),
        process=True,
        timeout=60,
        fails_on_main="a FIFO as a mesh path says 'mesh file not found'",
    ),
    Attack(
        "scene-mesh-path-dev-zero",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*/dev/zero",
        forbid="not found",
        setup=mesh_path("/dev/zero"),
        process=True,
        memory=2**31,
        timeout=60,
        fails_on_main="/dev/zero as a mesh path says 'mesh file not found'",
    ),
    Attack(
        "scene-mesh-path-no-extension",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*tank",
        forbid=r"mesh mesh|file_type",
        setup=steps(
            mesh_path("meshes/tank"),
            lambda case: (case.project / "meshes/tank").write_bytes(
                (case.project / "meshes/tank.obj").read_bytes()
            ),
        ),
        fails_on_main="a mesh path without an extension gives 'mesh mesh ... file_type'",
    ),
    Attack(
        "scene-mesh-garbage-stl",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*garbage\.stl",
        forbid=r"No module named",
        setup=steps(mesh_path("garbage.stl"), write("project/garbage.stl", GARBAGE)),
    ),
    Attack(
        "scene-mesh-garbage-obj",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*garbage\.obj",
        forbid=r"No module named",
        setup=steps(mesh_path("garbage.obj"), write("project/garbage.obj", GARBAGE)),
    ),
    Attack(
        "scene-mesh-ply-claims-1e11-vertices",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: .*huge\.ply",
        setup=steps(
            mesh_path("huge.ply"),
            write(
                "project/huge.ply",
                b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000000\n"
                b"property float x\nproperty float y\nproperty float z\nend_header\n" + GARBAGE,
            ),
        ),
    ),
    Attack(
        "scene-mesh-path-empty",
        BAKE,
        2,
        r"{scene}: boundary\[0\]\.path: ",
        setup=mesh_path(""),
    ),
    Attack(
        "scene-cache-key-is-decoy",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{project}/\.\./decoy/manifest\.json: not a capilla cache",
        setup=cache_key("../decoy"),
    ),
    Attack(
        "scene-cache-key-absolute-decoy",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{decoy}/manifest\.json: not a capilla cache",
        setup=cache_key("{decoy}"),
    ),
    Attack(
        "scene-cache-key-is-decoy-file",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{scene}: output\.cache: .*notes\.txt is a file, not a folder",
        setup=cache_key("../decoy/notes.txt"),
    ),
    Attack(
        "scene-cache-key-is-dev-null",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{scene}: output\.cache: /dev/null is a file, not a folder",
        setup=cache_key("/dev/null"),
    ),
    Attack(
        "scene-cache-key-empty-is-project",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{scene}: output\.cache: .*not a capilla cache.*meshes/tank\.obj",
        setup=cache_key(""),
    ),
    Attack(
        "scene-cache-key-dot-is-project",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{scene}: output\.cache: .*not a capilla cache",
        setup=cache_key("."),
    ),
    Attack(
        "scene-cache-key-name-too-long",
        BAKE[:2] + ("--progress", "none"),
        2,
        r"{scene}: output\.cache: the name 'n+'\.\.\. .*longer than the 255 bytes",
        setup=cache_key(LONG),
        fails_on_main="names over 255 characters: ENAMETOOLONG from Cache.is_cache",
    ),
    Attack(
        "bake-cache-option-symlink-to-decoy",
        ("bake", "{scene}", "--cache", "{out}/link", "--progress", "none"),
        2,
        r"{out}/link/manifest\.json: not a capilla cache",
        setup=symlink("out/link", "{decoy}"),
    ),
    Attack(
        "bake-cache-option-empty",
        ("bake", "{scene}", "--cache", "", "--progress", "none"),
        2,
        r"--cache: '': an empty path",
        fails_on_main="new: bake --cache '' bakes into the current folder (as preview -o '')",
    ),
    Attack(  # what a full disk at the first mesh copy leaves: the folder is the format's
        "bake-into-folder-with-an-empty-input-folder",
        BAKE,
        0,
        SILENT,
        cache=None,
        setup=lambda case: (case.tmp / "new" / "input").mkdir(parents=True),
        outputs=("new",),
        fails_on_main="new: an empty input/ is 'not a capilla cache' (a full disk's resume)",
    ),
    Attack(
        "bake-cache-option-decoy-subfolder",
        ("bake", "{scene}", "--cache", "{decoy}/sub", "--progress", "none"),
        2,
        r"not a capilla cache.*keep\.txt",
    ),
    Attack(
        "bake-resume-into-decoy",
        ("bake", "{scene}", "--cache", "{decoy}", "--resume", "--progress", "none"),
        2,
        r"{decoy}/manifest\.json: not a capilla cache",
    ),
    Attack(
        "resume-cache-scene-points-into-decoy",
        ("bake", "{cache}/scene.toml", "--resume", "--progress", "none"),
        2,
        r"{cache}/scene\.toml: .*(boundary\[0\]\.path|scene changed)",
        setup=lambda case: (case.cache / "scene.toml").write_text(
            (case.cache / "scene.toml").read_text().replace("input/tank.obj", "../decoy/notes.txt")
        ),
    ),
    Attack(
        "resume-input-copy-symlinked-to-decoy",
        ("bake", "{cache}/scene.toml", "--resume", "--frames", "3:3", "--progress", "none"),
        (0, 2),
        r"complete|tank\.obj",
        setup=symlink("cache/input/tank.obj", "{decoy}/tank.obj"),
    ),
]


# free through symlinks: each of the cache's folders (and some files) replaced by a link into
# the decoy, which holds files of the very names free removes. Free removes the link or leaves it
# (and may refuse, exit 2), never what it points at.
FREE_MODES = {"all": ("--all",), "meshes": ("--meshes",), "from-frame": ("--from-frame", "1")}
FOLDERS = ("particles", "mesh", "surface", "checkpoint", "input")
# --from-frame lists the frames of particles/, mesh/ and surface/ through the link.
FROM_FRAME_FOLLOWS = {"particles", "mesh", "surface"}


def _free_symlink(folder: str, mode: str) -> Attack:
    fails = ""
    if mode == "from-frame" and folder in FROM_FRAME_FOLLOWS:
        fails = f"free --from-frame deletes the decoy's fluid_* files through a symlinked {folder}/"
    return Attack(
        f"free-symlink-{folder}-{mode}",
        ("free", "{cache}", *FREE_MODES[mode]),
        (0, 2),
        r"{cache}",
        setup=symlink(f"cache/{folder}", "{decoy}"),
        fails_on_main=fails,
    )


FREE_SYMLINKS = [_free_symlink(f, m) for f in FOLDERS for m in FREE_MODES]
FREE_SYMLINKS += [
    Attack(
        f"free-symlink-frame-file-{mode}",
        ("free", "{cache}", *FREE_MODES[mode]),
        (0, 2),
        r"{cache}",
        setup=steps(
            symlink("cache/mesh/fluid_0002.ply", "{decoy}/fluid_0002.ply"),
            symlink("cache/particles/fluid_0002.npz", "{decoy}/fluid_0002.npz"),
            symlink("cache/surface/fluid_0002.vdb", "{decoy}/fluid_0002.vdb"),
        ),
    )
    for mode in FREE_MODES
]
FREE_SYMLINKS += [
    Attack(
        "free-symlink-preview-folder-all",
        ("free", "{cache}", "--all"),
        (0, 2),
        r"{cache}",
        setup=symlink("cache/preview", "{decoy}"),
    ),
    Attack(
        "free-symlink-lock-file",
        ("free", "{cache}", "--all"),
        (0, 2),
        r"{cache}",
        setup=symlink("cache/lock", "{decoy}/notes.txt"),
    ),
    Attack(
        "free-symlink-manifest-lock",
        ("free", "{cache}", "--meshes"),
        (0, 2),
        r"{cache}",
        setup=symlink("cache/.manifest.lock", "{decoy}/notes.txt"),
    ),
    Attack(
        "free-symlink-stats-from-frame",
        ("free", "{cache}", "--from-frame", "2"),
        (0, 2),
        r"{cache}",
        setup=symlink("cache/stats.jsonl", "{decoy}/stats.jsonl"),
    ),
    Attack(
        "free-symlink-manifest-to-decoy-copy",
        ("free", "{cache}", "--meshes"),
        (0, 2),
        r"{cache}",
        setup=steps(
            lambda case: (case.out / "m.json").write_bytes(
                (case.cache / "manifest.json").read_bytes()
            ),
            symlink("cache/manifest.json", "{out}/m.json"),
        ),
    ),
    Attack(
        "free-from-frame-folder-named-like-a-frame",
        ("free", "{cache}", "--from-frame", "2"),
        (0, 2),
        # free names what it kept relative to the cache it names first; the folder is no frame
        r"in {cache}: .*frames left: 1\n.*left alone: particles/fluid_0004\.npz \(not a file",
        setup=lambda case: (case.cache / "particles" / "fluid_0004.npz").mkdir(),
        check=lambda case, result: _kept_folder(case.cache / "particles" / "fluid_0004.npz"),
        fails_on_main="new: a folder named like a frame file: free --from-frame unlinks it "
        "(IsADirectoryError)",
    ),
    Attack(
        "free-all-cache-is-the-working-folder",
        ("free", ".", "--all"),
        0,
        r"removed",
        setup=lambda case: os.chdir(case.cache),
    ),
    Attack(
        "free-cache-is-symlink-to-decoy",
        ("free", "{out}/link", "--all"),
        2,
        r"{out}/link.*not a capilla cache",
        setup=symlink("out/link", "{decoy}"),
    ),
    Attack(
        "free-decoy-folder-itself",
        ("free", "{decoy}", "--all"),
        2,
        r"{decoy}/manifest\.json: not a capilla cache",
    ),
]


def _kept_folder(path) -> None:
    assert path.is_dir() and not path.is_symlink(), f"{path} is gone"


# Records in the manifest that name files outside the cache: free must keep them.
def _export_record(**record):
    def change(doc: dict) -> None:
        doc["export"] = {**(doc.get("export") or {}), **record}

    return edit_manifest(change)


def _boundary_path(path: str):
    def change(doc: dict) -> None:
        doc["scene"]["boundary"][0]["path"] = path

    return edit_manifest(change)


RECORDS = [
    Attack(
        f"free-export-record-usd-outside-{mode}",
        ("free", "{cache}", *FREE_MODES[mode]),
        (0, 2),
        r"{cache}",
        setup=_export_record(usd="../decoy/fluid.usdc"),
    )
    for mode in FREE_MODES
]
RECORDS += [
    Attack(
        "free-export-record-layers-folder-outside",
        ("free", "{cache}", "--all"),
        (0, 2),
        r"{cache}",
        setup=_export_record(layers_folder="../decoy"),
    ),
    Attack(
        "free-export-record-absolute-decoy",
        ("free", "{cache}", "--meshes"),
        (0, 2),
        r"{cache}",
        setup=_export_record(usd="{decoy}/fluid.usdc", topology="/{decoy}/notes.txt"),
    ),
    Attack(
        "free-input-record-climbs-out",
        ("free", "{cache}", "--all"),
        (0, 2),
        r"{cache}",
        setup=_boundary_path("input/../../decoy/tank.obj"),
    ),
    Attack(
        "export-collider-path-into-decoy",
        ("export", "{cache}", "--usd", "{out}/x.usdc", "--progress", "none"),
        (0, 2),
        r"wrote|tank",
        setup=_boundary_path("../decoy/notes.txt"),
        outputs=("out",),
    ),
    Attack(
        "export-collider-path-is-fifo",
        ("export", "{cache}", "--usd", "{out}/x.usdc", "--progress", "none"),
        (0, 2),
        r"pipe\.obj",
        setup=steps(_boundary_path("{decoy}/pipe.obj"), fifo("decoy/pipe.obj")),
        outputs=("out",),
        process=True,
        timeout=60,
        slow=True,
    ),
    Attack(
        "preview-collider-path-is-dev-zero",
        ("preview", "{cache}", "--size", "64x36", "-o", "{out}/p.png"),
        (0, 2),
        r"/dev/zero",
        setup=_boundary_path("/dev/zero"),
        outputs=("out",),
        process=True,
        memory=2**31,
        timeout=60,
        slow=True,
    ),
]


TABLE = SCENE_PATHS + FREE_SYMLINKS + RECORDS


@pytest.mark.parametrize("attack", params(TABLE))
def test_paths(attack, tmp_path, baked, capsys):  # noqa: F811 - the fixture
    run_attack(attack, tmp_path, baked, capsys)
