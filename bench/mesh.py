"""Meshing benchmark: one 153K-particle dam-break-like frame through capilla's meshing, stage by
stage, and the same particles through splashsurf (pysplashsurf, in its own venv:
bench/.venvs/splashsurf, or under $CAPILLA_BENCH_VENVS).

    .venv/bin/python bench/mesh.py [CACHE [--frame N]] [--repeat 3] [--no-splashsurf]
                                   [--attributes]
    .venv/bin/python bench/mesh.py CACHE --every-frame [--repeat 3]

--every-frame meshes every frame of CACHE (in memory and to bench/out), best of --repeat passes
over the frames, and prints seconds per frame (mean, median, max, by stage) with the machine's
CPU model, Numba threads, load and steal share over the run.

Without CACHE it synthesises the frame: a jittered lattice (spacing 2r, r = 0.05 m) of exactly
153,600 particles filling an 8 x 4 m block whose free surface slopes from 8 m down to 1.6 m, with
a surge-like velocity field; --attributes gives its particles an age, a source and a colour
(random), which the mesh's vertices then carry. Prints a JSON object, then a table.

capilla's run is what `capilla mesh` does for a frame (meshing/run.py's mesh_frame: the .vdb
file's bytes encoded in surface_from_particles, beside the vertex work, so "surface_total"
holds them; then write_frame writes both files, fsynced); splashsurf's is its reconstruction in
memory, on as many threads as there are CPUs (RAYON_NUM_THREADS), as capilla's Numba. The two
alternate, and each run's CPU time (every thread of its process) is reported beside its wall
time: on a shared machine the CPU ratio is the steadier one. The run fails (exit 1) unless
capilla's mesh is closed and its volume is within 1 % of the particle volume (synthetic frame)
and of splashsurf's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from common import cpu_times, steal_share, venv_folder

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from baker.cache import baked_frames, read_frame, read_manifest  # noqa: E402
from meshing.run import grid_metadata, write_frame  # noqa: E402
from meshing.surface import Settings, surface_from_particles  # noqa: E402

OUT = ROOT / "bench" / "out"
VENV = venv_folder("splashsurf")

SPLASHSURF_CHILD = r"""
import json, sys, time
import numpy as np
import pysplashsurf
p = np.load(sys.argv[1]).astype(np.float64)
r, repeat = float(sys.argv[2]), int(sys.argv[3])
times, cpu = [], []
for _ in range(repeat):
    t, c = time.perf_counter(), time.process_time()
    rec = pysplashsurf.reconstruct_surface(
        p, particle_radius=r, smoothing_length=2.0, cube_size=0.5, iso_surface_threshold=0.6
    )  # lengths in multiples of the particle radius (0.14.1.0)
    times.append(time.perf_counter() - t)
    cpu.append(time.process_time() - c)
