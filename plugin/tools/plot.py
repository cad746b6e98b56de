"""`capilla plot`: one figure of what adaptive time stepping did over a bake - time step, pressure
solver iterations, density error and particle count against simulated time, with the output
frames marked - drawn from stats.jsonl (one line per step)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from baker.cache import PLOT, Cache, atomic_write
from baker.errors import CacheError
from plugin.errors import UsageError
from plugin.tools.guards import record_pictures

DPI = 100
FORMATS = (".png", ".svg", ".pdf")  # what plot writes, chosen by the output's suffix


def parse_size(text: str) -> tuple[int, int]:
    """`WxH` in pixels, e.g. 960x540."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UsageError(
            f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 960x540"
        ) from None
    if not (16 <= w <= 16384 and 16 <= h <= 16384):
        raise UsageError(f"--size {text!r}: width and height must be 16 to 16384 pixels")
    return w, h


STAT_KEYS = ("frame", "t", "dt", "iterations", "density_error", "v_max", "a_max", "n")
# The time-step bounds drawn beside dt (baker/timestep.py): stats key, legend label, colour.
# A bound that is off or infinite (the CFL bound at rest) is null in stats.jsonl: NaN, no line.
BOUNDS = (
    ("cfl_bound", "CFL bound", "#d62728"),
    ("force_bound", "force bound", "#8c564b"),
    ("capillary_bound", "capillary bound", "#17becf"),
    ("viscous_bound", "viscous bound", "#bcbd22"),
)


def read_stats(c: Cache) -> dict[str, np.ndarray]:
    """stats.jsonl as arrays: frame, t (s), dt (s), iterations, density_error (fraction), v_max
    (m/s), a_max (m/s^2), n and the four bounds (s); a key a step lacks is NaN; dt_limit (what
    set dt, "" where a step of an older bake lacks it) as strings."""
    if not c.stats_path.is_file():
        raise CacheError(f"{c.stats_path}: no step statistics (the cache has no baked steps)")
    steps = c.read_stats()
    if not steps:
        raise CacheError(f"{c.stats_path}: no steps recorded")

    def value(d: dict, k: str) -> float:
        v = d.get(k)
        return float(v) if isinstance(v, int | float) else np.nan

    keys = STAT_KEYS + tuple(k for k, _, _ in BOUNDS)
    out = {k: np.array([value(d, k) for d in steps], dtype=np.float64) for k in keys}
    limits = [d.get("dt_limit") for d in steps]
    out["dt_limit"] = np.array([x if isinstance(x, str) else "" for x in limits], dtype=object)
    return out


def _figure(size: tuple[int, int]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: Path) -> Path:
    """Render to memory and write atomically (a half-written picture is never left behind), as
    PNG, SVG or PDF by the suffix of `path`."""
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lower().lstrip(".") or "png", dpi=DPI)
    atomic_write(path, buf.getvalue())
    return path


def plot_output(c: Cache, output: str | Path | None) -> Path:
    """The file plot writes: CACHE/stats.png by default, stats.png inside a folder given as -o,
    else -o itself, which must end in one of FORMATS."""
    if output is None:
        return c.plot_path
    if not str(output).strip():
        raise UsageError("-o '': an empty path; name the picture, e.g. -o stats.png")
    out = Path(output)
    if out.is_dir() or str(output).endswith(("/", "\\")):
        return out / PLOT
    if out.suffix.lower() not in FORMATS:
        raise UsageError(
            f"-o {output}: plot writes {', '.join(FORMATS)} (chosen by the suffix); "
            "name the file so, e.g. stats.png"
        )
    return out


def _panels(axes, s: dict[str, np.ndarray], scene: dict) -> None:
    """The four panels over simulated time: time step, solver iterations, density error and
    particle count, with dt_max and the solver's tolerance where the scene sets them."""
    t = s["t"]
    tol = (scene.get("solver") or {}).get("max_density_error")
    dt_max = (scene.get("time_step") or {}).get("dt_max")
    blue, orange, green, purple = "#1f6fb4", "#e07b00", "#2a9d3a", "#7b3fa0"

    _time_step_panel(axes[0], s, dt_max, blue)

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


