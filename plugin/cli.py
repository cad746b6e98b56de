"""The `capilla` command. Each group of subcommands lives in a `plugin/cli_*.py` module that
registers its parsers; this file only parses, dispatches and turns known errors into messages and
exit statuses (0 done, 2 bad input, 3 simulation failed, 130 interrupted)."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from plugin.errors import EXIT_INTERRUPTED, UsageError, exit_status
from plugin.progress import MODES

SUBCOMMAND_MODULES = ("plugin.cli_bake", "plugin.cli_mesh", "plugin.cli_cache")


_SIMPLE_RANGE = re.compile(r"^\s*(\d+)\s*[:-]\s*(\d+)\s*$")
MAX_FRAME = 1048574  # Blender's last frame; keeps a typo like 1-100000000 from filling memory


def parse_frame_set(text: str) -> list[int]:
    """Frames named on the command line, sorted: `A:B` (inclusive), `N`, or a VFX frame set as
    fileseq reads it (`1-72`, `1-72x2` every second frame, `1-10,20-30`)."""
    if any(int(n) > MAX_FRAME for n in re.findall(r"\d+", text)):
        raise UsageError(f"--frames {text!r}: frame numbers go up to {MAX_FRAME}")
    simple = _SIMPLE_RANGE.match(text)
    if simple:
        first, last = int(simple[1]), int(simple[2])
        if first > last:
            raise UsageError(f"--frames {text!r}: the first frame is after the last")
        return list(range(first, last + 1))
    import fileseq  # only commands given a frame set pay for it

    try:
        named = set(fileseq.FrameSet(text.strip()))
    except (fileseq.ParseException, ValueError, TypeError):
        named = set()  # fileseq's own message quotes its grammar: too long to be of use
    if not named or "." in text or any(f != int(f) for f in named):
        raise UsageError(
            f"--frames {text!r}: expected A:B, N or a frame set of whole frames such as 1-72x2 "
            "(every second frame) or 1-10,20-30"
        )
    frames = sorted(int(f) for f in named)
    if frames[0] < 0:
        raise UsageError(f"--frames {text!r}: frame numbers are not negative")
    return frames


def parse_frames(text: str) -> tuple[int, int]:
    """A contiguous range (`A:B`, `N`, `A-B`) as (first, last), for commands that need every
    frame between two (a bake cannot skip frames)."""
    frames = parse_frame_set(text)
    if frames != list(range(frames[0], frames[-1] + 1)):
        raise UsageError(f"--frames {text!r}: needs a range without gaps, e.g. 1:48")
    return frames[0], frames[-1]


def add_progress_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--progress",
        choices=MODES,
        default="auto",
        help="auto: a bar on a terminal; json: one JSON object per line (for DCC tools)",
    )


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own usage errors: exit 2, no traceback
        self.print_usage(sys.stderr)
        print(f"capilla: error: {message}", file=sys.stderr)
        raise SystemExit(2)


class _VersionAction(argparse.Action):
    """`--version` from the installed package's metadata, read only when asked for."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            text = version("capilla")
        except PackageNotFoundError:  # a source tree that was never installed
            text = "unknown (not installed)"
        print(f"capilla {text}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="capilla", description="Surface-tension liquid baker (IISPH).")
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("capilla: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 - known errors become messages, the rest re-raise
        status = exit_status(err)
        if status is None:
            raise
        if getattr(args, "progress", None) == "json":
            import json

            print(json.dumps({"event": "error", "message": str(err), "status": status}), flush=True)
        print(f"capilla: error: {err}", file=sys.stderr)
        return status


if __name__ == "__main__":
    sys.exit(main())
