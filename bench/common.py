"""Helpers the bench scripts share (run as `python bench/<script>.py`, so this imports as
`common`)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

# The folder under which the bench keeps the venvs of the tools it compares against.
VENVS_ENV = "CAPILLA_BENCH_VENVS"


def use_threads(threads: int) -> None:
    """Numba with `threads` threads: NUMBA_NUM_THREADS (unless set) before numba is imported."""
    os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
    import numba

    numba.set_num_threads(threads)


def cpu_model(fallback: str | None = None) -> str:
    """/proc/cpuinfo's model name; else `fallback` (platform.processor() when None)."""
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() if fallback is None else fallback


def venv_folder(name: str) -> Path:
    """Where the bench keeps the venv `name` of a tool it compares against (SPlisHSPlasH,
    splashsurf): under $CAPILLA_BENCH_VENVS when set, else bench/.venvs/, which git ignores; so
    nothing is written outside the repository unless asked."""
    root = os.environ.get(VENVS_ENV)
    return (Path(root) if root else Path(__file__).resolve().parent / ".venvs") / name


def cpu_times() -> list[int]:
    """The machine's CPU clock ticks so far, /proc/stat's first line: user nice system idle iowait
    irq softirq steal (zeros where there is no /proc/stat)."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return [0] * 8
    return fields + [0] * (8 - len(fields))


def steal_share(before: list[int], after: list[int]) -> float:
    """The hypervisor's share of the machine's CPU time between two cpu_times() readings (a shared
    host slows wall clocks, not CPU clocks: read wall ratios with it)."""
    spent = [b - a for a, b in zip(before, after, strict=True)]
    return spent[7] / max(sum(spent), 1)
