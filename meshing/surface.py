"""One frame: particles -> sparse Zhu-Bridson field -> OpenVDB grids -> closed triangle mesh."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from meshing import anisotropic, band, sdf, vdb
from meshing.normals import vertex_normals
from meshing.smooth import taubin

METHOD = "zhu-bridson-2005"
KERNELS = ("isotropic", "anisotropic")  # Zhu & Bridson 2005; Yu & Turk 2013 (anisotropic.py)
KERNEL_RECORD_KEYS = ("kernel", "anisotropy")  # what only a non-default kernel's record has
# Lengths in multiples of the particle radius r. The kernel radius is the SPH support h = 4r;
# the surface radius is set so that a lattice of spacing 2r meshes to its particle volume
# (count x (2r)^3): the weighted mean position lies inside the outermost layer, so rbar > r.
KERNEL_RADIUS = 4.0
SURFACE_RADIUS = 1.18
# A particle is on the surface (its bricks are evaluated) when its kernel weight sum is below
# this fraction of a full lattice's, or its neighbours' weighted mean is this many spacings away.
SURFACE_WEIGHT = 0.9
SURFACE_OFFSET = 0.1


@dataclass(frozen=True)
class Settings:
    particle_radius: float
    voxel_size: float
    kernel_radius: float = KERNEL_RADIUS
    surface_radius: float = SURFACE_RADIUS
    smooth: int = 0  # Taubin lambda/mu iterations on the mesh (0: none)
    kernel: str = "isotropic"  # one of KERNELS
    centre_smoothing: float = anisotropic.SMOOTHING  # the anisotropic kernels' lambda

    @classmethod
    def default(
        cls,
        particle_radius: float,
        voxel_size: float | None = None,
        smooth: int = 0,
        kernel: str = "isotropic",
    ) -> Settings:
        if voxel_size is None:
            voxel_size = 0.5 * particle_radius
        return cls(float(particle_radius), float(voxel_size), smooth=int(smooth), kernel=kernel)

    @property
    def method(self) -> str:
        return anisotropic.METHOD if self.kernel == "anisotropic" else METHOD

    @property
    def background(self) -> float:
        """HALF_WIDTH voxels, as the float32 the grid stores, rounded up: OpenVDB's
        checkLevelSet compares the float32 background with the voxel size in double precision
        (float32(3 x 0.006) is below 0.018)."""
        width = vdb.HALF_WIDTH * self.voxel_size
        bg = np.float32(width)
        return float(bg if bg >= width else np.nextafter(bg, np.float32(np.inf)))

    def record(self) -> dict:
        """What the manifest keeps (and what decides whether a frame must be re-meshed)."""
        record = {
            "method": METHOD,
            "voxel_size": self.voxel_size,
            "particle_radius": self.particle_radius,
            "kernel_radius": self.kernel_radius * self.particle_radius,
            "surface_radius": self.surface_radius * self.particle_radius,
            "half_width_voxels": vdb.HALF_WIDTH,
            "band_voxels": band.EDGE_VOXELS,
            "velocity_grid": vdb.VELOCITY,
            "smooth_iterations": self.smooth,
            # Meshes of earlier versions lack normals and attributes: a new record re-meshes them.
            "vertex_normals": "area-weighted",
            "vertex_attributes": ["velocity", "speed", *(n for n, _ in POINT_ATTRIBUTES), "source"],
        }
        if self.kernel != "isotropic":
            # Only a non-default kernel adds its keys: the isotropic record (and so the
            # settings id of every cache meshed before kernels were a setting) stays as it was.
            record.update(
                method=self.method,
                kernel=self.kernel,
                anisotropy={
                    "neighbourhood_radius": anisotropic.NEIGHBOURHOOD
                    * self.kernel_radius
                    * self.particle_radius,
                    "k_r": anisotropic.K_R,
                    "k_n": anisotropic.K_N,
                    "n_eps": anisotropic.N_EPS,
                    "s_max": anisotropic.S_MAX,
                    "centre_smoothing": self.centre_smoothing,
                },
            )
        return record


@dataclass
class FrameSurface:
    surface: object  # openvdb FloatGrid
    velocity: object  # openvdb Vec3SGrid
    vertices: np.ndarray  # (V, 3) float32 m
    faces: np.ndarray  # (F, 3) int32, outward
    vertex_velocity: np.ndarray  # (V, 3) float32 m/s
    stats: dict = field(default_factory=dict)
    # (V, 3) float32: area-weighted vertex normals (meshing/ply.py's vertex_normals), outward
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    # per vertex, those the particles had: speed (m/s, |vertex velocity|), age (s), source, color
    attributes: dict = field(default_factory=dict)
    # (metadata, bytes): the .vdb file of both grids with that grid metadata, where
    # surface_from_particles was given it (vdb_metadata); meshing/run.py's write_frame uses it
    encoded: tuple[dict, bytes] | None = None


# Particle attributes a vertex takes as the kernel-weighted mean of the particles within the
# kernel radius (sdf.point_means, the weights of the velocity's mean): name, values a particle.
# source is an index, and a mean of two sources' numbers is neither: a vertex takes its nearest
# particle's (vertex_attributes).
POINT_ATTRIBUTES = (("age", 1), ("color", 3))


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume enclosed by a closed, outward-wound triangle mesh (divergence theorem)."""
    if len(faces) == 0:
        return 0.0
    return float(sdf.mesh_volume(vertices, np.asarray(faces, dtype=np.int64)))