m = rec.mesh
v = np.asarray(m.vertices, dtype=np.float64)
f = np.asarray(m.triangles, dtype=np.int64)
vol = float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6)
problems = pysplashsurf.check_mesh_consistency(m, rec.grid, check_closed=True, check_manifold=True)
print(json.dumps({
    "version": getattr(pysplashsurf, "__version__", "0.14.1.0"),
    "seconds": min(times), "all_seconds": times, "cpu_seconds": cpu[times.index(min(times))],
    "vertices": len(v), "triangles": len(f),
    "volume": abs(vol), "closed_manifold": problems is None,
}))
"""


def dam_break_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    r, d = 0.05, 0.1
    length, width, h0 = 8.0, 4.0, 8.0
    axes = [np.arange(d / 2, length, d), np.arange(d / 2, width, d), np.arange(d / 2, h0, d)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p = p[p[:, 2] < h0 * (1 - 0.8 * p[:, 0] / length)]
    p = p + np.random.default_rng(seed).uniform(-0.05 * d, 0.05 * d, p.shape)
    v = np.zeros_like(p)
    v[:, 0] = 0.5 + 0.6 * p[:, 0]
    v[:, 2] = -0.3 * (h0 - p[:, 2]) / h0
    return p.astype(np.float32), v.astype(np.float32), r


def synthetic_attributes(n: int, seed: int = 1) -> dict[str, np.ndarray]:
    """Per-particle age (s), source and colour, as a bake with emitters writes them, so the
    vertices' attributes are meshed too (meshing/surface.py's vertex_attributes)."""
    rng = np.random.default_rng(seed)
    return {
        "age": rng.uniform(0.0, 2.0, n).astype(np.float32),
        "source": rng.integers(0, 3, n).astype(np.int32),
        "color": rng.uniform(0.0, 1.0, (n, 3)).astype(np.float32),
    }


def from_cache(cache: str, frame: int | None) -> tuple[np.ndarray, np.ndarray, float]:
    manifest = read_manifest(cache)
    frames = baked_frames(cache)
    if frame is None:  # the frame with the most particles
        frame = max(frames, key=lambda f: len(read_frame(cache, f)["position"]))
    data = read_frame(cache, frame)
    return data["position"], data["velocity"], float(manifest["particle_radius"])


def capilla_once(p, v, settings: Settings, attributes=None) -> tuple[dict, object, int]:
    """Particles to both files, as `capilla mesh` writes a frame (meshing/run.py's mesh_frame:
    the .vdb file encoded beside the vertex work, then write_frame: normals, fsync and rename);
    stage seconds and the run's CPU seconds (every thread of this process)."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    fs = surface_from_particles(p, v, settings, attributes, grid_metadata(settings))
    t1 = time.perf_counter()
    write_frame(OUT / "capilla_fluid.vdb", OUT / "capilla_fluid.ply", fs, settings)
    t2 = time.perf_counter()
    run = {
        "distance_field": fs.stats["distance_field_s"],
        "band": fs.stats.get("band_s", 0.0),
        "grid": fs.stats["grid_s"],
        "mesh": fs.stats["mesh_s"],
        "write": t2 - t1,
        "surface_total": t1 - t0,
        "total": t2 - t0,
        "cpu_total": time.process_time() - c0,
    }
    return run, fs, (OUT / "capilla_fluid.vdb").stat().st_size


def machine() -> dict:
    import numba

    model = next(
        (line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if "model name" in line),
        platform.processor(),
    )
    return {
        "cpu": model,
        "cpus": os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "python": platform.python_version(),
    }


def every_frame(cache: str, settings: Settings, repeat: int) -> dict:
    """Each frame of `cache` through surface_from_particles and the two writes, best of
    `repeat` passes; seconds per frame and the band's statistics."""
    frames = baked_frames(cache)
    data = {f: read_frame(cache, f) for f in frames}
    best: dict[int, dict] = {}
    load, before = os.getloadavg()[0], cpu_times()
    for _ in range(repeat):
        for f in frames:
            run, fs, _ = capilla_once(data[f]["position"], data[f]["velocity"], settings)
            run["band"] = fs.stats.get("band_s", 0.0)
            run["eikonal_failures"] = fs.stats.get("eikonal_failures")
            if f not in best or run["total"] < best[f]["total"]:
                best[f] = run
    after = cpu_times()
    totals = np.array([best[f]["total"] for f in frames])
    stages = ("distance_field", "band", "grid", "mesh", "write")
    return {
        "bench": "mesh --every-frame",
        "source": f"cache {cache}",
        "frames": len(frames),
        "voxel_size": settings.voxel_size,
        "seconds_per_frame": {
            "mean": round(float(totals.mean()), 4),
            "median": round(float(np.median(totals)), 4),
            "max": round(float(totals.max()), 4),
            **{k: round(float(np.mean([best[f][k] for f in frames])), 4) for k in stages},
        },
        # crossing voxels outside OpenVDB's eikonal range, summed (None: a band without the check)
        "eikonal_failures": sum(best[f]["eikonal_failures"] or 0 for f in frames)
        if all(best[f]["eikonal_failures"] is not None for f in frames)
        else None,
        "machine": {
            **machine(),
            "load_average_before_after": [round(load, 2), round(os.getloadavg()[0], 2)],
            "steal_share": round(steal_share(before, after), 4),
        },
    }


