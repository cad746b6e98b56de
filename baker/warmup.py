"""Compile every Numba kernel once, so that the first bake or mesh of a fresh install does not.

`make setup` runs `python -m baker.warmup`: a drop of a few hundred particles on a box with
cohesion, curvature, adhesion and friction, under a pane with a contact angle and its hysteresis
and beside a deforming board, takes a few steps (every pass of the step, with the argument types
a bake uses; one of them with the tension implicit), and its particles are meshed once with each
kernel (isotropic and anisotropic). The kernels are cached on disk (cache=True): in the package's
__pycache__ folders, or where NUMBA_CACHE_DIR points when the package is installed read-only
(README). With a warm cache this takes a few seconds.

`python -m baker.warmup --meshing` compiles only the meshing kernels, on a ball of particles: the
Blender extension runs it beside the first bake of an install, so that the first Load does not
wait for the compiler after the bake already did. With `--bytecode` it then writes the bytecode of
every module a bake and a Load import as hash-checked .pyc files (PEP 552): Blender extracts the
extension's wheels again whenever it syncs them (an update, a factory reset), which gives their
files new times, and the .pyc files an import writes, checked by time, would then be compiled
again by the next bake; hash-checked ones stay valid while the source is the same.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

SCENE = """
[scene]
name = "warmup"
fps = 100
frames = [1, 2]
domain = { min = [-0.5, -0.5, -0.2], max = [0.5, 0.5, 0.8] }

[fluid]
particle_radius = 0.025
surface_tension = { cohesion = 1.0, curvature = 1.0 }

[[fluid.source]]
shape = "sphere"
center = [0.0, 0.0, 0.2]
radius = 0.12

[[boundary]]
name = "floor"
shape = "box"
min = [-0.3, -0.3, -0.1]
max = [0.3, 0.3, 0.0]
adhesion = 1.0
friction = 0.01

[[boundary]]
name = "pane"
shape = "box"
min = [-0.3, -0.3, 0.45]
max = [0.3, 0.3, 0.5]
contact_angle = 60
contact_angle_hysteresis = 20
"""


def meshing_only() -> int:
    import numpy as np

    from meshing import surface

    t0 = time.perf_counter()
    r = 0.025
    axis = np.arange(-6, 7) * 2 * r
    p = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    p = p[np.linalg.norm(p, axis=1) < 0.12]
    surface.surface_from_particles(p, np.zeros_like(p), surface.Settings.default(r))
    print(f"warmup: meshing kernels ready in {time.perf_counter() - t0:.1f} s")
    return 0


# What a bake and a Load import on Blender's Python (the modules these import come with them).
BAKE_AND_LOAD_MODULES = (
    "plugin.cli",
    "plugin.cli.bake",
    "plugin.cli.mesh",
    "plugin.cli.cache",
    "baker.bake",
    "meshing.run",
    "plugin.export.usd",
)


def hash_checked_bytecode() -> int:
    """Import what a bake and a Load import, then write each imported module's bytecode as a
    hash-checked .pyc where the import system looks for it (PYTHONPYCACHEPREFIX when set)."""
    import importlib
    import importlib.util
    import py_compile

    t0 = time.perf_counter()
    for name in BAKE_AND_LOAD_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:  # a part this install lacks (USD): the bake imports it just as late
            pass
    written = 0
    for module in list(sys.modules.values()):
        source = getattr(module, "__file__", None)
        if not source or not source.endswith(".py"):
            continue
        try:
            py_compile.compile(
                source,
                cfile=importlib.util.cache_from_source(source),
                doraise=True,
                invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH,
            )
            written += 1
        except (OSError, py_compile.PyCompileError):  # a read-only or odd file: left as it is
            pass
    print(f"warmup: {written} modules' bytecode in {time.perf_counter() - t0:.1f} s")
    return 0


def _deforming_board(folder: Path) -> str:
    """A board beside the drop that rises as it is squashed (a vertex animation of two poses):
    the riding kernel and the moving walls' grid. Returns its [[boundary]] table."""
    import trimesh

    from baker import deform_file

    board = trimesh.creation.box(extents=(0.2, 0.2, 0.05))
    board.apply_translation((0.35, 0.0, 0.05))
    board.export(folder / "board.ply")
    lift = board.vertices * (1.0, 1.0, 0.8) + (0.0, 0.0, 0.05)
    deform_file.save(folder / "board.npz", [0.0, 0.02], [board.vertices, lift], board.faces)
    return (
        '\n[[boundary]]\nname = "squashed"\nshape = "mesh"\npath = "board.ply"\n'
        'deform = "board.npz"\n'
    )


def main() -> int:
    if sys.argv[1:2] == ["--meshing"]:
        status = meshing_only()
        return hash_checked_bytecode() if sys.argv[2:] == ["--bytecode"] else status
    t0 = time.perf_counter()
    from baker import scene_io
    from baker.solver import Simulation

    with tempfile.TemporaryDirectory(prefix="capilla-warmup-") as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(SCENE + _deforming_board(Path(tmp)))
        scene, _ = scene_io.load(path)
        sim = Simulation(scene, path.parent)
        for _ in range(3):
            sim.step(0.01)
        # The implicit tension's solve (baker/implicit_tension.py), on the same scene.
        implicit, _ = scene_io.load(path, ["fluid.surface_tension.solver=implicit"])
        Simulation(implicit, path.parent).step(0.01)
        from baker.wetness import touched

        touched(sim.walls.x, sim.state.x, sim.h)  # the wetness map's gather
        from baker import arrays

        arrays.warm()  # the whole-array kernels a large bake uses (the drop is too small)
        baked = time.perf_counter() - t0
        from meshing import surface

        for kernel in ("isotropic", "anisotropic"):
            settings = surface.Settings.default(scene.fluid.particle_radius, kernel=kernel)
            surface.surface_from_particles(sim.state.x, sim.state.v, settings)
    print(
        f"warmup: baker kernels ready in {baked:.1f} s, meshing in "
        f"{time.perf_counter() - t0 - baked:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
