"""The cache layout (folder and file names, frame naming) as baker/cache.py defines it: the build
(`make blender-extension`) writes it into cache_layout.json beside this module from
`baker.cache.layout()`, the way it writes the scene schema, so the extension never restates it."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

from . import schema

LAYOUT_FILE = Path(__file__).with_name("cache_layout.json")


@cache
def load(path: Path = LAYOUT_FILE) -> dict:
    return schema.read_built_json(path, "the cache layout", "baker/cache.py's layout()")


def name(key: str) -> str:
    """A top-level name of the format: "manifest", "scene", "input", "usd", ..."""
    return load()[key]


def frame_files(cache: Path, folder: str) -> dict[int, Path]:
    """Frame number -> file of a per-frame folder ("particles", "surface", "mesh")."""
    ext = load()["frame_folders"][folder]
    pattern = re.compile(load()["frame_file_pattern"])
    out = {}
    root = cache / folder
    if root.is_dir():
        for p in root.iterdir():
            m = pattern.match(p.name)
            if m and m.group(2) == ext:
                out[int(m.group(1))] = p
    return out


def frame_file(cache: Path, folder: str, frame: int) -> Path:
    """The path of one frame's file, named as baker/cache.py names it (fluid_0012.npz)."""
    doc = load()
    ext = doc["frame_folders"][folder]
    return cache / folder / f"{doc['frame_stem']}{frame:0{doc['frame_digits']}d}.{ext}"
