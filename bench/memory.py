"""Peak memory of real bakes against baker.memory's estimate, and how long a checkpoint takes.

Each case bakes two frames of a dam break in a fresh process (`capilla bake`) and reads that
process's peak resident set; the estimate is the one `capilla bake` checks before it starts.
Then it times write_checkpoint / read_checkpoint on the full dam break's state.
    python bench/memory.py [--cases 19k,40k,full] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from baker import bake as bake_module
from baker import memory, scene_io
from baker.cache import Cache
from baker.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples/dam_break/scene.toml"
CASES = {
    "19k": ["fluid.particle_radius=0.1"],
    "40k": ["fluid.source[0].max=[2.6, 3.2, 5.2]"],
    "full": [],
}
SHORT = ["scene.frames=[1, 2]"]


def peak_rss_of_bake(overrides: list[str], threads: int) -> float:
    """Peak RSS (bytes) of a `capilla bake` of the scene, run in a child of a fresh child."""
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "plugin.cli", "bake", str(SCENE), "--cache", f"{tmp}/c"]
        args += ["--progress", "none", "--threads", str(threads)]
        for o in overrides + SHORT:
            args += ["--set", o]
        probe = (
            "import resource, subprocess, sys; "
            f"r = subprocess.run({args!r}); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)"
        )
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
        if out.returncode:
            raise SystemExit(out.stderr)
        return float(out.stdout.split()[-1]) * 1024.0


def checkpoint_timing(repeats: int = 3) -> dict:
    scene, _ = scene_io.load(SCENE)
    sim = Simulation(scene, SCENE.parent)
    sim.step(scene.frame_time(2))
    acc = bake_module.FrameAccumulator()
    with tempfile.TemporaryDirectory() as tmp:
        cache = Cache(tmp)
        writes, reads = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            bake_module.write_checkpoint(cache, sim.state, 2, acc, "x")
            writes.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            state, *_ = bake_module.read_checkpoint(cache)
            reads.append(time.perf_counter() - t0)
        assert np.array_equal(state.x, sim.state.x)
        size = cache.checkpoint_path.stat().st_size
    return {
        "particles": len(sim.state.x),
        "checkpoint_mb": round(size / 1e6, 1),
        "write_s": round(min(writes), 3),
        "read_s": round(min(reads), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", default="19k,40k,full")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-checkpoint", action="store_true")
    args = ap.parse_args()
    for case in args.cases.split(","):
        scene, _ = scene_io.load(SCENE, CASES[case])
        est = memory.estimate(scene, SCENE.parent)
        peak = peak_rss_of_bake(CASES[case], args.threads)
        row = {
            "case": case,
            "fluid_estimated": est.fluid_particles,
            "boundary_estimated": est.boundary_particles,
            "estimate_mb": round(est.bytes / 1e6),
            "peak_rss_mb": round(peak / 1e6),
            "estimate_over_peak": round(est.bytes / peak, 2),
        }
        print(json.dumps(row), flush=True)
    if not args.no_checkpoint:
        print(json.dumps({"checkpoint": checkpoint_timing()}), flush=True)
    print(f"machine memory: {memory.memory_limit_bytes() / 2**30:.1f} GiB")


if __name__ == "__main__":
    main()