@dataclass
class _Field:
    """Zhu-Bridson's field on the bricks the band needs: keys (M,) sorted, phi (M, 8, 8, 8)
    float32 m and the mean velocity (M, 8, 8, 8, 3) float32 m/s."""

    keys: np.ndarray
    phi: np.ndarray
    velocity: np.ndarray
    stats: dict


def _zhu_bridson(position: np.ndarray, velocity: np.ndarray, settings: Settings) -> _Field:
    """phi on the bricks near the surface: every candidate brick but the deep ones (all inside),
    and of those the ones with a sign change in their 27-neighbourhood (sdf.band_bricks)."""
    dx, r = settings.voxel_size, settings.particle_radius
    radius_v = settings.kernel_radius * r / dx
    k = sdf.ZbConstants(
        radius_v=radius_v,
        rbar_v=settings.surface_radius * r / dx,
        dx=dx,
        clamp=0.999 * settings.background,
        reach=int(np.ceil(radius_v / sdf.BRICK)),
    )
    bins = sdf.ParticleBins(position, dx)
    occ = (bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos)
    vel_sorted = np.ascontiguousarray(velocity[bins.order], dtype=np.float64)
    surf = _surface_particles(bins, radius_v, 2.0 * r / dx)
    cand = bins.candidate_bricks(k.reach)
    return _on_bricks(
        bins, surf, cand, k.reach, lambda keys: sdf.zb_bricks(keys, occ, vel_sorted, k)
    )


def _surface_particles(bins: sdf.ParticleBins, radius_v: float, spacing_v: float) -> np.ndarray:
    """Surface particles (bins' sorted order): a kernel weight sum short of a full lattice's,
    or a lopsided neighbourhood."""
    pw = sdf.particle_weights(bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos, radius_v)
    full = sdf.lattice_weight_sum(spacing_v, radius_v)
    return (pw[:, 0] < SURFACE_WEIGHT * full) | (pw[:, 1] > SURFACE_OFFSET * spacing_v)


