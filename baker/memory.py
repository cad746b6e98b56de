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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baker import oscompat
from baker.boundary import load_mesh
from baker.emitters import emitted_particles
from baker.errors import SceneError
from baker.scene import BoxBoundary, BoxSource, MeshEmitter, Scene, SphereSource
from baker.sources import lattice_axis, mesh_lattice

BASE_BYTES = 250e6
FLUID_BYTES = 3000.0  # per fluid particle
BOUNDARY_BYTES = 400.0  # per boundary particle
SAMPLING_OVERHEAD = 1.3  # triangulated faces sample denser than area / spacing^2


# Beyond these the emitters' exact count (which builds each nozzle's lattice, O((R / s)^4)) is
# replaced by the area's: a layer holds the ring count nearest pi R^2 / s^2 (emitters.py).
EXACT_LAYER_BELOW = 1e4  # particles in one nozzle layer
EXACT_EMITTED_BELOW = 1e9  # particles emitted over the bake
# A mesh source whose bounding box holds fewer lattice nodes than this is counted node by node, as
# the bake fills it (trimesh's containment test of each node: 0.6 s for 10^3 nodes of a 320-face
# sphere, 7 s for 10^3 of a 5,120-face one, 17 s and 0.5 GB for 1.6 * 10^4 of the 320-face one
# on a shared 2-core machine, so it stays small); a larger one by its volume, which overcounts by
# the node layer on its surface (2x for a 5-node cube).
EXACT_MESH_NODES_BELOW = 1e4


@dataclass(frozen=True)
class MemoryEstimate:
    """Counts are floats: a hostile scene's (a 1e-300 m particle, a 1e200 m sphere) exceed any
    integer NumPy holds, and reach inf, which the memory check refuses like any other excess."""

    fluid_particles: float
    boundary_particles: float
    bytes: float
    largest: str = "fluid.particle_radius"  # the key of the part with the most particles
    emitted_particles: float = 0.0  # the emitters' share of fluid_particles

    def line(self) -> str:
        """What a bake prints first: both counts and the memory, in words."""
        start = float(self.fluid_particles) - float(self.emitted_particles)  # inf - inf: nan
        fluid = f"{_counted(start)} fluid particles at the start"
        if self.emitted_particles:
            fluid += f" and {_counted(self.emitted_particles)} from the emitters"
        return (
            f"capilla: estimate: {fluid}, {_counted(self.boundary_particles)} boundary "
            f"particles, {_amount(self.bytes)}"
        )

    def fields(self) -> dict:
        """The JSON form (`--progress json`'s `estimate` event); a count past what JSON holds
        exactly (or inf) is null."""

        def number(x: float) -> int | None:
            return int(x) if math.isfinite(x) and x < 2**53 else None

        return {
            "fluid_particles": number(self.fluid_particles),
            "emitted_particles": number(self.emitted_particles),
            "boundary_particles": number(self.boundary_particles),
            "bytes": number(self.bytes),
            "message": self.line(),
        }


def _whole(x: float) -> float:
    """A particle count from float arithmetic, rounded down while a float holds it exactly;
    NaN (inf - inf inside a huge mesh's volume) counts as inf."""
    if x != x:
        return math.inf
    return float(math.floor(x)) if x < 2**53 else x


def _axis_count(lo: float, hi: float, spacing: float) -> float:
    """len(lattice_axis(lo, hi, spacing)); past a million nodes the ratio, which may be inf."""
    ratio = (hi - lo) / spacing
    return float(len(lattice_axis(lo, hi, spacing))) if ratio < 1e6 else ratio


def _box_count(lo, hi, spacing: float) -> float:
    return math.prod(_axis_count(float(lo[c]), float(hi[c]), spacing) for c in range(3))


def _box_area(e) -> float:
    x, y, z = (float(c) for c in e)
    return 2.0 * (x * y + y * z + x * z)


def _fluid_counts(scene: Scene, scene_dir: Path) -> dict[str, float]:
    """Particles by key: the sources' and all that the emitters add over the bake (none leaves).
    Ratios before powers: (r / s)^3 is finite where r^3 / s^3 underflows to 0 / 0."""
    s = scene.spacing
    counts = _emitted_counts(scene)
    for i, src in enumerate(scene.fluid.source):
        key = f"fluid.source[{i}]"
        if isinstance(src, BoxSource):
            counts[key] = _box_count(src.min, src.max, s)
        elif isinstance(src, SphereSource):
            q = src.radius / s
            counts[key] = _whole(4.0 / 3.0 * math.pi * q * q * q)
        else:
            counts[f"{key}.path"] = _mesh_source_count(scene_dir / src.path, f"{key}.path", s)
    return counts


# Mesh sources counted in this process, by file version and spacing: `capilla bake` prints its
# estimate and the bake's memory check estimates again, and the node count is the slow part.
_MESH_COUNTS: dict[tuple, float] = {}


def _mesh_source_count(path: Path, key: str, s: float) -> float:
    try:
        st = path.stat()
        tag = (str(path.resolve()), st.st_mtime_ns, st.st_size, s)
    except (OSError, RuntimeError):  # load_mesh says what is wrong with the file
        tag = None
    if tag is not None and tag in _MESH_COUNTS:
        return _MESH_COUNTS[tag]
    n = _mesh_count(load_mesh(path, key), s)
    if tag is not None:
        if len(_MESH_COUNTS) > 64:
            _MESH_COUNTS.clear()
        _MESH_COUNTS[tag] = n
    return n


