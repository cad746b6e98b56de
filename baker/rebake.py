"""Baking a cache again with a changed scene: `capilla bake --from-frame N`, and the changes a
plain `--resume` accepts.

A resume continues one simulation, so it refuses a scene that differs from the one that made the
frames, except in keys that do not change what was simulated: a later last frame (the range
grows) and output.checkpoint_every. A re-bake from frame N takes the scene as it is now: it
starts from the kept checkpoint nearest at or before N (checkpoint/state_####.npz, one every
output.checkpoint_every frames), simulates the frames between it and N again without writing
them (the files before N stay as they were), and writes N onward. The manifest's scene_ranges
says which scene hash made which frames.
"""

from __future__ import annotations

import json
from pathlib import Path

from baker.cache import Cache, Manifest
from baker.errors import SceneError
from baker.scene import Scene

# Keys whose change leaves the simulation as it was (the frame range's end is checked apart).
_NEUTRAL = ("output.checkpoint_every",)


def scene_changes(old: dict, new: dict) -> list[tuple[str, object, object]]:
    """(key, old value, new value) of every leaf that differs between two resolved scenes (JSON
    forms), lists of tables compared item by item when their lengths agree."""
    changed: list[tuple[str, object, object]] = []

    def walk(a: object, b: object, path: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        elif (
            isinstance(a, list)
            and isinstance(b, list)
            and len(a) == len(b)
            and any(isinstance(x, dict) for x in a)
        ):
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                walk(x, y, f"{path}[{i}]")
        elif a != b:
            changed.append((path, a, b))

    walk(old, new, "")
    return changed


def describe(changes: list[tuple[str, object, object]]) -> str:
    """The first five changes as `key: old -> new`."""
    return "; ".join(f"{k}: {json.dumps(a)} -> {json.dumps(b)}" for k, a, b in changes[:5])


def resume_allowed(old: dict, new: dict) -> bool:
    """Whether a resume may continue frames baked from `old` with `new`: only neutral keys
    changed, and the frame range kept its first frame and did not shrink."""
    for key, a, b in scene_changes(old, new):
        if key in _NEUTRAL:
            continue
        if key == "scene.frames" and isinstance(a, list) and isinstance(b, list):
            if len(a) == len(b) == 2 and a[0] == b[0] and b[1] >= a[1]:
                continue
        return False
    return True


def ranges(manifest: Manifest, baked: list[int]) -> list[dict]:
    """The manifest's scene_ranges, or for a cache baked before they were kept one range of its
    baked frames under its scene hash."""
    if manifest.scene_ranges:
        return [dict(r) for r in manifest.scene_ranges]
    if not baked:
        return []
    return [{"frames": [baked[0], baked[-1]], "scene_sha256": manifest.scene_sha256}]


def start_range(manifest: Manifest, first: int, sha: str, baked: list[int]) -> None:
    """From frame `first` on, frames are made by the scene `sha`: ranges from `first` on are
    cut, and a new one starts (merged with the last when it has the same hash)."""
    kept = []
    for r in ranges(manifest, baked):
        a, b = r["frames"]
        if a >= first:
            continue
        kept.append({**r, "frames": [a, min(b, first - 1)]})
    if kept and kept[-1]["scene_sha256"] == sha:
        kept[-1]["frames"][1] = first
    else:
        kept.append({"frames": [first, first], "scene_sha256": sha})
    manifest.scene_ranges = kept


def record_frame(manifest: Manifest, frame: int, sha: str) -> None:
    """The frame was written by the scene `sha`: extend the last range to it."""
    if not manifest.scene_ranges or manifest.scene_ranges[-1]["scene_sha256"] != sha:
        manifest.scene_ranges.append({"frames": [frame, frame], "scene_sha256": sha})
    last = manifest.scene_ranges[-1]
    last["frames"] = [min(last["frames"][0], frame), frame]


def starting_checkpoint(cache: Cache, from_frame: int) -> tuple[Path | None, int | None]:
    """(checkpoint file, the frame it continues with) nearest at or before `from_frame`: a kept
    one, or the latest when it is at or before it; (None, None) when there is none (the re-bake
    starts from the scene's first frame)."""
    best: tuple[Path | None, int | None] = (None, None)
    for frame, path in cache.kept_checkpoints().items():
        if frame + 1 <= from_frame:
            best = (path, frame + 1)
    latest = cache.checkpoint_next_frame() if cache.has_checkpoint() else None
    if latest is not None and latest <= from_frame and (best[1] is None or latest > best[1]):
        best = (cache.checkpoint_path, latest)
    return best


def check_from_frame(scene: Scene, scene_path: Path, cache: Cache, from_frame: int) -> None:
    """--from-frame N needs a baked cache and N within the scene's frames, no later than one
    past the last frame baked (no hole in the frames)."""
    first, last = scene.scene.frames
    if not cache.is_cache():
        raise SceneError(
            scene_path,
            None,
            f"--from-frame {from_frame}: {cache.root} is not a baked cache; bake it first",
        )
    baked = cache.frames()
    reach = (baked[-1] + 1) if baked else first
    if not first <= from_frame <= min(last, reach):
        raise SceneError(
            scene_path,
            "scene.frames",
            f"--from-frame {from_frame} lies outside the frames it can re-bake: {first} to "
            f"{min(last, reach)} (the scene's frames {first}:{last}, baked up to "
            f"{baked[-1] if baked else 'none'})",
        )


# Keys a checkpoint's state depends on: a re-bake from a checkpoint keeps them (from the scene's
# first frame, anything may change).
_STATE_KEYS = ("fluid.particle_radius", "fluid.rest_density", "scene.fps", "scene.frames")


def check_checkpoint_fits(old: dict, new: dict, scene_path: Path, from_frame: int) -> None:
    """A kept checkpoint holds particles of the old scene's size and emitters' phases: refuse a
    re-bake from one when the particle size, density, frame timing or emitter count changed."""
    changed = [
        (k, a, b)
        for k, a, b in scene_changes(old, new)
        if k in _STATE_KEYS and not (k == "scene.frames" and a[0] == b[0])
    ]
    old_emitters = len((old.get("fluid") or {}).get("emitter") or [])
    new_emitters = len((new.get("fluid") or {}).get("emitter") or [])
    if old_emitters != new_emitters:
        changed.append(("fluid.emitter", f"{old_emitters} emitters", f"{new_emitters} emitters"))
    if changed:
        raise SceneError(
            scene_path,
            changed[0][0],
            f"--from-frame {from_frame} continues a checkpoint of the baked scene, which this "
            f"change does not fit ({describe(changed)}); re-bake from the first frame "
            "(--from-frame with the scene's first frame) or into a new cache",
        )


def forget_from(cache: Cache, manifest: Manifest, from_frame: int, next_frame: int) -> None:
    """What the old scene made from `from_frame` on no longer describes the cache: its frame
    and meshing records go (meshing redoes those frames), the export record stops counting as
    current, and kept checkpoints after `next_frame` - 1 are removed (another simulation's)."""
    manifest.frame_stats = {k: v for k, v in manifest.frame_stats.items() if int(k) < from_frame}
    meshed = manifest.meshing.get("frames")
    if isinstance(meshed, dict):
        manifest.meshing["frames"] = {k: v for k, v in meshed.items() if int(k) < from_frame}
    if isinstance(manifest.export, dict):
        manifest.export = {**manifest.export, "frames": None}
    for frame, path in cache.kept_checkpoints().items():
        if frame >= next_frame:
            path.unlink(missing_ok=True)


__all__ = [
    "check_from_frame",
    "describe",
    "forget_from",
    "ranges",
    "record_frame",
    "resume_allowed",
    "scene_changes",
    "start_range",
    "starting_checkpoint",
]
