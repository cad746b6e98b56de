"""A one-off proof that a refactoring of the baker changed no behaviour, bit for bit.

`record DIR` writes, for the example scenes, the resolved scene text and hash (as loaded, and in
the form a bake stores in its cache: meshes in input/, cache "."), and the full fluid state after
60 steps (every per-particle array, the scalars of the state and every step's StepStats) of the
drop on the board and of variants that exercise emission (examples/tap_drip), a moving boundary
(examples/spoon) and removal at the domain's edge, and the files of a short bake (frames,
checkpoint, stats, boundary, scene). `compare DIR` computes the same and reports any difference:
texts, hashes and files byte for byte, arrays with np.array_equal and equal dtypes.

    NUMBA_NUM_THREADS=1 python bench/behaviour_snapshot.py record /tmp/core_before
    NUMBA_NUM_THREADS=1 python bench/behaviour_snapshot.py compare /tmp/core_before
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from baker import scene_io  # noqa: E402
from baker.bake import BakeRequest, _inputs, _with_paths, bake  # noqa: E402
from baker.cache import Cache  # noqa: E402
from baker.solver import Simulation  # noqa: E402

SCENES = {
    "drop_on_board": ROOT / "examples/drop_on_board/scene.toml",
    "dam_break": ROOT / "examples/dam_break/scene.toml",
}
STEPS = 60
# name: (scene, overrides) of each 60-step run.
RUNS = {
    "drop_on_board": (SCENES["drop_on_board"], []),
    # The tap at its tested size: layers emitted and held in the spout every step.
    "tap_drip": (ROOT / "examples/tap_drip/scene.toml", ["fluid.particle_radius=0.005"]),
    # The spoon, coarse: moving boundary particles, their grid and merged pair lists.
    "spoon": (
        ROOT / "examples/spoon/scene.toml",
        ["fluid.particle_radius=0.003"],
    ),
    # The domain's floor cuts the drop's lower cap: particles leave it and are removed.
    "drop_removal": (
        SCENES["drop_on_board"],
        ["scene.domain.min=[-4.0, -4.0, 1.28]", "fluid.particle_radius=0.08"],
    ),
}

# The bake whose files are compared: the drop, coarse, with a checkpoint after every frame.
BAKE = ["fluid.particle_radius=0.08", "scene.frames=[1, 4]", "output.checkpoint_every=1"]
# What a bake writes that depends on the clock (manifest.json's times) is left out.
BAKED_FILES = ("scene.toml", "boundary.npz", "stats.jsonl", "checkpoint/state.npz", "particles")


def scene_texts() -> dict[str, str]:
    """Resolved TOML and SHA-256 of each scene, loaded and in its cache's form."""
    out = {}
    for name, path in SCENES.items():
        scene, _ = scene_io.load(path)
        cache = Cache(path.parent / scene.output.cache)
        stored = _with_paths(
            scene, [cache.input_file(i.name)[1] for i in _inputs(scene, path)], cache="."
        )
        for form, s in (("loaded", scene), ("cache", stored)):
            out[f"{name}.{form}.toml"] = scene_io.resolved_toml(s)
            out[f"{name}.{form}.sha256"] = scene_io.scene_sha256(s)
    return out


def run_state(path: Path, overrides: list[str]) -> tuple[dict[str, np.ndarray], list[dict]]:
    """Every array and scalar of the state after STEPS steps, and each step's stats."""
    scene, _ = scene_io.load(path, overrides)
    sim = Simulation(scene, path.parent)
    stats = []
    frame = scene.scene.frames[0]
    while len(stats) < STEPS:
        target = scene.frame_time(frame)
        while sim.state.t < target and len(stats) < STEPS:
            stats.append(dataclasses.asdict(sim.step(target)))
        frame += 1
    st = sim.state
    arrays = {k: np.asarray(v) for k, v in vars(st).items() if isinstance(v, np.ndarray)}
    scalars = {k: v for k, v in vars(st).items() if not isinstance(v, np.ndarray)}
    arrays["scalars"] = np.array(json.dumps(scalars, default=list, sort_keys=True))
    return arrays, stats


def baked_files() -> dict[str, bytes]:
    """The bytes of every file of BAKED_FILES of a short bake (frames one by one)."""
    with tempfile.TemporaryDirectory(prefix="snapshot-") as tmp:
        cache = Path(tmp) / "cache"
        bake(BakeRequest(SCENES["drop_on_board"], cache, overrides=BAKE), warn=print)
        out = {}
        for name in BAKED_FILES:
            path = cache / name
            for f in sorted(path.iterdir()) if path.is_dir() else [path]:
                out[f.relative_to(cache).as_posix()] = f.read_bytes()
        return out


def record(folder: Path) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in scene_texts().items():
        (folder / name).write_text(text)
    for name, (path, overrides) in RUNS.items():
        arrays, stats = run_state(path, overrides)
        np.savez(folder / f"{name}.npz", **arrays)
        (folder / f"{name}.stats.json").write_text(json.dumps(stats, sort_keys=True))
        print(f"{name}: {len(arrays['x'])} particles, arrays {sorted(arrays)}")
    files = baked_files()
    for name, data in files.items():
        (folder / "bake" / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / "bake" / name).write_bytes(data)
    print(f"bake: {len(files)} files")
    return 0


def compare(folder: Path) -> int:
    bad = []
    for name, text in scene_texts().items():
        if (folder / name).read_text() != text:
            bad.append(name)
    for name, (path, overrides) in RUNS.items():
        arrays, stats = run_state(path, overrides)
        with np.load(folder / f"{name}.npz") as before:
            if sorted(before.files) != sorted(arrays):
                bad.append(f"{name}: arrays {sorted(before.files)} -> {sorted(arrays)}")
            for k in before.files:
                a, b = before[k], arrays.get(k)
                if b is None or a.dtype != b.dtype or not np.array_equal(a, b):
                    bad.append(f"{name}.{k}")
        if (folder / f"{name}.stats.json").read_text() != json.dumps(stats, sort_keys=True):
            bad.append(f"{name}.stats")
        print(f"{name}: {len(arrays['x'])} particles compared")
    files = baked_files()
    before = sorted(p.relative_to(folder / "bake").as_posix() for p in (folder / "bake").rglob("*"))
    if sorted(files) != [p for p in before if (folder / "bake" / p).is_file()]:
        bad.append(f"bake: files {before} -> {sorted(files)}")
    bad += [f"bake/{n}" for n, d in files.items() if (folder / "bake" / n).read_bytes() != d]
    print(f"bake: {len(files)} files compared")
    print("identical" if not bad else "DIFFERENT: " + ", ".join(bad))
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("record", "compare"))
    ap.add_argument("folder", type=Path)
    args = ap.parse_args()
    return record(args.folder) if args.mode == "record" else compare(args.folder)


if __name__ == "__main__":
    sys.exit(main())