def _mesh_count(mesh, s: float) -> float:
    """The nodes of the bake's lattice inside the mesh (sources.mesh_lattice) while its bounding
    box holds few enough, else its volume in particles."""
    lo, hi = mesh.bounds
    if _box_count(lo, hi, s) < EXACT_MESH_NODES_BELOW and mesh.is_watertight:
        return float(len(mesh_lattice(mesh, s)))
    # A Python float: numpy's would warn on stderr where the count overflows to inf.
    return _whole(float(abs(mesh.volume)) / s / s / s)


def _emitted_counts(scene: Scene) -> dict[str, float]:
    s = scene.spacing
    t_end = scene.frame_time(scene.scene.frames[1])
    rough: dict[str, float] = {}
    layers: list[float] = []
    for i, e in enumerate(scene.fluid.emitter):
        last = t_end if e.end is None else min(e.end, t_end)
        if isinstance(e, MeshEmitter):  # its rate's volume in particles, if it never fills
            layers.append(0.0)
            rough[f"fluid.emitter[{i}]"] = _whole(max(0.0, last - e.start) * e.rate / s / s / s)
            continue
        layers.append(math.pi * (e.radius / s) * (e.radius / s))
        rough[f"fluid.emitter[{i}]"] = _whole(layers[-1] * max(0.0, (last - e.start) * e.speed / s))
    if not rough:
        return {}
    if max(layers) > EXACT_LAYER_BELOW or sum(rough.values()) > EXACT_EMITTED_BELOW:
        return rough
    return {"fluid.emitter": float(emitted_particles(scene))}


def _boundary_counts(scene: Scene, scene_dir: Path) -> dict[str, float]:
    """From the area of each boundary; a box is clipped to the domain (plus h), as boundary.py
    keeps only the particles fluid can reach. Meshes count whole (an overestimate for a mesh
    larger than the domain)."""
    s, h = scene.spacing, scene.support_radius
    lo, hi = np.array(scene.scene.domain.min) - h, np.array(scene.scene.domain.max) + h
    counts = {}
    for i, b in enumerate(scene.boundary):
        key = f"boundary[{i}]"
        if isinstance(b, BoxBoundary) and b.keyframe:  # placed or moving: counted whole
            area = _box_area(float(b.max[c]) - float(b.min[c]) for c in range(3))
        elif isinstance(b, BoxBoundary):
            area = _box_area(np.clip(np.minimum(b.max, hi) - np.maximum(b.min, lo), 0.0, None))
        else:
            key += ".path"
            # A Python float: numpy's would warn on stderr where the count overflows to inf.
            area = float(load_mesh(scene_dir / b.path, key).area)
        counts[key] = _whole(SAMPLING_OVERHEAD * area / s / s)
    return counts


def estimate(scene: Scene, scene_dir: Path) -> MemoryEstimate:
    """Peak memory of baking `scene` (bytes), from its particle counts."""
    fluid = _fluid_counts(scene, scene_dir)
    boundary = _boundary_counts(scene, scene_dir)
    nf, nb = sum(fluid.values()), sum(boundary.values())
    weights = {k: FLUID_BYTES * n for k, n in fluid.items()}
    weights.update((k, BOUNDARY_BYTES * n) for k, n in boundary.items())
    largest = max(weights, key=weights.__getitem__) if weights else "fluid.particle_radius"
    emitted = sum(n for k, n in fluid.items() if k.startswith("fluid.emitter"))
    memory = BASE_BYTES + FLUID_BYTES * nf + BOUNDARY_BYTES * nb
    return MemoryEstimate(nf, nb, memory, largest, emitted)


def memory_limit_bytes() -> float:
    """The machine's physical memory, or the memory limit of this process's cgroup (v2, or v1)
    when lower: a farm job or container may get less than the machine has."""
    limit = oscompat.physical_memory()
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
    """Refuse (SceneError, exit 2) a scene that needs more memory than the machine has, naming
    the key of the part (source, emitter, boundary) with the most particles."""
    try:
        need = estimate(scene, scene_path.parent)
    except SceneError as e:  # mesh errors know the key, not the file
        raise SceneError(scene_path, e.key, e.problem) from None
    have = memory_limit_bytes()
    if need.bytes > have:
        amount = (
            f"about {need.bytes / 2**30:.1f} GiB of memory"
            if need.bytes < 1e30
            else "more memory than any machine has"
        )
        raise SceneError(
            scene_path,
            need.largest,
            f"this scene needs {amount} for {_counted(need.fluid_particles)} fluid and "
            f"{_counted(need.boundary_particles)} boundary particles of fluid.particle_radius = "
            f"{scene.fluid.particle_radius:g} m (the most of them here) but this machine has "
            f"{have / 2**30:.1f} GiB: use larger particles, a smaller fluid volume or a bigger "
            "machine",
        )
    return need


def _amount(n: float) -> str:
    if n >= 1e30 or not math.isfinite(n):
        return "more memory than any machine has"
    if n < 2**30:
        return f"about {n / 2**20:,.0f} MiB of memory"
    return f"about {n / 2**30:,.1f} GiB of memory"


def _counted(n: float) -> str:
    if not math.isfinite(n):
        return "too many to count"
    return f"{n:,.0f}" if n < 1e15 else f"{n:.2g}"
