"""Errors that reach the user as a message and an exit status, never as a traceback."""

from __future__ import annotations

from baker.errors import BakeError, CacheError, CacheInUse, Interrupted, SceneError

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_FAILED = 3
EXIT_INTERRUPTED = 130
EXIT_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a tool its closed pipe stopped


class UsageError(Exception):
    """Bad arguments or settings on the command line (exit 2)."""


def exit_status(err: BaseException) -> int | None:
    """The exit status for an error the user should see as a message, else None."""
    if isinstance(err, SceneError | CacheError | CacheInUse | UsageError):
        return EXIT_BAD_INPUT
    if isinstance(err, BakeError):  # DiskFull included
        return EXIT_FAILED
    if isinstance(err, KeyboardInterrupt | Interrupted):
        return EXIT_INTERRUPTED
    return None
