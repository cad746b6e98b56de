"""Does a bake recover after sharing its cores? For each Numba threading layer: a small scene
steps alone, then while other processes keep every core busy for a while, then alone again; the
step rate after the load must come back to within 20 % of the rate before it.

Measured here (../shared/NOTES.md): under TBB a 1,024-particle bake that shared both cores with two
busy processes for 25 s went on at a tenth of its rate afterwards, its threads spinning in
sched_yield; OpenMP and workqueue recovered at once. baker/__init__.py therefore puts OpenMP
first. Each layer runs in its own process (the layer is fixed when numba starts).

    .venv/bin/python bench/contention.py [--layers default,omp,workqueue,tbb] [--threads 2]
        [--load-seconds 25] [--measure-seconds 5] [--busy 2]
Prints one JSON line per layer and a table. On a machine that other work shares, "alone" is only
as alone as the machine is: the load average is printed with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples/cube_to_sphere/scene.toml"
BUSY = "import time\nend = time.time() + {s}\nwhile time.time() < end:\n    pass\n"
RECOVERED = 0.8  # after / before


def steps_per_second(sim, seconds: float) -> tuple[float, int]:
    """Step (towards a far target, so no frame landing) for `seconds`; steps per wall second."""
    t0 = time.perf_counter()
    n = 0
    while time.perf_counter() - t0 < seconds:
        sim.step(sim.state.t + 1.0)
        n += 1
    return n / (time.perf_counter() - t0), n


def worker(args) -> dict:
    import numba

    from baker import scene_io
    from baker.solver import Simulation

    numba.set_num_threads(args.threads)
    scene, _ = scene_io.load(SCENE, ["time_step.dt_max=0.0005"])
    sim = Simulation(scene, SCENE.parent)
    sim.step(1.0)  # compile / load the cache
    load_before = os.getloadavg()[0]
    before, _ = steps_per_second(sim, args.measure_seconds)
    busy = [
        subprocess.Popen([sys.executable, "-c", BUSY.format(s=args.load_seconds)])
        for _ in range(args.busy)
    ]
    during, _ = steps_per_second(sim, args.load_seconds)
    for proc in busy:
        proc.wait()
    after, _ = steps_per_second(sim, args.measure_seconds)
    return {
        "layer": numba.threading_layer(),
        "requested": args.worker,
        "threads": numba.get_num_threads(),
        "fluid": len(sim.state.x),
        "steps_per_s_before": before,
        "steps_per_s_during": during,
        "steps_per_s_after": after,
        "after_over_before": after / before,
        "recovered": after >= RECOVERED * before,
        "load_before": round(load_before, 2),
        "load_after": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--layers", default="default,omp,workqueue,tbb")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--load-seconds", type=float, default=25.0)
    ap.add_argument("--measure-seconds", type=float, default=5.0)
    ap.add_argument("--busy", type=int, default=2, help="busy processes during the load phase")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args)), flush=True)
        return
    rows = []
    for layer in args.layers.split(","):
        env = dict(os.environ)
        env.pop("NUMBA_THREADING_LAYER", None)
        env.pop("NUMBA_THREADING_LAYER_PRIORITY", None)
        if layer != "default":  # default: what baker/__init__.py chooses
            env["NUMBA_THREADING_LAYER"] = layer
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", layer]
        cmd += ["--threads", str(args.threads), "--busy", str(args.busy)]
        cmd += ["--load-seconds", str(args.load_seconds)]
        cmd += ["--measure-seconds", str(args.measure_seconds)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
        if out.returncode != 0:
            print(json.dumps({"requested": layer, "error": out.stderr.strip()[-500:]}), flush=True)
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        print(json.dumps(row), flush=True)
        rows.append(row)
    print(
        f"\n{'requested':10} {'layer':10} {'before':>8} {'during':>8} {'after':>8} "
        f"{'after/before':>12}  load before/after (steps/s)"
    )
    for r in rows:
        print(
            f"{r['requested']:10} {r['layer']:10} {r['steps_per_s_before']:8.1f} "
            f"{r['steps_per_s_during']:8.1f} {r['steps_per_s_after']:8.1f} "
            f"{r['after_over_before']:12.2f}  {r['load_before']}/{r['load_after']}"
            + ("" if r["recovered"] else "  NOT RECOVERED")
        )


if __name__ == "__main__":
    main()
