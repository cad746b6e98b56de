"""The README's commands, as a newcomer runs them: `make demo` in a fresh clone, twice (the demo
frees its own earlier cache, including the preview it wrote into it), and what "What the demo
writes" lists is there. `make test` is what CI runs on this very suite, so it is not run here.

The clone is a copy of the files git tracks, as they are in this working tree (so it tests what
is here, committed or not); it borrows this checkout's .venv, whose stamp matches the copied
pyproject.toml, so `make setup` finds it current and installs nothing, with the copy first on
PYTHONPATH. `make test` runs `make setup` before this suite, so the .venv is always there."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def _readme_commands() -> list[str]:
    block = re.search(r"```sh\n(.*?)```", README, re.S).group(1)
    return [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]


def _demo_outputs() -> list[str]:
    section = README.split("## What the demo writes", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    return [line.split()[0] for line in block.splitlines() if line.strip()]


def test_readme_names_the_two_commands():
    assert _readme_commands() == ["make demo", "make test"]


@pytest.mark.slow
def test_make_demo_runs_twice_in_a_fresh_clone(tmp_path):
    venv = ROOT / ".venv"
    stamp = venv / ".capilla-setup"
    assert stamp.is_file(), "run `make setup` first: this test borrows .venv"
    # .ci/setup-env's stamp starts with the hash of the pyproject.toml it installed; were it
    # another, the copy's `make setup` would reinstall the borrowed .venv from the copy.
    installed = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()[:16]
    assert stamp.read_text().split()[0] == installed, "pyproject.toml changed: run `make setup`"
    tracked = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.decode()
    clone = tmp_path / "capilla"
    for rel in filter(None, tracked.split("\0")):
        if (ROOT / rel).is_file():
            (clone / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, clone / rel)
    (clone / ".venv").symlink_to(venv)
    env = {**os.environ, "PYTHONPATH": str(clone), "NUMBA_NUM_THREADS": "1"}
    cache = clone / "examples" / "drop_on_board" / "cache"
    for attempt in (1, 2):
        run = subprocess.run(
            ["make", "-s", "demo"], cwd=clone, env=env, capture_output=True, text=True, timeout=900
        )
        assert run.returncode == 0, f"make demo, run {attempt}:\n{run.stdout}\n{run.stderr}"
        assert "Traceback" not in run.stdout + run.stderr
        for listed in _demo_outputs():
            assert (cache / listed).exists(), f"run {attempt}: README lists {listed}, not written"