def _on_bricks(bins: sdf.ParticleBins, surf: np.ndarray, cand: np.ndarray, reach: int, evaluate):
    """A field on the candidate bricks (sorted keys: those the particles' kernels reach) but the
    deep ones (every brick within `reach` occupied, by no surface particle: all inside), and of
    those the ones with a sign change in their 27-neighbourhood (sdf.band_bricks). evaluate(keys)
    -> (phi, mean velocity, sign flags) on those bricks (sdf.zb_bricks' outputs). A _Field."""
    occ_surface = np.add.reduceat(surf, bins.occ_start) > 0
    deep = sdf.deep_bricks(cand, bins.occ_keys, occ_surface, reach)
    todo = np.flatnonzero(~deep)
    phi, vel_bricks, flags_todo = evaluate(cand[todo])
    flags = np.empty((len(cand), 2), dtype=np.bool_)
    flags[deep] = (True, False)
    flags[todo] = flags_todo
    keep = sdf.band_bricks(cand, flags)
    late = np.flatnonzero(keep & deep)  # deep bricks next to outside voxels (rare)
    kept_todo = keep[todo]
    keys = cand[todo][kept_todo]
    rows = np.flatnonzero(kept_todo)
    phi = sdf.compact_rows(phi, rows)
    vel_bricks = sdf.compact_rows(vel_bricks, rows)
    if len(late):
        phi_l, vel_l, _ = evaluate(cand[late])
        keys = np.concatenate([keys, cand[late]])
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        phi = np.concatenate([phi, phi_l])[order]
        vel_bricks = np.concatenate([vel_bricks, vel_l])[order]
    stats = {
        "surface_particles": int(surf.sum()),
        "evaluated_bricks": int(len(todo) + len(late)),
        "bricks": int(len(keys)),
        "candidate_bricks": int(len(cand)),
    }
    return _Field(keys, np.ascontiguousarray(phi), np.ascontiguousarray(vel_bricks), stats)


def _yu_turk(position: np.ndarray, velocity: np.ndarray, settings: Settings) -> _Field:
    """The anisotropic kernels' density on the bricks near the surface (meshing/anisotropic.py),
    with the brick selection of _zhu_bridson around the smoothed centres."""
    dx, r = settings.voxel_size, settings.particle_radius
    h_v = settings.kernel_radius * r / dx
    spacing_v = 2.0 * r / dx
    kn = anisotropic.kernels_for(spacing_v, h_v)
    lam = settings.centre_smoothing
    iso, rho0, length_v = anisotropic.calibration(spacing_v, h_v, lam)
    a = anisotropic.particle_kernels(position.astype(np.float64) / dx, kn, lam)
    k = anisotropic.AnisoConstants(
        iso=iso, rho0=rho0, length=length_v * dx, clamp=0.999 * settings.background, reach=a.reach
    )
    b = a.bins
    occ = (b.occ_keys, b.occ_start, b.occ_count, b.pos, anisotropic.occ_extents(b, a.ell))
    vel_sorted = np.ascontiguousarray(velocity[b.order], dtype=np.float64)
    surf = _surface_particles(b, h_v, spacing_v)
    # Deep bricks as the isotropic field's: interior particles keep the isotropic kernel (k_s),
    # and a kernel reaching in from further away only adds density.
    cand = anisotropic.candidate_bricks(b, a.ell)
    deep_reach = int(np.ceil(h_v / sdf.BRICK))
    field = _on_bricks(
        b,
        surf,
        cand,
        deep_reach,
        lambda k_: anisotropic.density_bricks(k_, occ, a.ell, vel_sorted, k),
    )
    field.stats.update(a.stats)
    return field