def _time_step_panel(ax, s: dict[str, np.ndarray], dt_max: float | None, colour: str) -> None:
    """dt and, thinner beside it, each bound that is finite somewhere: where dt runs along a
    bound, that bound set it. Lines carry gids (dt, bound-cfl_bound, ...) in an SVG."""
    t = s["t"]
    (line,) = ax.step(t, s["dt"] * 1e3, where="post", color=colour, lw=1.6, label="dt", zorder=3)
    line.set_gid("dt")
    shown = [s["dt"]]
    for key, label, c in BOUNDS:
        b = s[key]
        if not np.isfinite(b).any():
            continue
        # Over dt, thin: the bound that set dt shows as a line along its curve.
        (line,) = ax.step(t, b * 1e3, where="post", color=c, lw=0.8, label=label, zorder=4)
        line.set_gid(f"bound-{key}")
        shown.append(b)
    if dt_max:
        ax.axhline(dt_max * 1e3, color="0.4", ls="--", lw=0.9, label=f"dt_max {dt_max * 1e3:g} ms")
    ax.set_ylabel("time step (ms)")
    values = np.concatenate(shown)
    positive = values[np.isfinite(values) & (values > 0)]
    dts = s["dt"][np.isfinite(s["dt"]) & (s["dt"] > 0)]
    if len(dts) and len(positive) and positive.max() / positive.min() > 20:
        ax.set_yscale("log")  # dt spans decades when a splash forces small steps
        from matplotlib.ticker import FuncFormatter, LogLocator

        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        # A bound far above dt (the CFL bound of fluid almost at rest) would flatten dt's
        # curve: the view stops at 100x dt's largest.
        top = min(positive.max(), 100 * max(dts.max(), dt_max or 0)) * 1.5e3
        ax.set_ylim(dts.min() * 0.5e3, top)


LIMIT_LABELS = {"cfl": "CFL", "force": "force", "capillary": "capillary", "viscous": "viscous"}


def _limit_title(s: dict[str, np.ndarray]) -> str:
    """'dt set by the capillary bound in 98 % of steps' from the steps' dt_limit; '' for an
    older bake's stats."""
    limits = [x for x in s["dt_limit"] if x]
    if not limits:
        return ""
    names, counts = np.unique(np.array(limits, dtype=str), return_counts=True)
    k = int(np.argmax(counts))
    name = str(names[k])
    name = f"the {LIMIT_LABELS[name]} bound" if name in LIMIT_LABELS else name
    return f"dt set by {name} in {100 * counts[k] / len(s['dt_limit']):.0f} % of steps"


def _frame_marks(axes, s: dict[str, np.ndarray], manifest) -> list[int]:
    """Thin lines at each output frame's time on every panel, the top axis naming them;
    returns the frames the steps belong to."""
    frames_done = sorted({int(f) for f in s["frame"][np.isfinite(s["frame"])]})
    first = manifest.frames[0]
    frame_list = sorted(set([first] + frames_done))
    # With many frames every k-th is drawn, so the lines stay readable.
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
    return frames_done


def plot(
    cache: Cache | str | Path,
    output: str | Path | None = None,
    size: tuple[int, int] = (1600, 1000),
) -> Path:
    """Write the statistics figure of `cache`, `size` (width, height) pixels, to
    `output` (default CACHE/stats.png; a folder: stats.png in it; .svg and .pdf too); returns
    its path. A picture written into the cache is recorded there, so `free` removes it."""
    c = Cache.of(cache)
    manifest = c.manifest()
    s = read_stats(c)
    out = plot_output(c, output)
    record_pictures(c, [out])
    order = np.argsort(s["t"], kind="stable")
    s = {k: v[order] for k, v in s.items()}
    t = s["t"]
    fig = _figure(size)
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"hspace": 0.08})
    _panels(axes, s, manifest.scene)
    frames_done = _frame_marks(axes, s, manifest)
    steps = len(t)
    wall = manifest.wall_s
    title = f"{manifest.scene_name or c.root.name}: {steps} steps over {len(frames_done)} frames"
    title += f", dt {np.nanmin(s['dt']) * 1e3:.3g} to {np.nanmax(s['dt']) * 1e3:.3g} ms"
    title += f", mean {np.nanmean(s['iterations']):.1f} iterations"
    if wall:
        title += f", bake {wall:.0f} s"
    limit = _limit_title(s)
    fig.suptitle(title + (f"\n{limit}" if limit else ""), fontsize=11)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.87 if limit else 0.9, bottom=0.07)
    return save_figure(fig, out)
