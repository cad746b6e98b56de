"""One frame: particles -> sparse Zhu-Bridson field -> OpenVDB grids -> closed triangle mesh."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from meshing import sdf, vdb
from meshing.smooth import taubin

METHOD = "zhu-bridson-2005"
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

    @classmethod
    def default(
        cls, particle_radius: float, voxel_size: float | None = None, smooth: int = 0
    ) -> Settings:
        if voxel_size is None:
            voxel_size = 0.5 * particle_radius
        return cls(float(particle_radius), float(voxel_size), smooth=int(smooth))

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
        return {
            "method": METHOD,
            "voxel_size": self.voxel_size,
            "particle_radius": self.particle_radius,
            "kernel_radius": self.kernel_radius * self.particle_radius,
            "surface_radius": self.surface_radius * self.particle_radius,
            "half_width_voxels": vdb.HALF_WIDTH,
            "band_voxels": vdb.BAND,
            "velocity_grid": vdb.VELOCITY,
            "smooth_iterations": self.smooth,
        }


@dataclass
class FrameSurface:
    surface: object  # openvdb FloatGrid
    velocity: object  # openvdb Vec3SGrid
    vertices: np.ndarray  # (V, 3) float32 m
    faces: np.ndarray  # (F, 3) int32, outward
    vertex_velocity: np.ndarray  # (V, 3) float32 m/s
    stats: dict = field(default_factory=dict)


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume enclosed by a closed, outward-wound triangle mesh (divergence theorem)."""
    if len(faces) == 0:
        return 0.0
    return float(sdf.mesh_volume(vertices, np.asarray(faces, dtype=np.int64)))


def surface_from_particles(
    position: np.ndarray, velocity: np.ndarray, settings: Settings
) -> FrameSurface:
    """Mesh one frame. Stage times (s) go into `stats` as distance_field, grid, mesh."""
    dx = settings.voxel_size
    r = settings.particle_radius
    radius_v = settings.kernel_radius * r / dx
    rbar_v = settings.surface_radius * r / dx
    reach = int(np.ceil(radius_v / sdf.BRICK))
    clamp = 0.999 * settings.background
    bg = np.float32(settings.background)
    position = np.asarray(position, dtype=np.float32).reshape(-1, 3)
    velocity = np.asarray(velocity, dtype=np.float32).reshape(-1, 3)
    n = len(position)
    stats: dict = {"particles": n}

    t0 = time.perf_counter()
    if n == 0:
        surface, vel_grid = vdb.empty_grids(dx, settings.background)
        stats.update(distance_field_s=0.0, grid_s=0.0, bricks=0)
        verts = np.zeros((0, 3), np.float32)
        faces = np.zeros((0, 3), np.int32)
        vverts = np.zeros((0, 3), np.float32)
        stats.update(mesh_s=0.0)
    else:
        bins = sdf.ParticleBins(position, dx)
        occ = (bins.occ_keys, bins.occ_start, bins.occ_count, bins.pos)
        vel_sorted = np.ascontiguousarray(velocity[bins.order], dtype=np.float64)
        cand = bins.candidate_bricks(reach)
        # Surface particles: a weight sum short of a full lattice's, or a lopsided neighbourhood.
        pw = sdf.particle_weights(*occ, radius_v)
        spacing_v = 2.0 * r / dx
        full = sdf.lattice_weight_sum(spacing_v, radius_v)
        surf = (pw[:, 0] < SURFACE_WEIGHT * full) | (pw[:, 1] > SURFACE_OFFSET * spacing_v)
        occ_surface = np.add.reduceat(surf, bins.occ_start) > 0
        deep = sdf.deep_bricks(cand, bins.occ_keys, occ_surface, reach)
        zb_args = (*occ, vel_sorted, radius_v, rbar_v, dx, clamp, reach)
        todo = np.flatnonzero(~deep)
        phi, vel_bricks, flags_todo = sdf.zb_bricks(cand[todo], *zb_args)
        flags = np.empty((len(cand), 2), dtype=np.bool_)
        flags[deep] = (True, False)
        flags[todo] = flags_todo
        keep = sdf.band_bricks(cand, flags)
        late = np.flatnonzero(keep & deep)  # deep bricks next to outside voxels (rare)
        kept_todo = keep[todo]
        keys = cand[todo][kept_todo]
        phi = phi[kept_todo]
        vel_bricks = vel_bricks[kept_todo]
        if len(late):
            phi_l, vel_l, _ = sdf.zb_bricks(cand[late], *zb_args)
            keys = np.concatenate([keys, cand[late]])
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            phi = np.concatenate([phi, phi_l])[order]
            vel_bricks = np.concatenate([vel_bricks, vel_l])[order]
        stats.update(
            surface_particles=int(surf.sum()),
            evaluated_bricks=int(len(todo) + len(late)),
        )
        t1 = time.perf_counter()
        stats.update(distance_field_s=t1 - t0, bricks=int(len(keys)), candidate_bricks=len(cand))
        # The narrow band: voxels off it are written as +background (inactive) and
        # signedFloodFill gives those inside -background; the velocity grid has the same band,
        # masked after the vertex velocities are read (their corners may lie off the band).
        phi = np.ascontiguousarray(phi)  # filled in place through reshaped views
        vel_bricks = np.ascontiguousarray(vel_bricks)
        # float32, as phi holds it: a clamped voxel is exactly float32(clamp), never below it
        band = sdf.band_mask(keys, phi, np.float32(clamp), vdb.BAND)
        stats["band_voxels"] = int(band.sum())
        # Zhu-Bridson's phi is not a distance (|grad phi| about 0.8 at the surface, less
        # inside); dividing by |grad phi| on the band keeps its zero set and signs and makes it
        # one (OpenVDB's eikonal test, checkLevelSet's ninth, passes on most frames).
        phi = sdf.normalise_band(keys, phi, band, np.float32(clamp), dx)
        sdf.fill_off_band(phi.reshape(len(keys), -1, 1), band.reshape(len(keys), -1), bg)
        surface = vdb.level_set_grid(keys, phi, dx, settings.background)
        t2 = time.perf_counter()
        verts, faces = vdb.to_mesh(surface)
        verts = taubin(verts, faces, settings.smooth)
        vverts = sdf.trilinear_bricks(
            np.ascontiguousarray(verts, dtype=np.float64) / dx, keys, vel_bricks
        )
        t3 = time.perf_counter()
        sdf.fill_off_band(vel_bricks.reshape(len(keys), -1, 3), band.reshape(len(keys), -1), 0.0)
        vel_grid = vdb.velocity_grid(keys, vel_bricks, dx)
        stats["grid_s"] = (t2 - t1) + (time.perf_counter() - t3)
        stats["mesh_s"] = t3 - t2
    stats.update(
        active_voxels=int(surface.activeVoxelCount()),
        vertices=int(len(verts)),
        triangles=int(len(faces)),
        volume=mesh_volume(verts, faces),
    )
    return FrameSurface(surface, vel_grid, verts, faces, vverts, stats)
