"""The `capilla` command. Each group of subcommands lives in a module of this package
(bake.py, mesh.py, cache.py, farm.py) that
registers its parsers; this file only parses, dispatches and turns known errors into messages and
exit statuses (0 done, 2 bad input, 3 simulation failed, 130 interrupted, 141 the reader
of stdout went away)."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from plugin.errors import EXIT_INTERRUPTED, EXIT_PIPE, exit_status
from plugin.progress import MODES

SUBCOMMAND_MODULES = ("plugin.cli.bake", "plugin.cli.mesh", "plugin.cli.cache", "plugin.cli.farm")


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
    # SIGINT is how a DCC and a farm stop any command (exit 130, nothing half-written), as the
    # bake's own handler does: a parent that ignores it (a script's `&` job, a pytest-xdist
    # worker) would otherwise pass the ignoring on and leave `capilla mesh` deaf to it.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("capilla: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `capilla scene-docs | head`: the reader of stdout has gone
        _stdout_to_null()
        print("capilla: stopped: the reader of the output closed the pipe", file=sys.stderr)
        return EXIT_PIPE
    except Exception as err:  # noqa: BLE001 - known errors become messages, the rest re-raise
        status = exit_status(err)
        if status is None:
            raise
        if getattr(args, "progress", None) == "json":
            import json

            print(json.dumps({"event": "error", "message": str(err), "status": status}), flush=True)
        print(f"capilla: error: {err}", file=sys.stderr)
        return status


def _stdout_to_null() -> None:
    """Point stdout at /dev/null: the interpreter's last flush of what is still buffered would
    meet the closed pipe again and print a warning of its own."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, sys.stdout.fileno())
    os.close(null)


if __name__ == "__main__":
    sys.exit(main())
