import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
ROOT = Path(__file__).resolve().parents[1]


def run_capilla(*args: str, cwd: Path | None = None, timeout: float = 300):
    """`capilla ARGS` in a subprocess, as a user runs it; returns the CompletedProcess."""
    return subprocess.run(
        [sys.executable, "-m", "plugin.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=timeout,
    )


@pytest.fixture
def one_thread():
    """Numba on one thread for the test: a few-hundred-particle step is a few milliseconds split
    over ~20 parallel regions, which a shared machine makes many times slower on two threads;
    results are bitwise the same at any thread count."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