def print_every_frame(cache: str, voxel_size: float | None, repeat: int) -> int:
    settings = Settings.default(float(read_manifest(cache)["particle_radius"]), voxel_size)
    first = read_frame(cache, baked_frames(cache)[0])
    surface_from_particles(first["position"], first["velocity"], settings)  # compile / load
    print(json.dumps(every_frame(cache, settings, repeat), indent=1))
    return 0


def capilla_summary(runs: list, fs, vdb_size: int) -> dict:
    import trimesh

    best = min(runs, key=lambda r: r["total"])
    m = trimesh.Trimesh(fs.vertices, fs.faces, process=False)
    return {
        "seconds": {k: round(x, 4) for k, x in best.items()},
        "all_total_seconds": [round(r["total"], 4) for r in runs],
        "vertices": fs.stats["vertices"],
        "triangles": fs.stats["triangles"],
        "watertight": bool(m.is_watertight),
        "euler_number": int(m.euler_number),
        "volume": round(fs.stats["volume"], 4),
        "active_voxels": fs.stats["active_voxels"],
        "bricks": fs.stats["bricks"],
        "evaluated_bricks": fs.stats["evaluated_bricks"],
        "candidate_bricks": fs.stats["candidate_bricks"],
        "surface_particles": fs.stats["surface_particles"],
        "vdb_mb": round(vdb_size / 1e6, 2),
    }


def compare(capilla: dict, sruns: list[dict]) -> dict:
    """splashsurf's best run and the time ratios: wall time of the best runs (in memory, and
    against capilla with both files written) and CPU time of those runs."""
    s = dict(min(sruns, key=lambda x: x["seconds"]))
    s["volume"] = round(s["volume"], 4)
    s["seconds"] = round(s["seconds"], 4)
    s["cpu_seconds"] = round(s["cpu_seconds"], 4)
    s["all_seconds"] = [round(x["seconds"], 4) for x in sruns]
    c = capilla["seconds"]
    return {
        "splashsurf": s,
        "ratio_splashsurf_over_capilla": round(s["seconds"] / c["surface_total"], 3),
        "ratio_splashsurf_over_capilla_with_write": round(s["seconds"] / c["total"], 3),
        "cpu_ratio_splashsurf_over_capilla_with_write": round(s["cpu_seconds"] / c["cpu_total"], 3),
    }


# The mesh must be closed, and enclose the particles' volume within this share: a lattice of
# spacing 2r fills count x (2r)^3 (the surface radius is set for that, meshing/surface.py).
VOLUME_TOLERANCE = 0.01


def checks(result: dict) -> dict:
    """The checks a run must pass: capilla's mesh closed, its volume within VOLUME_TOLERANCE of
    the particle volume (synthetic frame only: a baked frame packs tighter) and, with
    splashsurf, of splashsurf's volume."""
    c = result["capilla"]
    out = {"capilla_watertight": bool(c["watertight"])}
    if result["source"].startswith("synthetic"):
        share = c["volume"] / result["particle_volume"] - 1
        out["volume_within_1%_of_particle_volume"] = abs(share) <= VOLUME_TOLERANCE
    if "splashsurf" in result:
        share = c["volume"] / result["splashsurf"]["volume"] - 1
        out["volume_within_1%_of_splashsurf"] = abs(share) <= VOLUME_TOLERANCE
        out["splashsurf_closed_manifold"] = bool(result["splashsurf"]["closed_manifold"])
    return out


def ensure_splashsurf() -> Path:
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    ok = subprocess.run([str(py), "-c", "import pysplashsurf"], capture_output=True)
    if ok.returncode != 0:
        subprocess.run(
            [str(py), "-m", "pip", "install", "-q", "pysplashsurf==0.14.1.0"], check=True
        )
    return py


