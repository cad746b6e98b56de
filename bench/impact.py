"""A 5 mm water drop onto a wetting board at a low Weber number: does it spread, pull back and
stay on the board?

The drop (D_0 = 5 mm, R = --radii particle radii: 515 particles at 10 r, 2,109 at 16 r) starts a
spacing above a board of contact angle --theta, water's sigma and viscosity, gravity on, and
arrives at --weber; its base diameter (the first layer's radial extent), the particles on the
board and its centre's thickness are measured every 0.5 ms for --duration s
(tests/board_impact.py, which tests/test_impact.py asserts on). beta_max is compared with
Pasandideh-Fard et al. 1996 at the We and Re of the drop's mean speed on arrival.

    python bench/impact.py [--radii 10,16] [--weber 7] [--theta 90] [--duration 0.08]
                           [--viscosity 1e-6] [--friction 0,4e-5]
                           [--dials W,GAMMA] [--cfl 0.2] [--capillary 1] [--series]
                           [--sheet-tension 1] [--threads 1]

--dials replaces the board's (w, gamma / delta) from baker/wetting.py's dials with these (the
scene still says --theta; this process only), to run the weight in the normals or the adhesion
alone; --cfl and --capillary set time_step.cfl and time_step.capillary. --sheet-tension G turns
on the thin sheet's tension on the board (passes.thin_sheet_edge) at G times the spreading
coefficient's -S = sigma (1 - cos theta) (baker/wetting.py's SHEET_TENSION, off by default;
this process only).

Prints one line per run and a Markdown table; record it in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--radii", default="10,16", help="drop radius in particle radii")
    ap.add_argument("--weber", type=float, default=7.0)
    ap.add_argument("--theta", type=float, default=90.0, help="the board's contact_angle")
    ap.add_argument("--duration", type=float, default=0.08, help="s")
    ap.add_argument("--viscosity", type=float, default=1e-6, help="fluid.viscosity, m^2/s")
    ap.add_argument(
        "--friction", default="0", help="the board's friction, m^2/s (comma list; 0 free slip)"
    )
    ap.add_argument("--dials", help="W,GAMMA: the board's normal weight and adhesion / cohesion")
    ap.add_argument("--cfl", type=float, help="time_step.cfl")
    ap.add_argument("--capillary", type=float, help="time_step.capillary")
    ap.add_argument("--series", action="store_true", help="print the base over time")
    ap.add_argument("--sheet-tension", type=float, help="the thin sheet's tension, times -S")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from common import use_threads

    use_threads(args.threads)
    import board_impact
    from board_impact import wetting_impact

    override(board_impact, args)

    rows = []
    cases = [(float(f), float(r)) for f in args.friction.split(",") for r in args.radii.split(",")]
    for friction, radius in cases:
        m = wetting_impact(
            radius, args.weber, args.theta, args.duration, 0.0005, args.viscosity, friction
        )
        m["friction"] = friction
        rows.append(m)
        print({k: v for k, v in m.items() if k != "series"}, flush=True)
        if args.series:
            for t, base, on, centre in m["series"][::4]:
                print(
                    f"  t {1e3 * t:5.1f} ms  base/D0 {base / m['d0']:.2f}  on {on}"
                    f"  centre {centre / m['spacing']:.1f} s"
                )
    print()
    print(
        "| friction m^2/s | R | particles | We | Re | beta_max | Pasandideh-Fard | at ms "
        "| recoil | at ms | kept | thinnest centre (spacings) | steps | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in rows:
        print(
            f"| {m['friction']:g} | {m['radius']:g} r | {m['particles']} | {m['weber']:.1f} "
            f"| {m['reynolds']:.0f} "
            f"| {m['beta_max']:.2f} | {m['beta_pf']:.2f} | {1e3 * m['t_max']:.1f} "
            f"| {100 * m['recoil']:.0f} % | {1e3 * m['t_recoil']:.1f} | {100 * m['kept']:.1f} % "
            f"| {m['thinnest']:.1f} | {m['steps']} | {m['cpu_s']:.0f} |"
        )


def override(board_impact, args) -> None:
    """--dials, --cfl, --capillary and --sheet-tension, in this process only: wetting.dials
    answers the given pair, the scene builder adds the time-step keys, and
    wetting.SHEET_TENSION is set."""
    from baker import wetting

    if args.sheet_tension is not None:
        wetting.SHEET_TENSION = args.sheet_tension
    if args.dials:
        w, gamma = (float(v) for v in args.dials.split(","))
        wetting.dials = lambda _theta: (w, gamma)
    keys = {k: v for k, v in (("cfl", args.cfl), ("capillary", args.capillary)) if v is not None}
    if keys:
        build = board_impact.wetting_drop_scene
        board_impact.wetting_drop_scene = lambda *a: build(*a) | {"time_step": keys}


if __name__ == "__main__":
    # baker from the repository root; the scene and its measurements from tests/board_impact.py.
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    main()
