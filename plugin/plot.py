"""`capilla plot`: one figure of what adaptive time stepping did over a bake - time step, pressure
solver iterations, density error and particle count against simulated time, with the output
frames marked - drawn from stats.jsonl (one line per step)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from baker.cache import Cache, atomic_write
from baker.errors import CacheError

DPI = 100
STAT_KEYS = ("frame", "t", "dt", "iterations", "density_error", "v_max", "a_max", "n")


def read_stats(cache: str | Path) -> dict[str, np.ndarray]:
    """stats.jsonl as arrays: frame, t (s), dt (s), iterations, density_error (fraction), v_max
    (m/s), a_max (m/s^2), n; a key a step lacks is NaN."""
    c = Cache(cache)
    if not c.stats_path.is_file():
        raise CacheError(f"{c.stats_path}: no step statistics (the cache has no baked steps)")
    steps = c.read_stats()
    if not steps:
        raise CacheError(f"{c.stats_path}: no steps recorded")

    def value(d: dict, k: str) -> float:
        v = d.get(k)
        return float(v) if isinstance(v, int | float) else np.nan

    return {k: np.array([value(d, k) for d in steps], dtype=np.float64) for k in STAT_KEYS}


def _figure(size: tuple[int, int]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path: Path) -> Path:
    """Render to memory and write atomically (a half-written PNG is never left behind)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    atomic_write(path, buf.getvalue())
    return path


def plot(
    cache: str | Path, output: str | Path | None = None, size: tuple[int, int] = (1600, 1000)
) -> Path:
    """Write the statistics figure of `cache` as a PNG of `size` (width, height) pixels to
    `output` (default CACHE/stats.png); returns its path."""
    c = Cache(cache)
    manifest = c.manifest()
    s = read_stats(c.root)
    out = c.plot_path if output is None else Path(output)
    order = np.argsort(s["t"], kind="stable")
    s = {k: v[order] for k, v in s.items()}
    t = s["t"]
    scene = manifest.scene
    solver = scene.get("solver") or {}
    time_step = scene.get("time_step") or {}
    tol = solver.get("max_density_error")
    dt_max = time_step.get("dt_max")

    fig = _figure(size)
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"hspace": 0.08})
    blue, orange, green, purple = "#1f6fb4", "#e07b00", "#2a9d3a", "#7b3fa0"

    ax = axes[0]
    ax.step(t, s["dt"] * 1e3, where="post", color=blue, lw=1.2)
    if dt_max:
        ax.axhline(dt_max * 1e3, color="0.4", ls="--", lw=0.9, label=f"dt_max {dt_max * 1e3:g} ms")
    ax.set_ylabel("time step (ms)")
    positive = s["dt"][np.isfinite(s["dt"]) & (s["dt"] > 0)]
    if len(positive) and positive.max() / positive.min() > 20:
        ax.set_yscale("log")  # dt spans decades when a splash forces small steps
        from matplotlib.ticker import FuncFormatter, LogLocator

        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))

    ax = axes[1]
    ax.step(t, s["iterations"], where="post", color=orange, lw=1.0)
    ax.set_ylabel("solver iterations")
    ax.set_ylim(bottom=0)

    ax = axes[2]
    ax.step(t, s["density_error"] * 100, where="post", color=green, lw=1.0)
    if tol:
        ax.axhline(tol * 100, color="0.4", ls="--", lw=0.9, label=f"tolerance {tol * 100:g} %")
    ax.set_ylabel("density error (%)")
    ax.set_ylim(bottom=0)

    ax = axes[3]
    ax.step(t, s["n"], where="post", color=purple, lw=1.2)
    ax.set_ylabel("particles")
    ax.set_xlabel("simulated time (s)")
    lo, hi = np.nanmin(s["n"]), np.nanmax(s["n"])
    pad = max(1.0, 0.05 * (hi - lo) if hi > lo else 0.05 * hi)
    ax.set_ylim(lo - pad, hi + pad)

    # Frame boundaries: thin lines at each output frame's time; with many frames, every k-th is
    # drawn so the lines stay readable, and the top axis names the frames.
    frames_done = sorted({int(f) for f in s["frame"][np.isfinite(s["frame"])]})
    first = manifest.frames[0]
    frame_list = sorted(set([first] + frames_done))
    step = max(1, int(np.ceil(len(frame_list) / 60)))
    marks = [(f, manifest.frame_time(f)) for f in frame_list[::step]]
    for a in axes:
        for _, tf in marks:
            a.axvline(tf, color="0.82", lw=0.6, zorder=0)
        a.grid(axis="y", color="0.92", lw=0.6)
        a.margins(x=0.01)
        for side in ("top", "right"):
            a.spines[side].set_visible(False)
    for a in (axes[0], axes[2]):
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8, frameon=False)
    top = axes[0].secondary_xaxis("top")
    label_every = max(1, int(np.ceil(len(marks) / 16)))
    top.set_xticks([tf for _, tf in marks[::label_every]])
    top.set_xticklabels([str(f) for f, _ in marks[::label_every]], fontsize=8)
    top.set_xlabel("frame", fontsize=9)

    steps = len(t)
    wall = manifest.wall_s
    title = f"{manifest.scene_name or c.root.name}: {steps} steps over {len(frames_done)} frames"
    title += f", dt {np.nanmin(s['dt']) * 1e3:.3g} to {np.nanmax(s['dt']) * 1e3:.3g} ms"
    title += f", mean {np.nanmean(s['iterations']):.1f} iterations"
    if wall:
        title += f", bake {wall:.0f} s"
    fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.07)
    return save_png(fig, out)