def run_splashsurf(r: float) -> dict:
    py = ensure_splashsurf()
    env = dict(os.environ, RAYON_NUM_THREADS=str(os.cpu_count() or 2))
    res = subprocess.run(
        [str(py), "-c", SPLASHSURF_CHILD, str(OUT / "bench_particles.npy"), str(r), "1"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("cache", nargs="?", help="a baked cache (default: a synthetic frame)")
    ap.add_argument("--frame", type=int, help="frame of CACHE (default: the largest)")
    ap.add_argument("--voxel-size", type=float, help="default: half the particle radius")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each tool; the best is kept")
    ap.add_argument("--no-splashsurf", action="store_true")
    ap.add_argument(
        "--attributes", action="store_true", help="give the particles age, source and colour"
    )
    ap.add_argument("--every-frame", action="store_true", help="every frame of CACHE, timed")
    return ap


def main() -> int:
    ap = parser()
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    if args.every_frame:
        if not args.cache:
            ap.error("--every-frame needs a CACHE")
        return print_every_frame(args.cache, args.voxel_size, args.repeat)
    if args.cache:
        p, v, r = from_cache(args.cache, args.frame)
        source = f"cache {args.cache}"
    else:
        p, v, r = dam_break_frame()
        source = "synthetic dam-break-like block (jittered lattice, sloped free surface)"
    settings = Settings.default(r, args.voxel_size)
    attributes = synthetic_attributes(len(p)) if args.attributes else None
    surface_from_particles(p[:2000], v[:2000], settings)  # load the compiled kernels
    if not args.no_splashsurf:
        np.save(OUT / "bench_particles.npy", p)
    load_before, before = os.getloadavg(), cpu_times()
    # The two tools alternate, so a busy machine slows both alike; the best run of each is kept.
    runs, sruns = [], []
    for _ in range(args.repeat):
        run, fs, size = capilla_once(p, v, settings, attributes)
        runs.append(run)
        if not args.no_splashsurf:
            sruns.append(run_splashsurf(r))
    after = cpu_times()
    result = {
        "bench": "mesh",
        "source": source,
        "particles": int(len(p)),
        "attributes": sorted(attributes or ()),
        "particle_radius": r,
        "voxel_size": settings.voxel_size,
        "particle_volume": round(len(p) * (2 * r) ** 3, 4),
        "machine": {
            **machine(),
            "platform": platform.platform(),
            "load_average_before_after": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
            "steal_share": round(steal_share(before, after), 4),
        },
        "capilla": capilla_summary(runs, fs, size),
    }
    if sruns:
        result.update(compare(result["capilla"], sruns))
    result["checks"] = checks(result)
    print(json.dumps(result, indent=1))
    c = result["capilla"]
    print()
    print(f"{len(p)} particles, r = {r} m, voxel {settings.voxel_size} m ({source})")
    print(f"{'stage':<28}{'seconds':>10}")
    for k in ("distance_field", "grid", "mesh", "write", "surface_total", "total"):
        print(f"  capilla {k:<19}{c['seconds'][k]:>10.3f}")
    if "splashsurf" in result:
        print(f"  splashsurf reconstruct     {result['splashsurf']['seconds']:>10.3f}")
    print(f"{'':<28}{'triangles':>10}{'closed':>8}{'volume/particle volume':>24}")
    pv = result["particle_volume"]
    closed = c["watertight"]
    print(f"  {'capilla':<26}{c['triangles']:>10}{str(closed):>8}{c['volume'] / pv:>24.3f}")
    if "splashsurf" in result:
        s = result["splashsurf"]
        print(
            f"  {'splashsurf':<26}{s['triangles']:>10}{str(s['closed_manifold']):>8}"
            f"{s['volume'] / pv:>24.3f}"
        )
        print(
            f"splashsurf / capilla time: {result['ratio_splashsurf_over_capilla']:.2f}x "
            f"({result['ratio_splashsurf_over_capilla_with_write']:.2f}x with capilla's write; "
            f"CPU time {result['cpu_ratio_splashsurf_over_capilla_with_write']:.2f}x)"
        )
    failed = [k for k, ok in result["checks"].items() if not ok]
    if failed:
        print(f"FAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
