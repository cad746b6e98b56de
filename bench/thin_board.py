"""A ball of fluid fired at a thin board: does the wall hold by itself, or only through the net?

The scene (a ball of 515 particles fired straight down at a board `thickness` spacings thick, or
`--plane`: an open mesh square) and the measurements (particles that crossed, the net's work,
the closest approach) are tests/board_impact.py's; its docstring says what each one is.

`--no-net` runs with the net off (solver.COLLISION_GAP set to -inf in this process only): what the
pressure solve does alone; `--gap G` runs the net at G spacings instead of 0.5 (this process only).

    python bench/thin_board.py [--thickness 1,2,4] [--speeds 2,5,10] [--radius 0.001]
                               [--cfl 0.2,0.6] [--no-net | --both] [--plane] [--gravity]
                               [--gap 0.5] [--threads 1]

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--thickness", default="1,2,4", help="board thicknesses in spacings")
    ap.add_argument("--speeds", default="2,5,10", help="m/s")
    ap.add_argument("--radius", type=float, default=0.001, help="particle radius r, m")
    ap.add_argument("--cfl", default="0.2", help="time_step.cfl values (0.2 is the default)")
    ap.add_argument("--no-net", action="store_true", help="collision safety net off")
    ap.add_argument("--both", action="store_true", help="each case with the net and without")
    ap.add_argument("--plane", action="store_true", help="also the open plane mesh (no net)")
    ap.add_argument("--gravity", action="store_true")
    ap.add_argument("--gap", type=float, help="solver.COLLISION_GAP in spacings (0.5 in baker)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    from board_impact import fire

    if args.gap is not None:
        from baker import solver

        solver.COLLISION_GAP = args.gap
    nets = (True, False) if args.both else (not args.no_net,)
    cases = [
        (float(t), float(v), net, False, float(c))
        for c in args.cfl.split(",")
        for v in args.speeds.split(",")
        for t in args.thickness.split(",")
        for net in nets
    ]
    if args.plane:
        cases += [
            (0.0, float(v), False, True, float(c))
            for c in args.cfl.split(",")
            for v in args.speeds.split(",")
        ]
    rows = []
    for t, v, net, plane, c in cases:
        m = fire(args.radius, t, v, net, plane, args.gravity, c)
        rows.append(m)
        print(m, flush=True)
    print()
    print(
        "| board (spacings) | v m/s | cfl | net | crossed mid-plane | below at end | net moves "
        "(most in a step) | share of impact particle-steps | closest approach (spacings) "
        "| steps | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for m in rows:
        print(
            f"| {m['thickness']} | {m['speed']:g} | {m['cfl']:g} | {'on' if m['net'] else 'off'} "
            f"| {m['crossed']} of {m['particles']} | {m['below_at_end']} "
            f"| {m['kept_out_total']:,} ({m['kept_out_max']}) | {100 * m['kept_out_share']:.2f} % "
            f"| {m['closest']:+.2f} | {m['steps']} | {m['cpu_s']:.1f} |"
        )


if __name__ == "__main__":
    # baker from the repository root; the scene and its measurements from tests/board_impact.py,
    # which tests/test_thin_board.py asserts on.
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    main()
