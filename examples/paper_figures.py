"""The seed paper's drop-on-board figures (Liu et al., Figs. 1-4) and a dt / iterations plot, made
with capilla's own commands: bake, mesh, preview (software renderer) and plot.

- Figs. 1/3: examples/drop_on_board/scene_no_tension.toml (no surface tension, no adhesion);
  Figs. 2/4: examples/drop_on_board/scene.toml (cohesion = curvature = 4, adhesion 50); each at
  the same frames, as particles coloured by speed and as the meshed surface.
- The adaptive against fixed dt plots of the dam break, coarse (r = 0.2 m, dt_max 50 ms), through
  `capilla plot`.

    python examples/paper_figures.py [--out docs/figures] [--work /tmp/capilla_paper]
                                     [--frames 12,24,72] [--skip-dam-break]

Writes PNGs into --out (docs/paper.md shows them) and prints what it ran.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DROP = ROOT / "examples/drop_on_board"


def capilla(*args: str) -> None:
    cmd = [sys.executable, "-m", "plugin.cli", *args]
    print("$ capilla " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)


def drop_figures(out: Path, work: Path, frames: list[int]) -> None:
    last = max(frames)
    for name, scene in (("no_tension", "scene_no_tension.toml"), ("tension", "scene.toml")):
        cache = work / f"drop_{name}"
        shutil.rmtree(cache, ignore_errors=True)
        capilla(
            "bake",
            str(DROP / scene),
            "--cache",
            str(cache),
            "--frames",
            f"1:{last}",
            "--progress",
            "none",
        )
        capilla("mesh", str(cache), "--frames", ",".join(map(str, frames)), "--progress", "none")
        for f in frames:
            for show in ("particles", "surface"):
                capilla(
                    "preview",
                    str(cache),
                    "--frame",
                    str(f),
                    "--show",
                    show,
                    "--size",
                    "640x400",
                    "-o",
                    str(out / f"drop_{name}_{show}_{f:04d}.png"),
                )
        capilla("plot", str(cache), "-o", str(out / f"drop_{name}_stats.png"))


def dam_break_plots(out: Path, work: Path) -> None:
    scene = ROOT / "examples/dam_break/scene.toml"
    # dt_max 50 ms, so that the bounds (not dt_max) set dt at this resolution; the fixed dt is
    # the smallest the adaptive run took (3.47 ms).
    coarse = ["fluid.particle_radius=0.2", "scene.frames=[1, 49]", "time_step.dt_max=0.05"]
    for mode, extra in (
        ("adaptive", []),
        ("fixed", ['time_step.mode="fixed"', "time_step.dt=0.0035"]),
    ):
        cache = work / f"dam_{mode}"
        shutil.rmtree(cache, ignore_errors=True)
        sets = [a for kv in coarse + extra for a in ("--set", kv)]
        capilla("bake", str(scene), "--cache", str(cache), "--progress", "none", *sets)
        capilla("plot", str(cache), "-o", str(out / f"dam_break_coarse_{mode}_stats.png"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs/figures")
    ap.add_argument("--work", type=Path, default=Path("/tmp/capilla_paper"))
    ap.add_argument("--frames", default="12,24,72")
    ap.add_argument("--skip-dam-break", action="store_true")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    drop_figures(args.out, args.work, [int(f) for f in args.frames.split(",")])
    if not args.skip_dam_break:
        dam_break_plots(args.out, args.work)


if __name__ == "__main__":
    main()
