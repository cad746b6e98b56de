"""Boundary particles (Akinci et al. 2012) sampled from the scene's meshes and boxes.

Each triangle is covered by a barycentric lattice whose step is at most `spacing`; points shared by
neighbouring triangles are merged, so a box face becomes a regular square lattice. Volumes start
from V_b = scale / sum_k W(x_b - x_k) over boundary neighbours k (b included). Two corrections to
Akinci 2012 make fluid at rest next to a wall read rho0 at t = 0 (a calm start):
`wall_volume_scale`, one factor for fluid one spacing from a flat wall (where sources.py puts it,
WALL_GAP), and `calibrate_volumes`, a factor per static boundary particle fitted to a virtual fluid
at rest, for edges and corners. docs/method.md ("Boundary volumes") has their measurements and the
alternatives tried.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from baker.deforming import DeformingBody
from baker.errors import SceneError
from baker.lattice import lattice_corner, lattice_points, lattice_steps, merge_points
from baker.limits import MESH_BYTES, MESH_FORMATS, NotReadable, open_regular
from baker.motion import Motion, Pose
from baker.scene import BoxBoundary, MeshBoundary, Scene


@dataclass(frozen=True)
class BoundarySet:
    """All boundary particles of a scene: first the static ones (in the cell order of a grid over
    them alone), then those of each moving boundary, body by body (`moving`).

    A moving boundary's particles are sampled in its own space (`rest_position`, `rest_normal`)
    and placed by its motion; `position` and `normal` are their world values at t = 0. Static
    boundaries are sampled in the world (a boundary with one keyframe, or keys that never change,
    is placed by that pose first)."""

    position: np.ndarray  # (M,3) float64, m, world at t = 0
    volume: np.ndarray  # (M,) float64, m^3 (already scaled)
    normal: np.ndarray  # (M,3) unit normals towards the fluid side; zero for open meshes
    adhesion: np.ndarray  # (M,) float64, gamma of the owning boundary
    friction: np.ndarray  # (M,) float64, m^2/s
    wall_colour: np.ndarray  # (M,) float64, the solid's weight in the surface normals (wetting.py)
    pinning: np.ndarray  # (M,) float64, N/m, the owning solid's contact-line hold (wetting.py)
    contact_angle: np.ndarray  # (M,) float64, radians, the owning solid's; -1 where unset
    object_index: np.ndarray  # (M,) int32, index into scene.boundary
    meshes: tuple[trimesh.Trimesh, ...]  # the source geometry (own space), for containment tests
    motions: tuple[Motion | None, ...] = ()  # per scene boundary; None: no keyframes
    rest_position: np.ndarray | None = None  # (M,3): own space for moving ones, else = position
    rest_normal: np.ndarray | None = None  # (M,3), likewise
    moving: tuple[tuple[int, int, int], ...] = ()  # (boundary index, first, end) per moving body
    # (body, first, end) per deforming boundary, after the moving ones: its rest lattice's
    # particles, `position` at t = 0, `rest_position` on the rest mesh (baker/deforming.py).
    deforming: tuple[tuple[DeformingBody, int, int], ...] = ()

    @property
    def count(self) -> int:
        return len(self.volume)

    @property
    def n_static(self) -> int:
        firsts = [lo for _, lo, _ in self.moving] + [lo for _, lo, _ in self.deforming]
        return min(firsts, default=self.count)

    def pose0(self, i: int) -> Pose | None:
        """The pose of boundary i at t = 0 (None: no keyframes, its mesh is in the world)."""
        motion = self.motions[i] if self.motions else None
        return motion.pose(0.0) if motion is not None else None


def load_boundary_mesh(
    boundary: BoxBoundary | MeshBoundary, scene_dir: Path, key: str
) -> trimesh.Trimesh:
    if isinstance(boundary, BoxBoundary):
        lo, hi = np.array(boundary.min), np.array(boundary.max)
        box = trimesh.creation.box(extents=hi - lo)
        box.apply_translation((lo + hi) / 2)
        return box
    return load_mesh(scene_dir / boundary.path, f"{key}.path")


# trimesh merges vertices on a grid of tol.merge (1e-8 m) held in 64-bit integers, which
# overflow past this: farther vertices merge at random.
MAX_COORDINATE = 2.0**63 * trimesh.tol.merge


def load_mesh(path: Path, key: str, merge: bool = True) -> trimesh.Trimesh:
    """A mesh file as one Trimesh; errors name the file and the key. Only a regular file of at
    most MESH_BYTES is read, and every vertex must be finite (trimesh would drop the faces of a
    NaN vertex without a word) and within MAX_COORDINATE. merge=False: the file's own vertices
    in its order, none merged or dropped (what a vertex animation indexes)."""
    kind = path.suffix.lower().lstrip(".")
    try:
        with open_regular(path, MESH_BYTES) as f:
            if kind not in MESH_FORMATS:
                accepted = ", ".join(f".{f}" for f in MESH_FORMATS)
                named = f"the extension {path.suffix!r}" if path.suffix else "no extension"
                raise SceneError(None, key, f"{path} has {named}: a mesh file is one of {accepted}")
            mesh = _read_mesh(f, kind, path, key, process=False)
            _check_vertices(mesh, path, key)
            if merge:
                f.seek(0)
                mesh = _read_mesh(f, kind, path, key, process=True)
    except FileNotFoundError:
        raise SceneError(None, key, f"mesh file not found: {path}") from None
    except NotReadable as e:
        raise SceneError(None, key, f"cannot read the mesh file: {e}") from None
    except OSError as e:
        raise SceneError(None, key, f"cannot read the mesh file {path}: {e.strerror}") from None
    if len(mesh.faces) == 0:
        raise SceneError(None, key, f"{path} is not a valid .{kind} mesh: it holds no triangles")
    return mesh


def _read_mesh(f, kind: str, path: Path, key: str, process: bool) -> trimesh.Trimesh:
    """trimesh's reading of the open file `f`, as trimesh.load(path) reads it (the folder's
    files resolve an OBJ's materials, a glTF's buffers)."""
    try:
        mesh = trimesh.load(
            f,
            file_type=kind,
            resolver=trimesh.resolvers.FilePathResolver(str(path.absolute())),
            force="mesh",
            process=process,
        )
    except Exception as e:  # noqa: BLE001 - trimesh raises many types for a bad file
        raise SceneError(None, key, f"{path} is not a valid .{kind} mesh: {_reason(e)}") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise SceneError(None, key, f"{path} is not a valid .{kind} mesh: it holds no triangles")
    return mesh


def _reason(e: Exception) -> str:
    """trimesh's reason, cut short: a parser may quote what it could not read."""
    text = str(e) or type(e).__name__
    return text if len(text) <= 200 else text[:200] + "..."