def _band(field: _Field, settings: Settings) -> tuple[np.ndarray, np.ndarray, dict]:
    """The level set's values on the bricks, off the band at +background (signedFloodFill turns
    those inside to -background), and the band; meshing/band.py says how."""
    t0 = time.perf_counter()
    dx = settings.voxel_size
    # Zhu-Bridson's phi is not a distance (|grad phi| about 0.8 at the surface, less inside):
    # divided by |grad phi| it is one on the crossing voxels, where the band starts from.
    table = sdf.neighbour_table(field.keys)
    crossing = band.crossing_mask(table, field.phi, np.arange(len(field.keys)))
    clamp = np.float32(0.999 * settings.background)
    phi = sdf.normalise_band(table, field.phi, crossing, clamp, dx)
    k = band.constants(dx, settings.background)
    phi, on, stats = band.narrow_band(field.keys, phi, k, table)
    n = len(field.keys)
    phi = np.ascontiguousarray(phi)
    sdf.fill_off_band(phi.reshape(n, -1, 1), on.reshape(n, -1), np.float32(settings.background))
    stats.update(band_voxels=int(on.sum()), band_s=time.perf_counter() - t0)
    return phi, on, stats


def _empty(settings: Settings) -> FrameSurface:
    surface, vel_grid = vdb.empty_grids(settings.voxel_size, settings.background)
    none = np.zeros((0, 3), np.float32)
    stats = {"particles": 0, "distance_field_s": 0.0, "grid_s": 0.0, "mesh_s": 0.0, "bricks": 0}
    stats.update(active_voxels=0, vertices=0, triangles=0, volume=0.0)
    return FrameSurface(surface, vel_grid, none, np.zeros((0, 3), np.int32), none.copy(), stats)


def vertex_attributes(
    vertices: np.ndarray,
    vertex_velocity: np.ndarray,
    position: np.ndarray,
    attributes: dict[str, np.ndarray],
    settings: Settings,
) -> dict[str, np.ndarray]:
    """Per vertex: speed = |vertex velocity|, the POINT_ATTRIBUTES the particles have as their
    kernel-weighted means at the vertex (sdf.point_means), and source from the nearest particle;
    both in one pass (sdf.point_means_nearest) where both are wanted."""
    speed = np.sqrt((np.asarray(vertex_velocity, np.float64) ** 2).sum(axis=1))
    out = {"speed": speed.astype(np.float32)}
    names = [(n, w) for n, w in POINT_ATTRIBUTES if n in attributes]
    has_source = "source" in attributes and len(position) > 0
    if not (names or has_source) or len(vertices) == 0:
        return out
    dx = settings.voxel_size
    bins = sdf.ParticleBins(position, dx)
    points = np.ascontiguousarray(vertices, np.float64) / dx
    occ = (bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos)
    found = None
    if names:
        val = np.concatenate(
            [np.asarray(attributes[n], np.float64).reshape(-1, w) for n, w in names], axis=1
        )
        val = np.ascontiguousarray(val[bins.order])
        radius_v = settings.kernel_radius * settings.particle_radius / dx
        if has_source:
            means, *found = sdf.point_means_nearest(points, *occ, val, radius_v)
        else:
            means = sdf.point_means(points, *occ, val, radius_v)
        col = 0
        for name, width in names:
            block = means[:, col : col + width]
            out[name] = np.ascontiguousarray(block[:, 0] if width == 1 else block)
            col += width
    if has_source:
        if found is None:
            found = sdf.nearest_particles(points, *occ)
        out["source"] = np.asarray(attributes["source"], np.int32)[
            _nearest(vertices, position, bins, found)
        ]
    return out


def _nearest(vertices: np.ndarray, position: np.ndarray, bins, found) -> np.ndarray:
    """Each vertex's nearest particle (index into `position`): the bricks' gather's answer
    `found` (best, certain: sdf.nearest_particles at the vertices), and a k-d tree for the few
    vertices it cannot answer for certain (those farther from every particle than from the
    searched bricks' edge)."""
    best, certain = found
    nearest = bins.order[np.maximum(best, 0)]
    doubt = np.flatnonzero(~certain)
    if len(doubt):
        from scipy.spatial import cKDTree

        _, nearest[doubt] = cKDTree(position).query(np.asarray(vertices, np.float64)[doubt])
    return nearest


def encode_grids(grids: list, metadata: dict) -> bytes:
    """The .vdb file's bytes (vdb.vdb_bytes) of `grids`, each given `metadata` first."""
    for grid in grids:
        for key, value in metadata.items():
            grid[key] = value
    return vdb.vdb_bytes(grids)


