"""Frames as the command line names them: `--frames` (`A:B`, `N`, VFX frame sets such as
`1-72x2`, read by fileseq) and `-o` paths with a frame pattern (`$F4`, `####`, `%04d`), the forms
Houdini, Nuke and Blender users write."""

from __future__ import annotations

import re
from pathlib import Path

from baker.limits import MAX_FRAME
from plugin.errors import UsageError

_SIMPLE_RANGE = re.compile(r"^\s*(\d+)\s*[:-]\s*(\d+)\s*$")


def parse_frame_set(text: str) -> list[int]:
    """Frames named on the command line, sorted: `A:B` (inclusive), `N`, or a VFX frame set as
    fileseq reads it (`1-72`, `1-72x2` every second frame, `1-10,20-30`)."""
    if any(int(n) > MAX_FRAME for n in re.findall(r"\d+", text)):
        raise UsageError(f"--frames {text!r}: frame numbers go up to {MAX_FRAME}")
    simple = _SIMPLE_RANGE.match(text)
    if simple:
        first, last = int(simple[1]), int(simple[2])
        if first > last:
            raise UsageError(f"--frames {text!r}: the first frame is after the last")
        return list(range(first, last + 1))
    import fileseq  # only commands given a frame set pay for it

    try:
        named = set(fileseq.FrameSet(text.strip()))
    except (fileseq.ParseException, ValueError, TypeError):
        named = set()  # fileseq's own message quotes its grammar: too long to be of use
    if not named or "." in text or any(f != int(f) for f in named):
        raise UsageError(
            f"--frames {text!r}: expected A:B, N or a frame set of whole frames such as 1-72x2 "
            "(every second frame) or 1-10,20-30"
        )
    frames = sorted(int(f) for f in named)
    if frames[0] < 0:
        raise UsageError(f"--frames {text!r}: frame numbers are not negative")
    return frames


def parse_frames(text: str) -> tuple[int, int]:
    """A contiguous range (`A:B`, `N`, `A-B`) as (first, last), for commands that need every
    frame between two (a bake cannot skip frames)."""
    frames = parse_frame_set(text)
    if frames != list(range(frames[0], frames[-1] + 1)):
        raise UsageError(f"--frames {text!r}: needs a range without gaps, e.g. 1:48")
    return frames[0], frames[-1]


def parse_frame_selection(text: str) -> tuple[int, int] | frozenset[int]:
    """What a command that reads frames (mesh, export, preview) works on: a range as
    (first, last), any other frame set as the frozenset of its frames (baker.cache.frames_in)."""
    frames = parse_frame_set(text)
    if frames == list(range(frames[0], frames[-1] + 1)):
        return frames[0], frames[-1]
    return frozenset(frames)


# `$F4` / `$F` (Houdini), `####` / `#` (Blender, Nuke: one digit per #), `%04d` / `%d` (printf),
# in the file name only; a name holds at most one. `%4d` pads with zeros too (no spaces in names).
_PATTERN = re.compile(r"\$F(\d*)|(#+)|%(0?\d*)d")


def has_frame_pattern(path: str | Path) -> bool:
    return bool(_PATTERN.search(Path(path).name))


def frame_path(pattern: str | Path, frame: int) -> Path:
    """`pattern` with its frame token replaced by `frame` (`shot/f_$F4.png`, 12 ->
    `shot/f_0012.png`). A name with no token, or with two, is a UsageError."""
    pattern = Path(pattern)
    tokens = list(_PATTERN.finditer(pattern.name))
    if len(tokens) != 1:
        raise UsageError(
            f"-o {pattern}: name the frame once in the file name, as $F4, #### or %04d"
            if tokens
            else f"-o {pattern}: no frame pattern ($F4, #### or %04d) in the file name"
        )
    m = tokens[0]
    if m[2] is not None:
        width = len(m[2])
    else:
        digits = m[1] if m[1] is not None else m[3]
        width = int(digits) if digits else 1
    name = pattern.name[: m.start()] + f"{frame:0{width}d}" + pattern.name[m.end() :]
    return pattern.with_name(name)