def _check_vertices(mesh: trimesh.Trimesh, path: Path, key: str) -> None:
    """Every coordinate finite and within MAX_COORDINATE; the first vertex that is not is
    named, counting from 0 in the order trimesh read them."""
    v = mesh.vertices
    bad = np.flatnonzero(~(np.abs(v) <= MAX_COORDINATE).all(axis=1))  # NaN fails too
    if len(bad):
        i = int(bad[0])
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise SceneError(
            None,
            key,
            f"{path}: vertex {i} (counting from 0) is at {v[i].tolist()}{more}: every "
            f"coordinate must be a finite number within +-{MAX_COORDINATE:.2g} m",
        )


def sample_triangles(
    vertices: np.ndarray,
    faces: np.ndarray,
    spacing: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Points on every triangle at steps <= spacing, shared points merged (float64 (P,3)), and
    unit normals there (the mean of the normals of the triangles that share the point)."""
    tri = vertices[faces]
    # The corner opposite the longest edge spans the lattice, each of its two edges divided into
    # pieces of at most `spacing`: half a box face (a right triangle) then gets the face's square
    # lattice of the spacing along both of its sides, and the two halves fill the face exactly.
    corner = lattice_corner(tri)
    rows = np.arange(len(tri))
    abc = np.stack([tri[rows, (corner + k) % 3] for k in range(3)], axis=1)
    steps = np.stack(lattice_steps(abc, spacing), axis=1)
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face_normal /= np.linalg.norm(face_normal, axis=1, keepdims=True) + 1e-300
    owner, _, pts = lattice_points(abc, steps)
    first, inverse = merge_points(pts, spacing)
    summed = np.zeros((len(first), 3))
    np.add.at(summed, inverse, face_normal[owner])
    summed /= np.linalg.norm(summed, axis=1, keepdims=True) + 1e-300
    return pts[first], summed


def lattice_sum_w(spacing: float, h: float) -> float:
    """sum_j W(x_i - x_j) over an infinite cubic lattice (i included): sets the fluid mass."""
    from baker.reference import lattice_weights

    return float(lattice_weights(spacing, h)[1].sum())


@functools.lru_cache(maxsize=8)
def wall_volume_scale(spacing: float, h: float) -> float:
    """The volume factor giving rho0 to a fluid lattice one spacing from a flat wall sampled at
    the same spacing (the wall's own lattice layer removed). Cached: a deforming body's volumes
    need it every step."""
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


def _sample_boundaries(scene: Scene, scene_dir: Path):
    """Each boundary's mesh (a deforming one's at t = 0) and motion, and its particles: static ones
    in the world (those fluid in the domain can reach), moving ones in their own space, as
    (boundary index, points, normals); deforming ones as bodies (baker/deforming.py)."""
    spacing, h = scene.spacing, scene.support_radius
    meshes, motions = [], []
    static, moving, deforming = [], [], []  # (boundary index, points, normals); bodies
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    for i, b in enumerate(scene.boundary):
        motion = Motion.from_keyframes(b.keyframe) if b.keyframe else None
        motions.append(motion)
        if getattr(b, "deform", None) is not None:
            body, posed = load_deforming(b, i, scene_dir, spacing)
            meshes.append(posed)
            deforming.append(body)
            continue
        mesh = load_boundary_mesh(b, scene_dir, f"boundary[{i}]")
        meshes.append(mesh)
        pts, nrm = sample_triangles(
            np.asarray(mesh.vertices, float), np.asarray(mesh.faces), spacing
        )
        # Outward normals face the fluid for a solid, inward ones for a container; an open mesh
        # has no inside, so it gets no normals and no collision projection.
        side = -1.0 if b.inside else 1.0
        nrm = nrm * side if mesh.is_watertight else np.zeros_like(nrm)
        if motion is not None and motion.moves:
            moving.append((i, pts, nrm))
            continue
        if motion is not None:
            pose = motion.pose(0.0)
            pts, nrm = pose.apply(pts), nrm @ pose.rotation.T
        # Only static boundary particles that fluid in the domain can reach matter.
        near = np.all((pts >= lo - h) & (pts <= hi + h), axis=1)
        static.append((i, pts[near], nrm[near]))
    return meshes, motions, static, moving, deforming


def build_boundary(scene: Scene, scene_dir: Path) -> BoundarySet:
    """Sample every boundary of the scene. Static boundaries: volumes from the union of their
    particles, calibrated (below). A moving boundary: volumes from its own particles alone, with the
    flat-wall scale and no calibration, computed once in its own space (rigid motion keeps them;
    the calibration's virtual fluid lattice would not stay aligned with a moving body). A deforming
    boundary: its rest lattice posed at t = 0, volumes likewise from its own particles there
    (baker/deforming.py re-poses and resamples it)."""
    from baker.grid import NeighbourGrid

    spacing = scene.spacing
    h = scene.support_radius
    meshes, motions, static, moving, deforming = _sample_boundaries(scene, scene_dir)
    # Arrays of every part, in order: world at t = 0, normals, volumes, own space, owner.
    xs, ns, vols, rest, rest_n, owners = [], [], [], [], [], []
    if static:
        # Kept in cell order, so the solver's static grid and these arrays share indices.
        grid = NeighbourGrid(np.concatenate([p for _, p, _ in static]), h)
        normal = np.concatenate([n for _, _, n in static])[grid.order]
        owner = np.concatenate([np.full(len(p), i, np.int32) for i, p, _ in static])[grid.order]
        flat = wall_volume_scale(spacing, h) / _volume_sums(grid, h)
        xs.append(grid.sorted_points)
        ns.append(normal)
        vols.append(
            calibrate_volumes(scene, tuple(meshes), tuple(motions), grid, normal, owner, flat)
        )
        rest.append(grid.sorted_points)
        rest_n.append(normal)
        owners.append(owner)
    ranges, first = [], sum(len(x) for x in xs)
    for i, pts, nrm in moving:
        grid = NeighbourGrid(pts, h)
        pose = motions[i].pose(0.0)
        xs.append(pose.apply(grid.sorted_points))
        ns.append(nrm[grid.order] @ pose.rotation.T)
        vols.append(wall_volume_scale(spacing, h) / _volume_sums(grid, h))
        rest.append(grid.sorted_points)
        rest_n.append(nrm[grid.order])
        owners.append(np.full(len(pts), i, np.int32))
        ranges.append((i, first, first + len(pts)))
        first += len(pts)
    bodies = []
    for body in deforming:
        x, n, volume, rest_x = _rest_lattice(body, spacing, h)
        xs.append(x)
        ns.append(n)
        vols.append(volume)
        rest.append(rest_x)
        rest_n.append(n)
        owners.append(np.full(len(x), body.index, np.int32))
        bodies.append((body, first, first + len(x)))
        first += len(x)
    if not xs:
        xs, ns, rest, rest_n = ([np.zeros((0, 3))] for _ in range(4))
        vols, owners = [np.zeros(0)], [np.zeros(0, np.int32)]
    owner = np.concatenate(owners)
    friction = np.array([b.friction for b in scene.boundary] + [0.0], float)[owner]
    return BoundarySet(
        position=np.ascontiguousarray(np.concatenate(xs)),
        volume=np.concatenate(vols),
        normal=np.ascontiguousarray(np.concatenate(ns)),
        friction=friction,
        **wetting_arrays(scene, owner),
        object_index=owner,
        meshes=tuple(meshes),
        motions=tuple(motions),
        rest_position=np.ascontiguousarray(np.concatenate(rest)),
        rest_normal=np.ascontiguousarray(np.concatenate(rest_n)),
        moving=tuple(ranges),
        deforming=tuple(bodies),
    )


def _rest_lattice(body: DeformingBody, spacing: float, h: float):
    """A deforming body's rest lattice: positions and normals at t = 0, volumes there, and the
    points on the rest mesh (world; boundary.npz's rest pose)."""
    sampling = body.sampling(body.rest_steps)
    x, _, n = body.pose(0.0, sampling)
    abc = body.rest[body.corners[sampling.tri]]
    u, w = sampling.uw[:, :1], sampling.uw[:, 1:]
    rest_x = abc[:, 0] + u * (abc[:, 1] - abc[:, 0]) + w * (abc[:, 2] - abc[:, 0])
    return x, n, deforming_volumes(x, spacing, h), rest_x


def deforming_volumes(x: np.ndarray, spacing: float, h: float) -> np.ndarray:
    """Volumes (m^3) of a deforming body's particles at x, from its own particles alone with the
    flat-wall scale (as a moving body's): Akinci 2012's V_b = 1 / sum_k W_bk, scaled."""
    from baker.grid import NeighbourGrid

    grid = NeighbourGrid(x, h)
    out = np.empty(len(x))
    out[grid.order] = wall_volume_scale(spacing, h) / _volume_sums(grid, h)
    return out


def load_deforming(b: MeshBoundary, i: int, scene_dir: Path, spacing: float):
    """The deforming body of boundary i and its mesh at t = 0 (for placing the fluid). The mesh
    at `path` is read without merging vertices (the animation indexes the file's own vertices);
    the triangles are the animation file's, and the mesh must have as many vertices and
    triangles. Errors name boundary[i].deform."""
    from baker import deform_file

    key = f"boundary[{i}].deform"
    try:
        anim = deform_file.load(scene_dir / b.deform)
    except deform_file.DeformFileError as e:
        raise SceneError(None, key, str(e)) from None
    mesh = load_mesh(scene_dir / b.path, f"boundary[{i}].path", merge=False)
    n_v, n_t = anim.points.shape[1], len(anim.faces)
    if len(mesh.vertices) != n_v or len(mesh.faces) != n_t:
        raise SceneError(
            None,
            key,
            f"{b.deform} animates {n_v} vertices and {n_t} triangles, but the mesh {b.path} "
            f"(its rest pose) has {len(mesh.vertices)} vertices and {len(mesh.faces)} triangles "
            "as read without merging vertices: export both from the same mesh",
        )
    rest = np.asarray(mesh.vertices, np.float64)
    # Watertightness on the merged topology: seams of split vertices still close the surface.
    closed = trimesh.Trimesh(rest, anim.faces, process=True).is_watertight
    side = (-1.0 if b.inside else 1.0) if closed else 0.0
    body = DeformingBody.build(i, rest, anim.faces, anim, side, spacing)
    return body, trimesh.Trimesh(anim.pose(0.0), anim.faces, process=True)


def wetting_arrays(scene: Scene, owner: np.ndarray) -> dict[str, np.ndarray]:
    """Per boundary particle, from its solid: the seed's adhesion gamma, the solid's weight in the
    surface normals, the contact line's hold (N/m) and the contact angle (radians). The adhesion
    as given, or with the rest from the solid's contact angle and hysteresis (baker/wetting.py);
    weight and hold 0 and angle -1 where no angle is set."""
    from baker import wetting

    fluid = scene.fluid
    delta = fluid.surface_tension.coefficients(fluid.rest_density, scene.support_radius)[0]
    sigma = fluid.surface_tension.model_sigma(fluid.rest_density, scene.support_radius)
    rows = []
    for b in scene.boundary:
        theta = b.contact_angle
        if theta is None:
            rows.append((b.adhesion, 0.0, 0.0, -1.0))
            continue
        share, adhesion = wetting.dials(theta)
        hold = wetting.line_hold(theta, b.contact_angle_hysteresis, sigma)
        rows.append((adhesion * delta, share, hold, math.radians(theta)))
    rows.append((0.0, 0.0, 0.0, -1.0))
    table = np.array(rows, float)[owner]
    names = ("adhesion", "wall_colour", "pinning", "contact_angle")
    return {name: table[:, k].copy() for k, name in enumerate(names)}


def _volume_sums(grid, h: float) -> np.ndarray:
    """sum_k W(x_b - x_k) over the grid's own points, in its sorted order."""
    from baker.passes import boundary_volume_sums

    return boundary_volume_sums(grid.sorted_points, grid.cell_start, grid.origin, grid.dims, h)


# Fluid nearer than this (in spacings) to a boundary particle is dropped (sources.py): the boundary
# volumes are calibrated for fluid one spacing from the wall; nearer fluid would start overdense
# (a jet).
WALL_GAP = 0.999
# Calibration of the volumes against a virtual fluid at rest (docs/method.md, "Boundary volumes").
CALIBRATION_ITERATIONS = 4  # multiplicative updates; a few fix edges and corners to 0.2 %
CALIBRATION_BOUNDS = (0.5, 2.0)  # V_b stays within these factors of the flat-wall volume
# A virtual particle that would need the boundary's share of its density changed by more than
# this factor is not fluid one spacing from the wall (the lattice leaves a gap to a tilted, curved
# or off-lattice wall) and is no target. On the lattice, the tank's concave edges and corners need
# at most 1.14 and the convex ones of examples/drop_on_board 1.22; the off-lattice walls tried
# (a tank wider than a whole number of spacings, a tilted box, a sphere) need 1.3 and more, but
# for a few sphere nodes (1.24), whose neighbours' volumes then grow by up to that factor.
CALIBRATION_GUARD = 1.25


def calibrate_volumes(
    scene: Scene, meshes, motions, grid, normal, object_index, volume
) -> np.ndarray:
    """Boundary volumes (starting from the flat-wall `volume`) that give rho0 to the virtual fluid
    within h of every static boundary: one per-particle factor, by multiplicative updates."""
    from scipy.sparse import csr_matrix, vstack
    from scipy.spatial import cKDTree

    from baker.grid import neighbour_pairs
    from baker.reference import cubic_w_np

    position, h = grid.sorted_points, scene.support_radius
    tree = cKDTree(position)
    rows, wants = [], []
    for i, (b, mesh) in enumerate(zip(scene.boundary, meshes, strict=True)):
        if not (object_index == i).any():
            continue
        anchor = np.array(b.min, float) if isinstance(b, BoxBoundary) else mesh.bounds[0]
        if motions[i] is not None:
            anchor = motions[i].pose(0.0).apply(anchor[None])[0]
        x, want = lattice_targets(scene, meshes, motions, tree, normal, object_index, i, anchor)
        lists = neighbour_pairs(x, grid, h)
        pair = np.repeat(np.arange(len(x)), np.diff(lists.start))
        w = cubic_w_np(np.linalg.norm(x[pair] - position[lists.nbr], axis=1), h)
        rows.append(csr_matrix((w, lists.nbr, lists.start), shape=(len(x), len(volume))))
        wants.append(want)
    if not rows:
        return volume
    a, want = vstack(rows, format="csr"), np.concatenate(wants)
    share = a @ volume
    fits = (share > 0) & (want < CALIBRATION_GUARD * share) & (want * CALIBRATION_GUARD > share)
    a, want = a[fits], want[fits]
    seen = np.asarray(a.sum(axis=0)).ravel()
    v, lo_v, hi_v = volume.copy(), CALIBRATION_BOUNDS[0] * volume, CALIBRATION_BOUNDS[1] * volume
    for _ in range(CALIBRATION_ITERATIONS):
        # Each particle takes the W-weighted mean of want / reading over the targets it reaches
        # (Richardson-Lucy): V stays positive, and faces that read rho0 already keep their volume.
        v = np.where(seen > 0, v * (a.T @ (want / (a @ v))) / np.maximum(seen, 1e-300), v)
        np.clip(v, lo_v, hi_v, out=v)
    return v


def lattice_targets(scene: Scene, meshes, motions, tree, normal, object_index, owner, anchor):
    """Virtual fluid for boundary `owner`: the nodes of the lattice anchored at `anchor` (as a box
    source from there fills it) within 2h of its particles that sources.py would keep (on the fluid
    side of every static boundary, >= WALL_GAP spacings from every boundary particle). Returns the
    nodes within h of the boundary and the share of rho0 the boundary must give each of them."""
    from baker.grid import NeighbourGrid
    from baker.passes import boundary_volume_sums

    spacing, h = scene.spacing, scene.support_radius
    position = tree.data
    reach = 2 * h
    n = int(np.ceil(reach / spacing))
    # Blocks of n^3 nodes that hold a particle of `owner`, and their neighbour blocks.
    blocks = np.floor((position[object_index == owner] - anchor) / (n * spacing)).astype(np.int64)
    blocks = np.unique(blocks, axis=0)
    off = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    blocks = np.unique((blocks[:, None, :] + off[None]).reshape(-1, 3), axis=0)
    sub = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    nodes = anchor + spacing * (blocks[:, None, :] * n + sub[None]).reshape(-1, 3)
    dist, nearest = tree.query(nodes, distance_upper_bound=reach)
    keep = (dist >= WALL_GAP * spacing) & (dist < reach)
    nodes, nearest, dist = nodes[keep], nearest[keep], dist[keep]
    # On the fluid side of the nearest particle (either side of an open mesh); the full containment
    # test of sources.py is too slow for this many nodes, so it only runs against other boundaries.
    side = np.einsum("ij,ij->i", nodes - position[nearest], normal[nearest])
    keep = (side > 0) | ~normal[nearest].any(axis=1)
    for i, (b, mesh, motion) in enumerate(zip(scene.boundary, meshes, motions, strict=True)):
        if (motion is not None and motion.moves) or getattr(b, "deform", None) is not None:
            continue  # moving bodies are not where they are at t = 0 for long
        test = keep & (object_index[nearest] != i)
        local = motion.pose(0.0).to_local(nodes) if motion is not None else nodes
        in_box = np.all((local > mesh.bounds[0]) & (local < mesh.bounds[1]), axis=1)
        inside = np.zeros(len(nodes), bool)
        inside[test & in_box] = contains(b, mesh, local[test & in_box])
        keep[test] = inside[test] if b.inside else ~inside[test]
    lo, hi = np.array(scene.scene.domain.min), np.array(scene.scene.domain.max)
    keep &= np.all((nodes > lo) & (nodes < hi), axis=1)  # as sources.py keeps fluid
    nodes, nearest, dist = np.ascontiguousarray(nodes[keep]), nearest[keep], dist[keep]
    if len(nodes) == 0:
        return nodes, np.zeros(0)
    fgrid = NeighbourGrid(nodes, h)
    fluid_part = np.empty(len(nodes))
    fluid_part[fgrid.order] = boundary_volume_sums(
        fgrid.sorted_points, fgrid.cell_start, fgrid.origin, fgrid.dims, h
    ) / lattice_sum_w(spacing, h)
    # W(h) = 0: nodes h away (up to rounding) are no targets. Nodes nearest another boundary are
    # left to that boundary's own lattice: near the edge of this one's blocks their neighbourhood
    # is cut off, so their fluid share would read low.
    near = (dist < (1 - 1e-9) * h) & (object_index[nearest] == owner)
    return nodes[near], 1.0 - fluid_part[near]


def contains(boundary, mesh: trimesh.Trimesh, pts: np.ndarray, pose: Pose | None = None):
    """Which points lie inside the boundary (its mesh in its own space, placed by `pose` when
    given): exact for a box, by trimesh for a mesh."""
    if pose is not None:
        pts = pose.to_local(pts)
    if isinstance(boundary, BoxBoundary):
        return np.all((pts > boundary.min) & (pts < boundary.max), axis=1)
    return mesh.contains(pts) if len(pts) else np.zeros(0, bool)
