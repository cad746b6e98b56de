"""How much memory a bake needs, estimated from the scene before any particle is made.

The estimate counts fluid particles from the sources' volumes on the lattice and boundary particles
from the boundaries' areas, then charges each the bytes a step holds for it. The figures were
fitted, with ~15 % to spare, to the peak resident memory of dam-break bakes of 20K-152K fluid
particles (bench/memory.py, bench/RESULTS.md): a fluid particle carries two CSR neighbour lists
(about 33 fluid and up to ~20 boundary pairs of 4 + 24 bytes) and the step's per-particle vectors;
a boundary particle its sampling and grid arrays. `BASE_BYTES` is the interpreter with NumPy,
Numba, trimesh and the compiled kernels.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baker.boundary import load_mesh
from baker.emitters import emitted_particles
from baker.errors import SceneError
from baker.scene import BoxBoundary, BoxSource, Scene, SphereSource
from baker.sources import lattice_axis

BASE_BYTES = 250e6
FLUID_BYTES = 3000.0  # per fluid particle
BOUNDARY_BYTES = 400.0  # per boundary particle
SAMPLING_OVERHEAD = 1.3  # triangulated faces sample denser than area / spacing^2


@dataclass(frozen=True)
class MemoryEstimate:
    fluid_particles: int
    boundary_particles: int
    bytes: float


def _box_count(lo, hi, spacing: float) -> int:
    return math.prod(len(lattice_axis(lo[c], hi[c], spacing)) for c in range(3))


def _fluid_count(scene: Scene, scene_dir: Path) -> int:
    """The sources' particles plus all that the emitters add over the bake (none leaves)."""
    s = scene.spacing
    n = emitted_particles(scene)
    for i, src in enumerate(scene.fluid.source):
        if isinstance(src, BoxSource):
            n += _box_count(src.min, src.max, s)
        elif isinstance(src, SphereSource):
            n += int(4.0 / 3.0 * math.pi * src.radius**3 / s**3)
        else:
            n += int(abs(load_mesh(scene_dir / src.path, f"fluid.source[{i}].path").volume) / s**3)
    return n


def _boundary_count(scene: Scene, scene_dir: Path) -> int:
    """From the area of each boundary; a box is clipped to the domain (plus h), as boundary.py
    keeps only the particles fluid can reach. Meshes count whole (an overestimate for a mesh
    larger than the domain)."""
    s, h = scene.spacing, scene.support_radius
    lo, hi = np.array(scene.scene.domain.min) - h, np.array(scene.scene.domain.max) + h
    area = 0.0
    for i, b in enumerate(scene.boundary):
        if isinstance(b, BoxBoundary) and b.keyframe:  # placed or moving: counted whole
            e = np.subtract(b.max, b.min)
            area += 2.0 * (e[0] * e[1] + e[1] * e[2] + e[0] * e[2])
        elif isinstance(b, BoxBoundary):
            e = np.clip(np.minimum(b.max, hi) - np.maximum(b.min, lo), 0.0, None)
            area += 2.0 * (e[0] * e[1] + e[1] * e[2] + e[0] * e[2])
        else:
            area += load_mesh(scene_dir / b.path, f"boundary[{i}].path").area
    return int(SAMPLING_OVERHEAD * area / s**2)


def estimate(scene: Scene, scene_dir: Path) -> MemoryEstimate:
    """Peak memory of baking `scene` (bytes), from its particle counts."""
    nf = _fluid_count(scene, scene_dir)
    nb = _boundary_count(scene, scene_dir)
    return MemoryEstimate(nf, nb, BASE_BYTES + FLUID_BYTES * nf + BOUNDARY_BYTES * nb)


def memory_limit_bytes() -> float:
    """The machine's physical memory, or the memory limit of this process's cgroup (v2, or v1)
    when lower: a farm job or container may get less than the machine has."""
    limit = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    for text in _cgroup_limits():
        if text.isdigit():
            limit = min(limit, float(text))
    return limit


def _cgroup_limits():
    root = Path("/sys/fs/cgroup")
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        lines = []
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers in ("", "memory"):  # v2 unified hierarchy, or the v1 memory controller
            name, folder = (
                ("memory.max", root)
                if controllers == ""
                else ("memory.limit_in_bytes", root / "memory")
            )
            here = Path(path.lstrip("/"))
            for level in [here, *here.parents]:  # every ancestor's limit applies too
                try:
                    yield (folder / level / name).read_text().strip()
                except OSError:
                    continue


def check_fits(scene: Scene, scene_path: Path) -> MemoryEstimate:
    """Refuse (SceneError, exit 2) a scene that needs more memory than the machine has."""
    try:
        need = estimate(scene, scene_path.parent)
    except SceneError as e:  # mesh errors know the key, not the file
        raise SceneError(scene_path, e.key, e.problem) from None
    have = memory_limit_bytes()
    if need.bytes > have:
        raise SceneError(
            scene_path,
            "fluid.particle_radius",
            f"this scene needs about {need.bytes / 2**30:.1f} GiB of memory "
            f"({need.fluid_particles:,} fluid and {need.boundary_particles:,} boundary particles) "
            f"but this machine has {have / 2**30:.1f} GiB: use larger particles, a smaller "
            "fluid volume or a bigger machine",
        )
    return need
