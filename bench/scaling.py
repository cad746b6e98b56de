"""Where the second core goes: each pass of a step timed on 1 and 2 threads, with whether it runs
in parallel at all (a Numba prange pass) or serially (a serial Numba function, NumPy on whole
arrays, Python between the passes).

The same steps from the same state (kept after a warm-up step that compiles everything) are run
in rounds alternating the thread counts (1, 2, 1, 2, ...), so that a change of load or steal
hits both alike. Each timed callable is charged its exclusive time (its own time less that of
the timed callables it calls), so the rows add up to the step. Per row: kind (prange, serial
numba, numpy), calls a step, wall and CPU ms a step (CPU: every thread of this process; the
median over rounds) on each thread count, the two-thread speed-up of its wall time and the CPU
time two threads spend on it over one thread's (above 1: work added by sharing, such as memory
bandwidth, false sharing or spinning). Then the serial share of the one-thread step, the
speed-up Amdahl's law allows with it, and the step's measured speed-up. Wall-clock speed-ups
mean something only on a quiet machine: the load average and the steal share of each round are
printed beside them.

    python bench/scaling.py [--size full|40k|slice] [--steps 5] [--rounds 2] [--json] [--src DIR]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "2")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# --src DIR: import baker from DIR (e.g. `git archive main baker | tar -x -C DIR`), to time
# another version beside this one.
if "--src" in sys.argv:
    sys.path.insert(0, sys.argv[sys.argv.index("--src") + 1])

import numba  # noqa: E402
from common import cpu_model, cpu_times, steal_share  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DAM_BREAK = ROOT / "examples/dam_break/scene.toml"
SIZES = {
    "full": [],  # 151,725 fluid particles
    "40k": ["fluid.source[0].max=[1.7, 12.0, 2.2]"],  # bench/bake.py's 40K block
    # A 1.2 m slice of the full block in a tank as wide: 14K particles, the same depth.
    "slice": [
        "fluid.source[0].max=[2.6, 1.2, 5.2]",
        "boundary[0].max=[12.0, 1.2, 8.0]",
        "scene.domain.max=[12.1, 1.3, 8.1]",
    ],
}


class Profile:
    """Exclusive wall and CPU time per timed callable, and its calls."""

    def __init__(self):
        self.wall = defaultdict(float)
        self.cpu = defaultdict(float)
        self.calls = defaultdict(int)
        self.kind: dict[str, str] = {}
        self._stack: list[list[float]] = []

    def reset(self) -> None:
        self.wall.clear()
        self.cpu.clear()
        self.calls.clear()

    def wrap(self, name: str, kind: str, fn):
        self.kind[name] = kind
        stack = self._stack

        def timed(*args, **kwargs):
            frame = [time.perf_counter(), time.process_time(), 0.0, 0.0]
            stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                stack.pop()
                wall = time.perf_counter() - frame[0]
                cpu = time.process_time() - frame[1]
                self.wall[name] += wall - frame[2]
                self.cpu[name] += cpu - frame[3]
                self.calls[name] += 1
                if stack:
                    stack[-1][2] += wall
                    stack[-1][3] += cpu

        timed.__wrapped__ = fn
        return timed


def _numba_kind(fn) -> str | None:
    """prange or serial numba for a Numba entry point (one Python calls); None otherwise
    (inline helpers are compiled into their callers and cannot be timed)."""
    opts = getattr(fn, "targetoptions", None)
    if opts is None or opts.get("inline", "never") != "never":
        return None
    return "prange" if opts.get("parallel") else "serial numba"


def instrument(profile: Profile) -> None:
    """Wrap every Numba entry point of the step's modules, the NumPy helpers and the step's own
    methods, in every module that holds a reference to them."""
    from baker import grid, moving, passes, solver

    try:
        from baker import arrays  # the parallel whole-array helpers, where they exist
    except ImportError:
        arrays = None
    numba_modules = tuple(m for m in (grid, passes, moving, arrays) if m is not None)
    modules = (*numba_modules, solver)
    wrapped = {}
    for mod in numba_modules:
        for name, fn in list(vars(mod).items()):
            kind = _numba_kind(fn)
            if kind:
                wrapped[id(fn)] = profile.wrap(name, kind, fn)
    for mod in (passes,):  # NumPy functions the step calls through the module
        for name in ("footprints", "footprint_pinning"):
            fn = getattr(mod, name)
            wrapped[id(fn)] = profile.wrap(name, "numpy", fn)
    for name in ("neighbour_pairs",):
        fn = getattr(grid, name)
        wrapped[id(fn)] = profile.wrap(name, "numpy", fn)
    for name in ("take_rows", "max_norm", "bounds", "rows_changed", "over_rho2") if arrays else ():
        fn = getattr(arrays, name)  # the Python around their prange kernels
        wrapped[id(fn)] = profile.wrap(name, "numpy", fn)
    fn = solver._fastest
    wrapped[id(fn)] = profile.wrap("_fastest", "numpy", fn)
    for mod in modules:
        for name, fn in list(vars(mod).items()):
            if id(fn) in wrapped:
                setattr(mod, name, wrapped[id(fn)])
    methods = [
        (grid.NeighbourGrid, "__init__", "NeighbourGrid"),
        (moving.Walls, "pairs", "Walls.pairs"),
        (solver.FluidState, "permute", "FluidState.permute"),
        (solver.FluidState, "_take", "FluidState._take"),
    ]
    methods += [
        (solver.Simulation, name, name)
        for name in (
            "step",
            "_neighbours",
            "_step_size",
            "_pressure_walls",
            "_solve_pressure",
            "_keep_out",
            "_remove_outside_domain",
        )
        if hasattr(solver.Simulation, name)
    ]
    for cls, name, label in methods:
        setattr(cls, name, profile.wrap(label, "numpy", getattr(cls, name)))


def one_round(sim, state0, steps: int, profile: Profile) -> dict:
    """`steps` steps from state0; the profile's exclusive times a step, the step's own wall and
    CPU time a step, the load and the steal share."""
    sim.state = copy.deepcopy(state0)
    profile.reset()
    load0 = os.getloadavg()[0]
    ticks0 = cpu_times()
    t0, c0 = time.perf_counter(), time.process_time()
    iterations = 0
    for _ in range(steps):
        iterations += sim.step(10.0).iterations
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ticks1 = cpu_times()
    return {
        "threads": numba.get_num_threads(),
        "step_ms": 1000 * wall / steps,
        "step_cpu_ms": 1000 * cpu / steps,
        "iterations": iterations / steps,
        "wall_ms": {k: 1000 * v / steps for k, v in profile.wall.items()},
        "cpu_ms": {k: 1000 * v / steps for k, v in profile.cpu.items()},
        "calls": {k: v / steps for k, v in profile.calls.items()},
        "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "steal": round(steal_share(ticks0, ticks1), 4),
    }


def medians(rounds: list[dict], key: str) -> dict[str, float]:
    names = set().union(*(r[key] for r in rounds))
    return {k: statistics.median(r[key].get(k, 0.0) for r in rounds) for k in names}


def report(profile: Profile, rounds: list[dict]) -> dict:  # long: one table and its summary
    """The per-pass table and the summary, printed; returned as a dict."""
    by = {
        t: [r for r in rounds if r["threads"] == t] for t in sorted({r["threads"] for r in rounds})
    }
    one, two = by.get(1, []), by.get(max(by), [])
    w1, c1 = medians(one, "wall_ms"), medians(one, "cpu_ms")
    w2, c2 = medians(two, "wall_ms"), medians(two, "cpu_ms")
    calls = medians(one, "calls")
    step1 = statistics.median(r["step_ms"] for r in one)
    step2 = statistics.median(r["step_ms"] for r in two)
    print(
        f"\n{'pass':28} {'kind':12} {'calls':>6} {'1t ms':>8} {'1t cpu':>8} {'2t ms':>8} "
        f"{'2t cpu':>8} {'speed-up':>8} {'cpu 2t/1t':>9} {'cpu share':>9}"
    )
    rows = []
    cpu1 = statistics.median(r["step_cpu_ms"] for r in one)
    for name in sorted(c1, key=lambda k: -c1[k]):
        row = {
            "pass": name,
            "kind": profile.kind[name],
            "calls": calls[name],
            "wall_1t_ms": w1[name],
            "cpu_1t_ms": c1[name],
            "wall_2t_ms": w2.get(name, 0.0),
            "cpu_2t_ms": c2.get(name, 0.0),
            # Of the one-thread step's CPU time: the work, whatever the load (a loaded
            # machine stretches wall time by the time the process waits for a core).
            "share_1t": c1[name] / cpu1,
        }
        row["speedup"] = row["wall_1t_ms"] / max(row["wall_2t_ms"], 1e-9)
        row["cpu_ratio"] = row["cpu_2t_ms"] / max(row["cpu_1t_ms"], 1e-9)
        rows.append(row)
        print(
            f"{name[:28]:28} {row['kind']:12} {row['calls']:6.1f} {row['wall_1t_ms']:8.2f} "
            f"{row['cpu_1t_ms']:8.2f} {row['wall_2t_ms']:8.2f} {row['cpu_2t_ms']:8.2f} "
            f"{row['speedup']:8.2f} {row['cpu_ratio']:9.2f} {row['share_1t']:9.1%}"
        )
    serial = sum(r["share_1t"] for r in rows if r["kind"] != "prange")
    summary = {
        "step_1t_ms": step1,
        "step_2t_ms": step2,
        "step_cpu_1t_ms": cpu1,
        "step_cpu_2t_ms": statistics.median(r["step_cpu_ms"] for r in two),
        "speedup": step1 / step2,
        "serial_share_1t": serial,
        "amdahl_bound": 1.0 / (serial + (1.0 - serial) / 2.0),
        "iterations": one[0]["iterations"],
        "loads": [r["load"] for r in rounds],
        "steal": [r["steal"] for r in rounds],
    }
    print(
        f"\nstep: 1 thread {step1:.1f} ms, 2 threads {step2:.1f} ms: speed-up "
        f"{summary['speedup']:.2f}; CPU ms a step {cpu1:.1f} and "
        f"{summary['step_cpu_2t_ms']:.1f}; serial share of the 1-thread step's CPU time "
        f"{serial:.1%} (Amdahl's "
        f"bound on 2 threads {summary['amdahl_bound']:.2f}); {summary['iterations']:.2f} "
        f"iterations a step; loads {summary['loads']}; steal {summary['steal']}"
    )
    return {"rows": rows, "summary": summary}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="full", choices=sorted(SIZES))
    ap.add_argument("--steps", type=int, default=5, help="steps a round")
    ap.add_argument("--rounds", type=int, default=2, help="rounds per thread count")
    ap.add_argument("--warm-steps", type=int, default=3, help="steps before the timed state")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--json", action="store_true", help="also print the result as JSON")
    ap.add_argument("--src", help="import baker from this folder (read before argparse)")
    args = ap.parse_args()

    from baker import scene_io
    from baker.solver import Simulation

    scene, _ = scene_io.load(DAM_BREAK, SIZES[args.size])
    sim = Simulation(scene, DAM_BREAK.parent)
    for _ in range(args.warm_steps):  # compile (or load the cache), and leave the start
        sim.step(10.0)
    state0 = copy.deepcopy(sim.state)
    profile = Profile()
    instrument(profile)
    threads = [int(t) for t in args.threads.split(",")]
    print(
        json.dumps(
            {
                "cpu": cpu_model("unknown"),
                "size": args.size,
                "fluid": len(sim.state.x),
                "boundary": sim.boundary.count,
                "threading_layer": numba.threading_layer(),
                "baker": str(Path(sys.modules["baker"].__file__).parent),
                "load": os.getloadavg(),
            }
        ),
        flush=True,
    )
    rounds = []
    for _ in range(args.rounds):
        for t in threads:
            numba.set_num_threads(t)
            rounds.append(one_round(sim, state0, args.steps, profile))
            r = rounds[-1]
            print(
                json.dumps(
                    {k: r[k] for k in ("threads", "step_ms", "step_cpu_ms", "load", "steal")}
                ),
                flush=True,
            )
    result = report(profile, rounds)
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
