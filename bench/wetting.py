"""Sessile drops on a board of each contact angle: the angle set against the angle reached.

A ball of 10 r or 16 r (515 or 2,109 particles at r = 0.125 mm, water's sigma) is set one
spacing above a board whose `contact_angle` is each angle in --angles, at Bond number 0.2, and
settles for --units capillary times sqrt(rho R^3 / sigma); the cap's angle and base radius are
measured from a sphere fit to the outer particles (tests/wetting_measures.py), averaged over the
last three capillary times. The last column is the cost of a step against the same drop on a
board without a contact angle (same steps, same thread count).

With --calibrate W,W,... it runs the solid's normal weight w itself (baker/wetting.py's
dials, the adhesion along its path) instead of an angle: the table CALIBRATION holds.

With --tilt F,F,... it runs the tilted drop instead (tests/wetting_measures.py tilted_drift: a
10 r drop at 90 degrees with 20 degrees of hysteresis on a no-slip board at Bond number 1,
tilted to each fraction F of Furmidge's angle after settling) and prints how far its centre has
moved after each capillary time; --hysteresis sets the board's (0: none).

With --load B,B,... it loads a drop on a board of the first of --angles (tests/wetting_measures.py
loaded_drop): sessile at Bond number B, or hanging at -B where B < 0, then takes the load off; it
prints the angle read, the angle with gravity's flattening or stretch of the shape taken out
(true_angle: the exact drop's angle that reads the same), the first layer, and both again
unloaded: whether the contact angle is the wall's alone.

    python bench/wetting.py [--angles 30,60,90,120,150] [--radii 10,16] [--units 12]
                            [--calibrate -1,-0.5,0,1,2,3,3.5,4] [--threads 1]
    python bench/wetting.py --tilt 0.6,0.8,1,1.25,1.6 [--hysteresis 20] [--units 9]
    python bench/wetting.py --load 0,0.1,0.2,0.5,-0.05,-0.1,-0.19 --angles 60 --radii 10

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(theta: float | None, radius: float, units: int, weight: float | None = None) -> dict:
    """A sessile drop on a board of contact angle theta (None: none), or, with `weight`, of
    that normal weight w (the scene then says 90 degrees and the dials are replaced)."""
    from baker import wetting
    from tests import wetting_measures as wm
    from tests.tension_measures import make_sim

    if weight is not None:
        wetting.dials = lambda _theta: wetting.along_path(weight)
        theta = 90.0
    sim = make_sim(wm.sessile_scene(theta, radius))
    volume = len(sim.state.x) * sim.scene.spacing**3
    start = time.perf_counter()
    angles, bases = wm.settle_measuring(sim, radius, units)
    seconds = time.perf_counter() - start
    reached = sum(angles[-3:]) / 3
    return {
        "n": len(sim.state.x),
        "reached": reached,
        "base_ratio": (
            sum(bases[-3:]) / 3 / wm.cap_base_radius(volume, theta) if theta else float("nan")
        ),
        "steps": sim.state.steps,
        "step_ms": 1e3 * seconds / sim.state.steps,
        "history": angles,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--angles", default="30,60,90,120,150")
    ap.add_argument("--radii", default="10,16")
    ap.add_argument("--units", type=int, default=12)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--calibrate", help="normal weights w to run instead of angles")
    ap.add_argument("--tilt", help="fractions of Furmidge's angle to tilt a drop to")
    ap.add_argument("--hysteresis", type=float, default=20.0)
    ap.add_argument("--load", help="Bond numbers to load a drop with (< 0: hanging)")
    ap.add_argument("--feedback", type=float, default=0.0, help="with --load: the experiment's G")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    import numba

    numba.set_num_threads(args.threads)
    if args.calibrate:
        calibrate([float(v) for v in args.radii.split(",")], args.calibrate, args.units)
        return
    if args.load:
        theta = float(args.angles.split(",")[0])
        loads([float(v) for v in args.radii.split(",")], theta, args.load, args.feedback)
        return
    if args.tilt:
        tilted([float(v) for v in args.tilt.split(",")], args.hysteresis, args.units)
        return
    rows = []
    for radius in (float(v) for v in args.radii.split(",")):
        bare = run(None, radius, args.units)
        print(f"R = {radius:g} r, no contact angle: {bare['reached']:.1f} degrees", flush=True)
        for theta in (float(v) for v in args.angles.split(",")):
            got = run(theta, radius, args.units)
            cost = got["step_ms"] / bare["step_ms"]
            line = " ".join(f"{a:.0f}" for a in got["history"])
            print(f"R = {radius:g} r, set {theta:g}: reached {got['reached']:.1f} ({line})")
            rows.append((radius, got["n"], theta, got, cost))
    print("\n| R | particles | angle set | reached | base / cap's | steps | ms/step | cost |")
    print("|---|---|---|---|---|---|---|---|")
    for radius, n, theta, got, cost in rows:
        print(
            f"| {radius:g} r | {n} | {theta:g} | {got['reached']:.1f} | "
            f"{got['base_ratio']:.2f} | {got['steps']} | {got['step_ms']:.2f} | {cost:.2f} |"
        )


def calibrate(radii: list[float], weights: str, units: int) -> None:
    print("| w | " + " | ".join(f"{r:g} r" for r in radii) + " |")
    print("|---|" + "---|" * len(radii))
    for weight in (float(v) for v in weights.split(",")):
        got = [run(None, radius, units, weight)["reached"] for radius in radii]
        print(f"| {weight:g} | " + " | ".join(f"{a:.1f}" for a in got) + " |", flush=True)


def loads(radii: list[float], theta: float, bonds: str, feedback: float = 0.0) -> None:
    """The drop on a board of contact angle theta under each load (tests/wetting_measures.py
    loaded_drop): a Bond number B >= 0 is a sessile drop at B, B < 0 a drop hanging at -B. Its
    angle read, and with gravity's flattening or stretch of the shape taken out (true_angle),
    the first layer's particles, and the same after the load is switched off. `feedback`: the
    experiment of wetting_measures.install_load_feedback at that gain (0: the model as it is)."""
    sys.path.insert(0, str(ROOT / "tests"))  # wetting_measures' hanging scene imports its peers
    from tests import wetting_measures as wm

    print("| R | Bond | hanging | read | without the shape's | first layer | unloaded | first |")
    print("|---|---|---|---|---|---|---|---|")
    for radius in radii:
        for bond in (float(v) for v in bonds.split(",")):
            hang, b = bond < 0, abs(bond)
            if feedback:  # the wrapper is per board side: installed afresh for each run
                import tension_measures

                from baker import passes

                saved = passes.nonpressure_acceleration, tension_measures.make_sim
                wm.install_load_feedback(feedback, -1.0 if hang else 1.0)
            got = wm.loaded_drop(theta, radius, b, hang)
            if feedback:
                passes.nonpressure_acceleration, tension_measures.make_sim = saved
            true = wm.true_angle(got["loaded"], b, radius, hang) if b > 0 else got["loaded"]
            print(
                f"| {radius:g} r | {b:g} | {'yes' if hang else 'no'} | {got['loaded']:.1f} | "
                f"{true:.1f} | {got['first_loaded']} | {got['unloaded']:.1f} | "
                f"{got['first_unloaded']} |",
                flush=True,
            )


def tilted(fractions: list[float], hysteresis: float, units: int) -> None:
    """The tilted drop at each fraction of Furmidge's angle: its centre's drift (spacings) after
    each capillary time, and over the last two (a pinned drop's is near 0)."""
    from tests import wetting_measures as wm

    print("| tilt / Furmidge's | hysteresis | drift after each capillary time | last two |")
    print("|---|---|---|---|")
    for fraction in fractions:
        drift = wm.tilted_drift(fraction, hysteresis, run_units=units)
        line = " ".join(f"{d:.2f}" for d in drift)
        creep = drift[-1] - drift[-3]
        print(f"| {fraction:g} | {hysteresis:g} | {line} | {creep:.2f} |", flush=True)


if __name__ == "__main__":
    main()
