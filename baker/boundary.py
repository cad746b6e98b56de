"""Boundary particles (Akinci et al. 2012) sampled from the scene's meshes and boxes.

Each triangle is covered by a barycentric lattice whose step is at most `spacing`; points shared by
neighbouring triangles are merged, so a box face becomes a regular square lattice. Volumes are
V_b = scale / sum_k W(x_b - x_k) over boundary neighbours k (b included).

Deviation from Akinci 2012 (scale = 1): with one layer of boundary particles, fluid on the lattice
one spacing from a wall reads 1.06 rho0 with scale 1 (edges 1.11, corners 1.10), so every bake
would start with a push off the walls. `wall_volume_scale` computes the factor (0.71 for h = 4r
and wall spacing 2r) that gives exactly rho0 to a lattice one spacing from a flat wall; sources.py
keeps fluid that far from boundary particles. Faces then read rho0 within 0.3 %, edges and corners
3-4 % below it. A scale made for fluid at half a spacing (0.22) was tried and rejected: the wall's
density gradient became too weak to hold a resting block, which fell through the floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from baker.scene import BoxBoundary, MeshBoundary, Scene, SceneError


@dataclass(frozen=True)
class BoundarySet:
    """All boundary particles of a scene, static for the whole bake."""

    position: np.ndarray  # (M,3) float64, m
    volume: np.ndarray  # (M,) float64, m^3 (already scaled)
    normal: np.ndarray  # (M,3) unit normals towards the fluid side; zero for open meshes
    adhesion: np.ndarray  # (M,) float64, gamma of the owning boundary
    friction: np.ndarray  # (M,) float64, m^2/s
    object_index: np.ndarray  # (M,) int32, index into scene.boundary
    meshes: tuple[trimesh.Trimesh, ...]  # the source geometry, for containment tests

    @property
    def count(self) -> int:
        return len(self.volume)


def load_boundary_mesh(
    boundary: BoxBoundary | MeshBoundary, scene_dir: Path, key: str
) -> trimesh.Trimesh:
    if isinstance(boundary, BoxBoundary):
        lo, hi = np.array(boundary.min), np.array(boundary.max)
        box = trimesh.creation.box(extents=hi - lo)
        box.apply_translation((lo + hi) / 2)
        return box
    return load_mesh(scene_dir / boundary.path, f"{key}.path")


def load_mesh(path: Path, key: str) -> trimesh.Trimesh:
    """Any mesh trimesh reads, as one Trimesh; errors name the file and the key."""
    if not path.is_file():
        raise SceneError(None, key, f"mesh file not found: {path}")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types for a bad file
        raise SceneError(None, key, f"cannot read mesh {path}: {e}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(None, key, f"{path} holds no triangles")
    return mesh


def sample_triangles(
    vertices: np.ndarray,
    faces: np.ndarray,
    spacing: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Points on every triangle at steps <= spacing, shared points merged (float64 (P,3)), and
    unit normals there (the mean of the normals of the triangles that share the point)."""
    tri = vertices[faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    # The median edge sets the step: a right triangle (half a box face) then gets a square
    # lattice of the spacing along its legs, whose diagonal neighbours are sqrt(2) apart.
    middle = np.median(
        np.stack(
            [
                np.linalg.norm(b - a, axis=1),
                np.linalg.norm(c - a, axis=1),
                np.linalg.norm(c - b, axis=1),
            ]
        ),
        axis=0,
    )
    steps = np.maximum(1, np.ceil(middle / spacing - 1e-9)).astype(np.int64)
    face_normal = np.cross(b - a, c - a)
    face_normal /= np.linalg.norm(face_normal, axis=1, keepdims=True) + 1e-300
    points, normals = [], []
    for n in np.unique(steps):
        sel = steps == n
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u = (i[keep] / n)[None, :, None]
        w = (j[keep] / n)[None, :, None]
        pa, pb, pc = a[sel][:, None, :], b[sel][:, None, :], c[sel][:, None, :]
        points.append((pa + u * (pb - pa) + w * (pc - pa)).reshape(-1, 3))
        normals.append(np.repeat(face_normal[sel], u.shape[1], axis=0))
    pts = np.concatenate(points)
    nrm = np.concatenate(normals)
    # Merge points that neighbouring triangles share (edges, vertices) on a fine grid.
    key = np.round(pts / (spacing * 1e-3)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    summed = np.zeros((len(first), 3))
    np.add.at(summed, inverse.ravel(), nrm)
    summed /= np.linalg.norm(summed, axis=1, keepdims=True) + 1e-300
    order = np.argsort(first)
    return pts[first[order]], summed[order]


def lattice_sum_w(spacing: float, h: float) -> float:
    """sum_j W(x_i - x_j) over an infinite cubic lattice (i included): sets the fluid mass."""
    from baker.reference import cubic_w_np

    n = int(np.ceil(h / spacing)) + 1
    k = np.arange(-n, n + 1) * spacing
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    return float(cubic_w_np(np.linalg.norm(g, axis=1), h).sum())


def wall_volume_scale(spacing: float, h: float) -> float:
    """The volume factor giving rho0 to a fluid lattice one spacing from a flat wall sampled at
    the same spacing (the wall's own lattice layer removed)."""
    from baker.reference import cubic_w_np

    n = int(np.ceil(h / spacing)) + 2
    k = np.arange(-n, n + 1) * spacing
    wall = np.stack(np.meshgrid(k, k, [0.0], indexing="ij"), -1).reshape(-1, 3)
    wall_sum_at_particle = cubic_w_np(np.linalg.norm(wall, axis=1), h).sum()
    kz = np.arange(1, n + 1) * spacing
    fluid = np.stack(np.meshgrid(k, k, kz, indexing="ij"), -1).reshape(-1, 3)
    query = np.array([0.0, 0.0, spacing])
    fluid_part = cubic_w_np(np.linalg.norm(fluid - query, axis=1), h).sum() / lattice_sum_w(
        spacing, h
    )
    wall_part = cubic_w_np(np.linalg.norm(wall - query, axis=1), h).sum() / wall_sum_at_particle
    return float((1.0 - fluid_part) / wall_part)


def build_boundary(scene: Scene, scene_dir: Path) -> BoundarySet:
    """Sample every boundary of the scene; volumes from the union of all boundary particles."""
    from baker.grid import NeighbourGrid
    from baker.passes import boundary_volume_sums

    spacing = scene.spacing
    h = scene.support_radius
    meshes, parts, normals, adhesion, friction, owner = [], [], [], [], [], []
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    for i, b in enumerate(scene.boundary):
        mesh = load_boundary_mesh(b, scene_dir, f"boundary[{i}]")
        meshes.append(mesh)
        pts, nrm = sample_triangles(
            np.asarray(mesh.vertices, float), np.asarray(mesh.faces), spacing
        )
        # Outward normals face the fluid for a solid, inward ones for a container; an open mesh
        # has no inside, so it gets no normals and no collision projection.
        side = -1.0 if b.inside else 1.0
        nrm = nrm * side if mesh.is_watertight else np.zeros_like(nrm)
        # Only boundary particles that fluid in the domain can reach matter.
        near = np.all((pts >= lo - h) & (pts <= hi + h), axis=1)
        pts = pts[near]
        parts.append(pts)
        normals.append(nrm[near])
        adhesion.append(np.full(len(pts), b.adhesion))
        friction.append(np.full(len(pts), b.friction))
        owner.append(np.full(len(pts), i, dtype=np.int32))
    if not parts:
        empty = np.zeros(0)
        return BoundarySet(
            np.zeros((0, 3)), empty, np.zeros((0, 3)), empty, empty, np.zeros(0, np.int32), ()
        )
    # Kept in cell order, so the solver's boundary grid and these arrays share indices.
    grid = NeighbourGrid(np.concatenate(parts), h)
    sums = boundary_volume_sums(grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h)
    return BoundarySet(
        position=grid.sorted_points,
        volume=wall_volume_scale(spacing, h) / sums,
        normal=np.concatenate(normals)[grid.order],
        adhesion=np.concatenate(adhesion)[grid.order],
        friction=np.concatenate(friction)[grid.order],
        object_index=np.concatenate(owner)[grid.order],
        meshes=tuple(meshes),
    )
