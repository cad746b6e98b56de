"""Helpers that several test modules share (importable by name: tests/blender has a conftest.py
of its own, so `from conftest import ...` can reach the wrong one)."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def tmpfs(folder: Path, size: int) -> Iterator[Path]:
    """A tmpfs of `size` bytes mounted at `folder`, for a full disk (root only: the test skips
    where it cannot mount, saying why)."""
    folder.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=True)


def tank_scene(name: str, last_frame: int, tension: bool = True) -> str:
    """A tank holding 105 particles of fluid (a frame bakes in milliseconds), frames 1 to
    `last_frame`, with Akinci's coefficients at 1 / 1 unless `tension` is off."""
    tension_line = "surface_tension = { cohesion = 1.0, curvature = 1.0 }\n" if tension else ""
    return f"""
[scene]
name = "{name}"
fps = 24
frames = [1, {last_frame}]
domain = {{ min = [-0.1, -0.1, -0.1], max = [0.5, 0.5, 0.7] }}

[fluid]
particle_radius = 0.025
{tension_line}
[[fluid.source]]
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.2, 0.4, 0.3]

[[boundary]]
name = "tank"
shape = "box"
min = [0.0, 0.0, 0.0]
max = [0.4, 0.4, 0.6]
inside = true
"""


def killed_and_resumed(scene: Path, folder: Path, threads: int, kill_from: int, timeout: float):
    """Bake `scene` whole into folder/ref, and again into folder/killed, SIGKILLed once its
    checkpoint reaches frame `kill_from`, then resumed; asserts the resumed frames equal the
    whole bake's byte for byte. Returns (ref, killed) Caches."""
    import signal
    import sys
    import time

    from conftest import ROOT, run_capilla

    from baker.cache import Cache

    ref = Cache(folder / "ref")
    res = run_capilla("bake", str(scene), "--cache", str(ref.root), "--threads", str(threads))
    assert res.returncode == 0, res.stderr
    c = Cache(folder / "killed")
    proc = subprocess.Popen(
        [sys.executable, "-m", "plugin.cli", "bake", str(scene), "--cache", str(c.root)]
        + ["--threads", str(threads), "--progress", "none"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + timeout
    while c.checkpoint_next_frame() is None or c.checkpoint_next_frame() < kill_from:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert c.frames() != ref.frames()  # killed before the end
    res = run_capilla(
        "bake", str(scene), "--cache", str(c.root), "--resume", "--threads", str(threads)
    )
    assert res.returncode == 0, res.stderr
    assert c.frames() == ref.frames()
    for f in ref.frames():
        assert c.particles(f).read_bytes() == ref.particles(f).read_bytes(), f"frame {f} differs"
    return ref, c
