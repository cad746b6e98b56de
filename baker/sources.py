"""Initial fluid: boxes, spheres and watertight meshes filled on the particle lattice (spacing 2r).

Sources are filled on lattice nodes. Fluid inside a solid, outside a container, nearer than one
spacing to a boundary particle (WALL_GAP) or outside the domain is dropped; a scene whose fluid is
then empty is an error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from baker.boundary import WALL_GAP, BoundarySet, contains, load_mesh
from baker.errors import SceneError
from baker.reference import lattice_offsets
from baker.scene import BoxSource, MeshSource, Scene, SphereSource


def lattice_axis(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Lattice nodes lo, lo + s, ..., one per spacing of the extent (the box's volume in particles).

    Anchored at the box's lower face: against a wall that node layer sits on the boundary particles
    and is dropped, and the next ones lie one spacing from both walls, where boundary.py's volumes
    give rho0."""
    n = int(np.floor((hi - lo) / spacing + 1e-6))
    return lo + spacing * np.arange(n)


def box_lattice(lo, hi, spacing: float) -> np.ndarray:
    axes = [lattice_axis(lo[c], hi[c], spacing) for c in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def sphere_lattice(center, radius: float, spacing: float) -> np.ndarray:
    return lattice_offsets(spacing, radius) + np.asarray(center, float)


def mesh_lattice(mesh: trimesh.Trimesh, spacing: float) -> np.ndarray:
    lo, hi = mesh.bounds
    pts = box_lattice(lo, hi, spacing)
    return pts[mesh.contains(pts)] if len(pts) else pts


def fill_source(source, scene_dir: Path, spacing: float, key: str) -> np.ndarray:
    if isinstance(source, BoxSource):
        return box_lattice(source.min, source.max, spacing)
    if isinstance(source, SphereSource):
        return sphere_lattice(source.center, source.radius, spacing)
    assert isinstance(source, MeshSource)
    return mesh_lattice(closed_mesh(source.path, scene_dir, key, "a fluid source mesh"), spacing)


def closed_mesh(path: str, scene_dir: Path, key: str, what: str):
    """The watertight mesh at scene_dir / path, to be filled; SceneError naming `key`.path for
    an open one (`what` says whose mesh it is)."""
    mesh = load_mesh(scene_dir / path, f"{key}.path")
    if not mesh.is_watertight:
        raise SceneError(
            None,
            f"{key}.path",
            f"{path} is not watertight (open edges or holes): {what} must be closed so that its "
            "inside is defined",
        )
    return mesh


def initial_fluid(
    scene: Scene, scene_dir: Path, boundary: BoundarySet
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N,3) and velocities (N,3) of the fluid at t = 0, float64 (none: a scene that
    starts empty and fills from its emitters). Boundaries that move are where they are at t = 0."""
    x, v, _ = initial_fluid_sources(scene, scene_dir, boundary)
    return x, v


def initial_fluid_sources(
    scene: Scene, scene_dir: Path, boundary: BoundarySet
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """initial_fluid and each particle's fluid.source index (N,) int32; where sources overlap,
    the particle is the first source's."""
    spacing = scene.spacing
    if not scene.fluid.source:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int32)
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    xs, vs, ss = [], [], []
    for i, src in enumerate(scene.fluid.source):
        key = f"fluid.source[{i}]"
        pts = fill_source(src, scene_dir, spacing, key)
        if len(pts) == 0:
            raise SceneError(None, key, "this source holds no fluid particle (smaller than 2r?)")
        in_domain = np.all((pts > lo) & (pts < hi), axis=1)
        if not in_domain.any():
            raise SceneError(None, key, "this fluid lies entirely outside scene.domain")
        xs.append(pts[in_domain])
        vs.append(np.broadcast_to(np.asarray(src.velocity, float), (int(in_domain.sum()), 3)))
        ss.append(np.full(int(in_domain.sum()), i, np.int32))
    x = np.concatenate(xs)
    v = np.concatenate(vs)
    s = np.concatenate(ss)
    keep = np.ones(len(x), bool)
    for i, (mesh, b) in enumerate(zip(boundary.meshes, scene.boundary, strict=True)):
        inside = contains(b, mesh, x, boundary.pose0(i))
        keep &= inside if b.inside else ~inside
    if boundary.count and keep.any():
        dist, _ = cKDTree(boundary.position).query(x, distance_upper_bound=spacing)
        keep &= dist >= WALL_GAP * spacing
    if not keep.any():
        raise SceneError(
            None,
            "fluid.source",
            "every fluid particle lies inside a solid or outside a container: the boundaries "
            "swallow the whole fluid",
        )
    # Drop duplicates where sources overlap.
    x, v, s = x[keep], v[keep], s[keep]
    _, first = np.unique(np.round(x / (spacing * 1e-3)).astype(np.int64), axis=0, return_index=True)
    first = np.sort(first)
    return np.ascontiguousarray(x[first]), np.ascontiguousarray(v[first]), s[first]
