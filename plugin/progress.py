"""Progress for long commands: a tqdm bar for people, JSON lines for the Blender extension.

`--progress json` prints one object per line on stdout: {"event": "frame", "frame": 12, "of": 96,
"sim_time": ..., "eta_s": ...}, then {"event": "done", ...} or {"event": "error", "message": ...}.
"""

from __future__ import annotations

import json
import sys
import time

MODES = ("auto", "bar", "json", "none")


def resolve_mode(mode: str) -> str:
    if mode == "auto":
        return "bar" if sys.stderr.isatty() else "none"
    return mode


class Progress:
    """One reporter per command run; `total` is the number of frames (or items) to do."""

    def __init__(self, mode: str, total: int, desc: str, unit: str = "frame"):
        self.mode = resolve_mode(mode)
        self.total = total
        self.done_count = 0
        self.started = time.monotonic()
        self._bar = None
        if self.mode == "bar" and total > 0:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True, file=sys.stderr)

    def eta_s(self) -> float | None:
        if self.done_count == 0:
            return None
        elapsed = time.monotonic() - self.started
        return elapsed / self.done_count * (self.total - self.done_count)

    def emit(self, event: str, **fields: object) -> None:
        if self.mode == "json":
            print(json.dumps({"event": event, **fields}), flush=True)

    def advance(self, event: str = "frame", status: str = "", **fields: object) -> None:
        """One item finished: `fields` go into the JSON line, `status` onto the bar."""
        self.done_count += 1
        if self._bar is not None:
            if status:
                self._bar.set_postfix_str(status, refresh=False)
            self._bar.update(1)
        eta = self.eta_s()
        self.emit(event, of=self.total, eta_s=None if eta is None else round(eta, 2), **fields)

    def watch_compiles(self) -> None:
        """JSON mode: a `compile` event each time Numba starts compiling a kernel (never for one
        loaded from its cache), so the Blender panel can say "compiling, once" instead of
        looking stuck through the first bake's minute of compiling."""
        if self.mode != "json":
            return
        from numba.core import event as numba_event

        progress = self

        class Compiles(numba_event.Listener):
            count = 0

            def on_start(self, event) -> None:
                Compiles.count += 1
                func = getattr(event.data.get("dispatcher"), "py_func", None)
                name = getattr(func, "__qualname__", "")
                progress.emit("compile", compiled=Compiles.count, kernel=str(name))

            def on_end(self, event) -> None:
                pass

        numba_event.register("numba:compile", Compiles())

    def status(self, text: str) -> None:
        """Refresh the bar's text between items (e.g. simulated time and dt within a frame)."""
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def close(self, ok: bool = True, **fields: object) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if ok:
            self.emit("done", wall_s=round(time.monotonic() - self.started, 3), **fields)

    def error(self, message: str, status: int) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self.emit("error", message=message, status=status)
