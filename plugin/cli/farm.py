"""`capilla farm wedge`: one bake per combination of --vary values, on Dask (plugin/farm/)."""

from __future__ import annotations

import argparse
import sys

from plugin.cli import add_progress_flag

EXIT_SOME_FAILED = 3


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "farm",
        help="farm work on Dask: wedges of bakes",
        description="Spread bakes over a Dask cluster (a local one, or a scheduler's workers).",
    )
    sub = p.add_subparsers(dest="farm_command", required=True, parser_class=type(p))
    w = sub.add_parser(
        "wedge",
        help="bake every combination of --vary values, each into its own cache",
        description="Bake the scene once per combination of the --vary values (their cartesian "
        "product) into OUT/<key>-<value>_.../, optionally mesh and export each, render a "
        "preview of each last frame, and write OUT/wedge.json and OUT/index.html. A re-run "
        "skips finished combinations and resumes the others from their checkpoints.",
    )
    w.add_argument("scene", help="scene file (TOML or JSON)")
    w.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="KEY=V1,V2,...",
        help="a scene key (as for bake --set) and its values; repeat for more keys",
    )
    w.add_argument("--out", metavar="DIR", help="wedge folder (default: SCENE_DIR/wedge)")
    where = w.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (e.g. tcp://host:8786) whose workers see the scene and DIR",
    )
    where.add_argument(
        "--workers", type=int, default=2, metavar="N", help="local worker processes (default 2)"
    )
    w.add_argument(
        "--threads-per-bake",
        type=int,
        default=1,
        metavar="T",
        help="threads each bake uses (default 1); the same T gives the same bits as a serial bake",
    )
    w.add_argument("--mesh", action="store_true", help="mesh each cache after its bake")
    w.add_argument("--export", action="store_true", help="export each cache to USD")
    add_progress_flag(w)
    w.set_defaults(run=run_wedge)


def run_wedge(args: argparse.Namespace) -> int:
    from plugin.tools.guards import os_errors

    with os_errors(f"capilla farm wedge {args.scene}"):
        return _wedge(args)


def _wedge(args: argparse.Namespace) -> int:
    from plugin.farm.wedge import Work, combinations, parse_vary, wedge
    from plugin.progress import Progress

    total = len(combinations(parse_vary(args.vary)))
    progress = Progress(args.progress, total, "wedge", unit="bake")

    def on_done(rec: dict) -> None:
        note = " (already done)" if rec.get("skipped") else ""
        if rec.get("resumed_from_frame"):
            note = f" (resumed from the checkpoint at frame {rec['resumed_from_frame']})"
        progress.advance(
            "combination",
            status=f"{rec['name']}: {rec['status']}{note}",
            name=rec["name"],
            result=rec["status"],
            error=rec.get("error", ""),
        )
        if rec["status"] == "failed" and progress.mode != "json":
            print(f"capilla: {rec['name']} failed: {rec.get('error', '')}", file=sys.stderr)

    try:
        doc = wedge(
            args.scene,
            args.vary,
            out=args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            work=Work(args.threads_per_bake, args.mesh, args.export),
            on_done=on_done,
        )
    except BaseException:
        progress.close(ok=False)
        raise
    recs = doc["combinations"]
    failed = [r for r in recs if r["status"] != "done"]
    for r in recs:
        if "renamed_from" in r:
            values = ", ".join(f"{k}={v}" for k, v in r["values"].items())
            print(
                f"capilla: warning: {values} makes the folder name {r['renamed_from']}, as other "
                f"values do; its cache is {r['name']}",
                file=sys.stderr,
            )
    progress.close(combinations=len(recs), failed=len(failed))
    if progress.mode != "json":
        skipped = sum(1 for r in recs if r.get("skipped"))
        print(
            f"wedge of {len(recs)}: {len(recs) - len(failed)} done ({skipped} already were), "
            f"{len(failed)} failed; report in {doc['out']}/index.html"
        )
    return EXIT_SOME_FAILED if failed else 0
