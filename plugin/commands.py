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
from meshing.run import mesh_cache
from plugin.export.usd import export_usd
from plugin.tools.cachetools import format_info, free, info
from plugin.tools.plot import plot
from plugin.tools.preview import preview


def mesh(cache, *, scheduler: str | None = None, **options) -> dict:
    """`capilla mesh`: meshing.run.mesh_cache's options; `scheduler`: a Dask scheduler address
    whose workers mesh the frames (the client comes from plugin/farm/cluster.py)."""
    if scheduler is None:
        return mesh_cache(cache, **options)
    from plugin.farm.cluster import dask_client

    with dask_client(scheduler) as client:
        return mesh_cache(cache, client=client, **options)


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
