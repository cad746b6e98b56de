"""The Python API for pipeline TDs: the commands of the `capilla` CLI as plain functions.

from plugin import commands
commands.bake(commands.BakeRequest(scene_path="shot010/scene.toml", threads=8))
commands.mesh("shot010/cache", workers=4)
commands.export_usd("shot010/cache")
commands.scene_schema()  # the scene model as JSON schema, as `capilla scene-schema` prints it
"""

from __future__ import annotations

from baker.bake import BakeRequest, bake
from baker.scene_io import docs_markdown as scene_docs
from baker.scene_io import schema as scene_schema
from meshing.run import mesh_cache as mesh
from plugin.cachetools import format_info, free, info
from plugin.plot import plot
from plugin.preview import preview
from plugin.usd import export_usd

__all__ = [
    "BakeRequest",
    "bake",
    "export_usd",
    "format_info",
    "free",
    "info",
    "mesh",
    "plot",
    "preview",
    "scene_docs",
    "scene_schema",
]