def _vertex_data(verts, faces, vverts, position, attributes, settings) -> tuple:
    """Vertex normals, the attributes' per-vertex values (vertex_attributes) and the seconds
    taken: Numba kernels that release Python's lock and NumPy, so a thread runs them beside
    OpenVDB."""
    t0 = time.perf_counter()
    normals = vertex_normals(verts, faces)
    per_vertex = (
        vertex_attributes(verts, vverts, position, attributes, settings) if attributes else {}
    )
    return normals, per_vertex, time.perf_counter() - t0


def surface_from_particles(
    position: np.ndarray,
    velocity: np.ndarray,
    settings: Settings,
    attributes: dict[str, np.ndarray] | None = None,
    vdb_metadata: dict | None = None,
) -> FrameSurface:
    """Mesh one frame. Stage times (s) go into `stats` as distance_field, grid (band_s of it:
    the band's distances) and mesh (vertex normals and attributes included, vertex_data_s).
    `attributes`: the frame's per-particle age, source, color (any of them), carried to the
    vertices (vertex_attributes). With `vdb_metadata` (grid metadata: name to value) the .vdb
    file is encoded too (encode_grids, into `encoded`), beside the vertex normals and
    attributes: OpenVDB holds Python's lock, so the velocity grid and the file are built on this
    thread while another runs the vertices' Numba kernels, which release it."""
    position = np.asarray(position, dtype=np.float32).reshape(-1, 3)
    velocity = np.asarray(velocity, dtype=np.float32).reshape(-1, 3)
    if len(position) == 0:
        return _empty(settings)
    dx = settings.voxel_size
    t0 = time.perf_counter()
    make_field = _yu_turk if settings.kernel == "anisotropic" else _zhu_bridson
    field = make_field(position, velocity, settings)
    t1 = time.perf_counter()
    phi, on, band_stats = _band(field, settings)
    surface = vdb.level_set_grid(field.keys, phi, dx, settings.background)
    t2 = time.perf_counter()
    verts, faces = vdb.to_mesh(surface)
    verts = taubin(verts, faces, settings.smooth)
    vverts = sdf.trilinear_bricks(
        np.ascontiguousarray(verts, dtype=np.float64) / dx, field.keys, field.velocity
    )
    # The velocity grid has the level set's band, masked after the vertex velocities are read
    # (their corners may lie off the band), and before the thread starts: one caller of Numba's
    # kernels at a time.
    vel = field.velocity
    sdf.fill_off_band(vel.reshape(len(field.keys), -1, 3), on.reshape(len(field.keys), -1), 0.0)
    encoded = None
    with ThreadPoolExecutor(1) as pool:
        job = pool.submit(_vertex_data, verts, faces, vverts, position, attributes, settings)
        t3 = time.perf_counter()
        vel_grid = vdb.velocity_grid(field.keys, vel, dx)
        if vdb_metadata is not None:
            encoded = (dict(vdb_metadata), encode_grids([surface, vel_grid], vdb_metadata))
        t4 = time.perf_counter()
        normals, per_vertex, vertex_s = job.result()
    stats = {"particles": len(position), **field.stats, **band_stats}
    stats.update(
        distance_field_s=t1 - t0,
        grid_s=(t2 - t1) + (t4 - t3),  # the file's encoding included, where asked for
        mesh_s=(t3 - t2) + (time.perf_counter() - t4),  # what the thread took beyond OpenVDB
        vertex_data_s=vertex_s,
        active_voxels=int(surface.activeVoxelCount()),
        vertices=int(len(verts)),
        triangles=int(len(faces)),
        volume=mesh_volume(verts, faces),
    )
    fs = FrameSurface(surface, vel_grid, verts, faces, vverts, stats, normals, per_vertex)
    fs.encoded = encoded
    return fs
