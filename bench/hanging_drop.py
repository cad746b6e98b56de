"""A drop hanging under a board: which sizes stay and which fall, against Young-Laplace's limit.

The reference is the largest drop any static shape holds under a flat ceiling of the board's
contact angle (tests/wetting_measures.py pendant_limit, in capillary lengths l_c): its volume,
volume-equivalent radius R_c, base radius, and the Tate-style line hold 2 pi a sin(theta) it
falls short of. Each run is tests/wetting_measures.py hanging_drop: a drop of --radius particle
radii (water's sigma, r = 0.125 mm) wets the board without gravity for 8 capillary times,
gravity grows over 6 to the Bond number of R = SIZE R_c and holds 6 more; printed are the
particles on the board (within 1.5 spacings) and those fallen (over 3 R below it or out of the
domain) after each capillary time of the hold. The critical size lies between the largest SIZE
that stays (nothing fallen and the board still wet at the end) and the smallest that does not
(a drop whose base has left the board has let go, even before it is 3 R down).

    python bench/hanging_drop.py [--angle 60] [--radius 10] [--sizes 0.45,0.55,0.6,0.65,0.7,1.4]
                                 [--feedback 0.5]

--feedback G runs the experiment of wetting_measures.install_load_feedback (the first layer pulled
to the board by G times its pressure deficit against the layer above): not the model.

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--angle", type=float, default=60.0)
    parser.add_argument("--radius", type=int, default=10, help="particle radii")
    parser.add_argument("--sizes", default="0.45,0.55,0.6,0.65,0.7,1.4", help="R / R_c")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--feedback", type=float, default=0.0, help="the first layer's load feedback (0: off)"
    )
    args = parser.parse_args(argv)
    sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "bench")]
    from common import cpu_model, use_threads

    use_threads(args.threads)
    import wetting_measures as wm

    if args.feedback:
        wm.install_load_feedback(args.feedback, -1.0)
    limit = wm.pendant_limit(args.angle)
    print(
        f"Young-Laplace at {args.angle:g} degrees: volume {limit['volume']:.3f} l_c^3, "
        f"R_c {limit['radius']:.3f} l_c (Bond {limit['radius'] ** 2:.3f}), base "
        f"{limit['base']:.3f}, height {limit['height']:.3f}, Tate-style hold "
        f"{limit['tate']:.3f} l_c^3 ({limit['volume'] / limit['tate']:.2f} of it); {cpu_model()}"
    )
    rows = []
    for size in (float(x) for x in args.sizes.split(",")):
        bond = (size * limit["radius"]) ** 2
        start = time.perf_counter()
        run = wm.hanging_drop(args.angle, args.radius, bond)
        seconds = time.perf_counter() - start
        stays = run["fallen"][-1] == 0 and run["wet"][-1] > 0  # still on the board
        print(
            f"R = {size:g} R_c (Bond {bond:.3f}): wet {run['wet']} fallen {run['fallen']} "
            f"({run['steps']} steps, {seconds:.0f} s)",
            flush=True,
        )
        rows.append((size, bond, run, "stays" if stays else "falls"))
    print("\n| R / R_c | Bond | n | on the board after each t_c | fallen after each t_c | |")
    print("|---|---|---|---|---|---|")
    for size, bond, run, verdict in rows:
        wet = " ".join(map(str, run["wet"]))
        fallen = " ".join(map(str, run["fallen"]))
        print(f"| {size:g} | {bond:.3f} | {run['n']} | {wet} | {fallen} | {verdict} |")


if __name__ == "__main__":
    main()
