"""Isotropic (Zhu & Bridson) against anisotropic (Yu & Turk) kernels: errors on the shapes of
tests/anisotropic_measures.py (a jittered sheet two spacings thick, four seeds; a lattice drop of
radius 12 r) and the meshing time of a dam-break-like frame (bench/mesh.py's shape, scaled).

    .venv/bin/python bench/anisotropic.py [--threads 1] [--scale 0.5] [--repeat 3]

Prints the machine, then a Markdown table (errors in r and degrees; seconds best of --repeat,
after a warm-up call that compiles).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np
from common import cpu_model, use_threads

ROOT = Path(__file__).resolve().parents[1]
KERNELS = ("isotropic", "anisotropic")


def dam_break(scale: float, seed: int = 0) -> np.ndarray:
    """bench/mesh.py's frame at `scale` of its 8 x 4 x 8 m: a lattice (spacing 0.1 m) under a
    sloping free surface, jittered by 0.05 spacing."""
    d = 0.1
    length, width, h0 = 8.0 * scale, 4.0 * scale, 8.0 * scale
    axes = [np.arange(d / 2, length, d), np.arange(d / 2, width, d), np.arange(d / 2, h0, d)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p = p[p[:, 2] < h0 * (1 - 0.8 * p[:, 0] / length)]
    p = p + np.random.default_rng(seed).uniform(-0.05 * d, 0.05 * d, p.shape)
    return p.astype(np.float32)


def timed(p: np.ndarray, settings, repeat: int) -> tuple[float, float, dict]:
    """Best of `repeat`: wall seconds, this process's CPU seconds (less sensitive to a loaded
    machine: time waiting for a core is not counted) and the frame's stats."""
    from meshing.surface import surface_from_particles

    v = np.zeros_like(p)
    surface_from_particles(p[:64], v[:64], settings)  # compile
    best, cpu, stats = float("inf"), float("inf"), {}
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fs = surface_from_particles(p, v, settings)
        wall, used = time.perf_counter() - t0, time.process_time() - c0
        if wall < best:
            best, stats = wall, fs.stats
        cpu = min(cpu, used)
    return best, cpu, stats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    use_threads(args.threads)
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    from anisotropic_measures import measure_drop, measure_sheet, settings

    from meshing import anisotropic

    S_MIN = anisotropic.S_MIN
    # label, kernel, the floor on the scaled eigenvalues, the centres' smoothing lambda: the two
    # kernels as shipped, then the paper's own clamp (no floor) and its smoothing, for the
    # deviations docs/method.md gives
    VARIANTS = (
        ("isotropic", "isotropic", S_MIN, 0.0),
        ("anisotropic", "anisotropic", S_MIN, 0.0),
        ("anisotropic, the paper's clamp (no floor)", "anisotropic", 0.0, 0.0),
        ("anisotropic, lambda 0.25", "anisotropic", S_MIN, 0.25),
        ("anisotropic, lambda 0.5", "anisotropic", S_MIN, 0.5),
        ("anisotropic, lambda 0.9", "anisotropic", S_MIN, 0.9),
    )

    load = os.getloadavg()
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, "
          f"{os.cpu_count()} CPUs, {args.threads} Numba thread(s), load {load[0]:.2f}")  # fmt: skip
    frame = dam_break(args.scale)
    rows = {}
    for label, k, s_min, lam in VARIANTS:
        anisotropic.S_MIN = s_min  # read by kernels_for at each call
        anisotropic.calibration.cache_clear()
        chosen = dataclasses.replace(settings(k), centre_smoothing=lam)
        sheets = [measure_sheet(chosen, seed) for seed in range(4)]
        sheet = {key: np.mean([s[key] for s in sheets]) for key in sheets[0]}
        sheet_worst = {key: max(s[key] for s in sheets) for key in sheets[0]}
        drop = measure_drop(chosen)
        timing = timed(frame, chosen, args.repeat) if label in KERNELS else None
        rows[label] = (sheet, sheet_worst, drop, timing)
    anisotropic.S_MIN = S_MIN
    print(f"\nframe: {len(frame)} particles; load after {os.getloadavg()[0]:.2f}\n")
    print("| kernel | sheet distance mean / max (r) | sheet normal mean / max (deg) "
          "| drop distance mean / max (r) | drop normal mean / max (deg) | drop volume "
          "| frame s wall / CPU (distance field) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for k, (s, w, d, timing) in rows.items():
        sec = "-"
        if timing:
            wall, cpu, st = timing
            sec = f"{wall:.2f} / {cpu:.2f} ({st['distance_field_s']:.2f})"
        print(
            f"| {k} | {s['distance_mean']:.3f} / {w['distance_max']:.3f} "
            f"| {s['normal_mean']:.2f} / {w['normal_max']:.2f} "
            f"| {d['distance_mean']:.3f} / {d['distance_max']:.3f} "
            f"| {d['normal_mean']:.2f} / {d['normal_max']:.2f} | {d['volume_ratio']:.3f} "
            f"| {sec} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
