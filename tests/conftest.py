import subprocess
import sys
from pathlib import Path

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
