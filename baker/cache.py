"""The cache folder (its layout is drawn in docs/architecture.md): the one owner of its format.

Everything that knows a cache's file names, frame keys, manifest fields, step-statistics lines,
checkpoint layout or lock lives here; the baker, meshing and the plugin read and write a cache
only through `Cache` (and `atomic_write` for their own products):

    cache = Cache("shot010/cache")
    cache.particles(12)                      # Path of particles/fluid_0012.npz
    with cache.update_manifest() as m:       # locked read-modify-write: concurrent bake, mesh
        m.meshing["frames"][frame_key(12)] = stats   # and export lose nothing
    cache.read_frame(12)["position"]         # CacheError naming the file if it is damaged

Rules the whole format keeps:
- Every file is written to `NAME.tmp-PID` in its own folder, fsynced, renamed into place and the
  folder fsynced, so a killed writer never leaves a truncated file under a final name; readers
  ignore the temporaries. A full disk (ENOSPC, EDQUOT) becomes DiskFull (exit 3).
- Every read of a cache file that fails raises CacheError naming the file (exit 2).
- stats.jsonl has one torn-line rule: only its last line may be torn (a writer killed mid-line);
  it is skipped when read and dropped when truncated. A bad line elsewhere is a damaged file.
- `free` removes only what `owned` says the format wrote; anything else in the folder stays.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import io
import json
import math
import os
import re
import zipfile
import zlib
from collections.abc import Callable, Iterator
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baker import oscompat
from baker.errors import CacheError, CacheInUse, DiskFull
from baker.limits import (
    ARRAYS_BYTES,
    LOCK_BYTES,
    MANIFEST_BYTES,
    MAX_FRAME,
    MESH_BYTES,
    STATS_BYTES,
    open_regular,
    read_regular,
)

FORMAT = "capilla-cache"
VERSION = 1
TMP_MARK = ".tmp-"
MESSAGE_LIMIT = 300  # characters of a library's error text quoted in a message

# Top-level names of the format.
MANIFEST = "manifest.json"
SCENE = "scene.toml"
INPUT = "input"
PARTICLES = "particles"
SURFACE = "surface"
MESH = "mesh"
BOUNDARY = "boundary.npz"
CHECKPOINT = "checkpoint"
CHECKPOINT_FILE = "state.npz"
# Kept checkpoints, one every output.checkpoint_every frames: the state after frame ####.
_KEPT_CHECKPOINT = re.compile(r"^state_(\d{4,})\.npz$")
WETNESS = "wetness"  # wetness/fluid_####.npz: each boundary particle's wetness at the frame
STATS = "stats.jsonl"
LOCK = "lock"  # the bake's lock: holds the owner's pid
MANIFEST_LOCK = ".manifest.lock"  # flocked around every read-modify-write of the manifest
# Flocked shared by every writer (bake, mesh, export: their records meet only in the manifest, so
# they may run side by side) and exclusively by free, which must never delete under a writer.
WRITERS_LOCK = ".writers.lock"
EXPORT_LOCK = ".export.lock"  # flocked exclusively by an export
STOP_REQUEST = ".stop-request"  # asks a running bake to checkpoint and stop (baker/stop.py)
WRITING_MARK = ".writing-"  # + pid: a writer's name tag, holding what it does
PREVIEW = "preview"
PLOT = "stats.png"
USD = "fluid.usdc"  # export's default stage
USD_SUFFIXES = (".usdc", ".usda", ".usd")

# Per-frame files: folder -> extension, named fluid_####.EXT.
FRAME_FOLDERS = {PARTICLES: "npz", SURFACE: "vdb", MESH: "ply", PREVIEW: "png", WETNESS: "npz"}
_FRAME_FILE = re.compile(r"^fluid_(\d{4,})\.([a-z]+)$")
# The format's own folders: one that is empty is a writer's that made it and failed (a full disk)
# or was killed before its first file.
_FOLDERS = (*FRAME_FOLDERS, CHECKPOINT, INPUT)

# Per-particle attributes a frame file may hold beside position, velocity and id: name ->
# (shape of one particle's value, dtype kind). Caches baked before they existed lack them.
FRAME_ATTRIBUTES = {"speed": ((), "f"), "age": ((), "f"), "source": ((), "i"), "color": ((3,), "f")}

# Exceptions that numpy's np.load and zipfile raise for a truncated, empty or garbled .npz.
_NPZ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)


# ---------------------------------------------------------------------------------------------
# Frame keys


# The scene keys that name an input file, which a bake copies into input/: (list, field).
INPUT_FILE_KEYS = (
    ("fluid.source", "path"),
    ("fluid.emitter", "path"),
    ("boundary", "path"),
    ("boundary", "deform"),
)


def scene_files(scene: dict) -> Iterator[tuple[str, dict, str]]:
    """(key of the item, the item, its field) for every input file a scene document names
    (`scene.model_dump(mode="json")` or a manifest's scene), in INPUT_FILE_KEYS order, then item
    order: one order for the copies' names and for putting them back."""
    for section, name in INPUT_FILE_KEYS:
        items = scene
        for part in section.split("."):
            items = items.get(part) if isinstance(items, dict) else None
        for i, item in enumerate(items if isinstance(items, list) else []):
            if isinstance(item, dict) and item.get(name):
                yield f"{section}[{i}]", item, name


def frame_key(frame: int) -> str:
    """The manifest's key of a frame, zero-padded to 4 digits: 12 -> "0012"."""
    return f"{int(frame):04d}"


def frame_name(frame: int, ext: str) -> str:
    """File name of a frame: fluid_0012.EXT (4 digits, so DCCs see a sequence)."""
    return f"fluid_{frame_key(frame)}.{ext}"


def frame_of(name: str, ext: str) -> int | None:
    """The frame number in a frame file name `fluid_####.EXT`, None for any other name."""
    m = _FRAME_FILE.match(name)
    return int(m.group(1)) if m and m.group(2) == ext else None


def layout() -> dict:
    """The folder and file names of the format and how frame files are named, as JSON data: the
    Blender extension reads them from the cache_layout.json its build writes from here, since it
    never imports capilla."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "manifest": MANIFEST,
        "scene": SCENE,
        "input": INPUT,
        "boundary": BOUNDARY,
        "usd": USD,
        "stop_request": STOP_REQUEST,
        "frame_folders": dict(FRAME_FOLDERS),
        "frame_file_pattern": _FRAME_FILE.pattern,  # group 1: the frame, group 2: the extension
        "frame_stem": frame_name(0, "x").split(frame_key(0))[0],
        "frame_digits": len(frame_key(0)),
        "checkpoint": f"{CHECKPOINT}/{CHECKPOINT_FILE}",
        "kept_checkpoint_pattern": f"{CHECKPOINT}/{_KEPT_CHECKPOINT.pattern}",
    }


# Which frames a command works on: None every frame, a (first, last) tuple an inclusive range, or
# any other collection of frame numbers (a set, a range: the CLI's `--frames 1-72x2`).
FrameSelection = tuple[int, int] | AbstractSet[int] | range | None


def frames_in(available: list[int], selection: FrameSelection) -> list[int]:
    """The frames of `available` that `selection` names, in the order of `available`."""
    if selection is None:
        return list(available)
    if isinstance(selection, tuple):
        first, last = selection
        return [f for f in available if first <= f <= last]
    return [f for f in available if f in selection]


def describe_frames(selection: FrameSelection) -> str:
    """A selection as a message names it: `3:9`, or the set's count and bounds."""
    if selection is None:
        return "all frames"
    if isinstance(selection, tuple):
        return f"{selection[0]}:{selection[1]}"
    frames = sorted(selection)
    if not frames:
        return "no frames"
    return f"the {len(frames)} frames asked for ({frames[0]} to {frames[-1]})"


def parse_json(text: str) -> object:
    """json.loads, with a document nested deeper than the parser's recursion (about a thousand
    levels; capilla writes three or four) as the ValueError of any other bad JSON."""
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("arrays or objects nested too deeply") from None


# A JSON escape of a UTF-16 surrogate: a pair is one character, a lone one is no text at all.
_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F][0-9a-fA-F]{2}")
_SURROGATE = re.compile("[\ud800-\udfff]")


def lone_surrogate(text: str, doc: object) -> str | None:
    """The key path of the first string in `doc` (parsed from the JSON `text`) holding a lone
    surrogate, which no file name, terminal or UTF-8 file can carry; None without one. Only a
    text that escapes a surrogate is walked."""
    if not _SURROGATE_ESCAPE.search(text):
        return None
    todo: list[tuple[str, object]] = [("", doc)]
    while todo:  # a loop, not recursion: the document may be nested hundreds deep
        where, value = todo.pop()
        if isinstance(value, str) and _SURROGATE.search(value):
            return where or "(the document)"
        if isinstance(value, dict):
            todo += [(f"{where}.{k}" if where else str(k), v) for k, v in value.items()]
            todo += [(where or "(a key)", k) for k in value]
        elif isinstance(value, list):
            todo += [(f"{where}[{i}]", v) for i, v in enumerate(value)]
    return None


def damaged(path: str | Path, what: str, err: BaseException | str) -> CacheError:
    """The CacheError for a file that cannot be read, quoting at most MESSAGE_LIMIT characters of
    the library's reason (OpenVDB quotes the garbage it read)."""
    reason = str(err)
    if len(reason) > MESSAGE_LIMIT:
        reason = reason[:MESSAGE_LIMIT] + "..."
    return CacheError(f"{path}: unreadable {what} (damaged or truncated?): {reason}")


# ---------------------------------------------------------------------------------------------
# Atomic writes


def _fsync_dir(folder: Path) -> None:
    oscompat.fsync_dir(folder)


def _disk_full(e: OSError) -> bool:
    return e.errno in (errno.ENOSPC, errno.EDQUOT)


def temporary(path: str | Path, pid: int | None = None) -> Path:
    """The temporary name `path` is written under before its rename: NAME.tmp-PID."""
    path = Path(path)
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid() if pid is None else pid}")


_TEMPORARY = re.compile(rf"^(?P<name>.+){re.escape(TMP_MARK)}(?P<pid>\d+)(?P<ext>\.[A-Za-z]+)?$")


def temporary_owner(name: str) -> tuple[str, int] | None:
    """(the final name, the writer's pid) of a writer's temporary name (NAME.tmp-PID, and
    NAME.tmp-PID.EXT for USD, which picks a layer's format by its extension), else None."""
    m = _TEMPORARY.fullmatch(name)
    return (m["name"], int(m["pid"])) if m else None


def live_writer(name: str) -> int | None:
    """The pid of the live process (not this one) writing the temporary `name`, else None."""
    owner = temporary_owner(name)
    if owner is None or owner[1] == os.getpid() or not pid_alive(owner[1]):
        return None
    return owner[1]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to `path` for a writer that needs a file name (OpenVDB); when
    the body ends without an exception the temporary is fsynced, renamed over `path` and the
    folder fsynced. Raise inside the body (e.g. after checking what was written) and nothing is
    renamed. ENOSPC / EDQUOT become DiskFull; the temporary never stays behind."""
    path = Path(path)
    tmp = temporary(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        fd = os.open(tmp, oscompat.O_FSYNC_FILE)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        # Only a failed write removes its temporary: after the rename the name may already
        # belong to this process's next write of the same file.
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        if isinstance(e, OSError) and _disk_full(e):
            raise DiskFull(f"the disk is full: could not write {path}") from None
        raise
    _fsync_dir(path.parent)


def atomic_write(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically (see atomic_path)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()


def _npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _load_npz(
    path: Path, what: str, names: tuple[str, ...] | None = None, optional: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Arrays of an .npz (all, or `names` and those of `optional` it holds); FileNotFoundError
    passes through for the caller's own message, every other failure is CacheError naming the
    file. Only a regular file is opened, and an array is read only when the archive holds the
    bytes its header claims."""
    try:
        with open_regular(path, ARRAYS_BYTES) as f:
            if f.read(len(_ZIP_MAGIC)) != _ZIP_MAGIC:
                raise ValueError("not an .npz archive")
            f.seek(0)
            with np.load(f, allow_pickle=False) as data:
                keys = data.files if names is None else names
                missing = [k for k in keys if k not in data.files]
                if missing:
                    raise KeyError(f"no array {missing[0]!r}")
                keys = [*keys, *(k for k in optional if k in data.files)]
                for k in keys:
                    _npy_shape(data.zip, k)
                return {k: data[k] for k in keys}
    except FileNotFoundError:
        raise
    except _NPZ_ERRORS as e:  # NotReadable included
        raise damaged(path, what, e) from None


_ZIP_MAGIC = b"PK\x03\x04"


def _npy_shape(z: zipfile.ZipFile, key: str) -> tuple[int, ...]:
    """The shape in the header of array `key` of an .npz, if the archive holds its data: a header
    claiming 1e12 rows would otherwise be allocated before a byte is read. ValueError if not."""
    member = f"{key}.npy" if f"{key}.npy" in z.namelist() else key
    info = z.getinfo(member)
    with z.open(info) as f:
        version = np.lib.format.read_magic(f)
        shape, _, dtype = np.lib.format._read_array_header(f, version)
        held = info.file_size - f.tell()
    claimed = math.prod(shape) * dtype.itemsize
    if claimed > held:
        raise ValueError(
            f"the header of {member} claims shape {shape} ({claimed:,} bytes) but the archive "
            f"holds {held:,} bytes of it"
        )
    return shape


# ---------------------------------------------------------------------------------------------
# The manifest


@dataclass
class Manifest:
    """manifest.json, typed. The one set of defaults: a field without one must be in the file.

    frame_stats: frame key -> the bake's record of that frame (time, particles, steps, dt_min,
    dt_max, mean_iterations, mean_density_error, removed_total, wall_s). meshing: the meshing
    settings and "frames": frame key -> meshing stats. export: the latest USD export's record.
    extra: keys this version does not know, kept as they were.
    """

    fps: float
    frames: list[int]  # [first, last], inclusive
    particle_radius: float  # m
    scene_name: str = ""
    scene: dict = field(default_factory=dict)  # the resolved scene (JSON form)
    scene_sha256: str = ""
    rest_density: float | None = None  # kg/m^3; None in caches not written by the baker
    created: str = ""
    complete: bool = False
    removed_particles: int = 0
    wall_s: float = 0.0
    frame_stats: dict[str, dict] = field(default_factory=dict)
    meshing: dict = field(default_factory=dict)
    export: dict | None = None
    # Which resolved scene made which frames: [{"frames": [a, b], "scene_sha256": ...}], in
    # frame order; a re-bake from frame N starts a new range (empty in caches baked before).
    scene_ranges: list[dict] = field(default_factory=list)
    blend_file: str | None = None  # the .blend whose extension made this cache, when one did
    extra: dict = field(default_factory=dict)
    format: str = FORMAT
    version: int = VERSION

    _TYPES = {
        "fps": (int, float),
        "frames": list,
        "particle_radius": (int, float),
        "scene_name": str,
        "scene": dict,
        "scene_sha256": str,
        "rest_density": (int, float, type(None)),
        "created": str,
        "complete": bool,
        "removed_particles": int,
        "wall_s": (int, float),
        "frame_stats": dict,
        "meshing": dict,
        "export": (dict, type(None)),
        "scene_ranges": list,
        "blend_file": (str, type(None)),
        "version": int,
    }

    @classmethod
    def from_json(cls, doc: object, path: str | Path) -> Manifest:
        """Validate a parsed manifest.json; CacheError names the file and the key."""
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise CacheError(f"{path}: not a capilla cache manifest (format is not {FORMAT!r})")
        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        values = {}
        for f in dataclasses.fields(cls):
            if f.name == "extra" or f.name not in doc:
                continue
            v = doc[f.name]
            types = cls._TYPES.get(f.name)
            if types is not None and (
                not isinstance(v, types) or (isinstance(v, bool) and bool not in _tuple(types))
            ):
                raise CacheError(f"{path}: {f.name}: {json.dumps(v)[:80]} has the wrong type")
            values[f.name] = v
        for f in dataclasses.fields(cls):
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if required and f.name not in values:
                raise CacheError(f"{path}: no {f.name} (a key every manifest has)")
        m = cls(**values, extra={k: v for k, v in doc.items() if k not in known})
        if not (m.particle_radius > 0 and np.isfinite(m.particle_radius)):
            raise CacheError(f"{path}: particle_radius {m.particle_radius} is not positive")
        if not m.fps > 0:
            raise CacheError(f"{path}: fps {m.fps} is not positive")
        if len(m.frames) != 2 or not all(isinstance(x, int) for x in m.frames):
            raise CacheError(f"{path}: frames {m.frames} is not [first, last]")
        if not 0 <= m.frames[0] <= m.frames[1] <= MAX_FRAME:
            raise CacheError(
                f"{path}: frames {m.frames}: a scene's frames go from 0 to {MAX_FRAME}, first "
                "<= last"
            )
        _check_frame_records(m.frame_stats, path, "frame_stats")
        if not isinstance(m.meshing.get("frames", {}), dict):
            raise CacheError(f"{path}: meshing.frames is not a table of frames")
        _check_frame_records(m.meshing.get("frames", {}), path, "meshing.frames")
        return m

    def to_json(self) -> dict:
        doc = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("extra", "format", "version")
        }
        if not self.meshing:
            del doc["meshing"]
        if self.export is None:
            del doc["export"]
        if not self.scene_ranges:
            del doc["scene_ranges"]
        if self.blend_file is None:
            del doc["blend_file"]
        return {"format": self.format, "version": self.version, **doc, **self.extra}

    def frame_time(self, frame: int) -> float:
        """Simulated time of an output frame: as baked, else t = (frame - first) / fps."""
        stats = self.frame_stats.get(frame_key(frame))
        if stats is not None and isinstance(stats.get("time"), int | float):
            return float(stats["time"])
        return (frame - self.frames[0]) / float(self.fps)

    def meshed(self) -> dict[str, dict]:
        """meshing.frames: frame key -> meshing stats (created empty when missing)."""
        return self.meshing.setdefault("frames", {})


def _check_frame_records(records: dict, path: str | Path, name: str) -> None:
    """Every key a frame number (ASCII digits: what frame_key writes, what int() reads), every
    value a record: readers and `free` rely on both."""
    for key, value in records.items():
        if not (key.isascii() and key.isdigit() and isinstance(value, dict)):
            shown = json.dumps(key)[:40]
            raise CacheError(f"{path}: {name}: {shown} is not a frame number with its record")


def _tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)


# ---------------------------------------------------------------------------------------------
# The lock


def pid_alive(pid: int) -> bool:
    return oscompat.pid_alive(pid)


def _write_tag(fd: int, path: Path, text: str) -> None:
    """Write a lock's or a writer's name tag to the new file `fd` at `path`; a write that fails
    (DiskFull for a full disk) takes the file with it, so no empty tag names nobody."""
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
    except OSError as e:
        path.unlink(missing_ok=True)
        if _disk_full(e):
            raise DiskFull(f"the disk is full: could not write {path}") from None
        raise


class BakeLock:
    """CACHE/lock holding the owner's pid, taken with O_EXCL; a lock whose owner is dead is taken
    over (with a warning). A second bake into a cache being baked gets CacheInUse."""

    def __init__(self, cache: Cache, warn: Callable[[str], None]):
        self.cache = cache
        self.path = cache.root / LOCK
        self.warn = warn

    def __enter__(self) -> BakeLock:
        for _ in range(2):
            try:
                fd = os.open(
                    self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY | oscompat.O_BINARY, 0o644
                )
            except FileExistsError:
                pid = self.cache.lock_pid()
                if pid and pid != os.getpid() and pid_alive(pid):
                    raise CacheInUse(
                        f"{self.cache.root}: the cache is being baked by process {pid}; wait for "
                        "it to finish or stop it first"
                    ) from None
                if self.path.is_dir() and not self.path.is_symlink():  # unlink cannot take it
                    raise CacheError(
                        f"{self.path}: a folder where the bake's lock file belongs (capilla "
                        "never makes one); remove it and run the command again"
                    ) from None
                left = f"left by dead process {pid}" if pid else "that names no live process"
                self.warn(f"taking over the lock of {self.cache.root} {left}")
                self.path.unlink(missing_ok=True)
                continue
            _write_tag(fd, self.path, str(os.getpid()))
            return self
        raise CacheInUse(f"{self.path}: could not take the lock")

    def __exit__(self, *exc: object) -> None:
        self.path.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------
# The cache


class Cache:
    """A cache folder. Paths, frame files, the manifest, step statistics, checkpoint, lock and
    what the format owns. Creating one touches nothing on disk."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"Cache({str(self.root)!r})"

    def __str__(self) -> str:
        return str(self.root)

    @classmethod
    def of(cls, cache: Cache | str | Path) -> Cache:
        """The Cache itself, or the Cache of a folder: what the public entry points (the Python
        API of plugin/commands.py, the CLI) call once, so everything below takes a Cache."""
        return cache if isinstance(cache, Cache) else cls(cache)

    # -- paths ---------------------------------------------------------------------------------

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    @property
    def scene_path(self) -> Path:
        """scene.toml: the resolved scene, mesh paths relative to the cache (input/...)."""
        return self.root / SCENE

    @property
    def input_dir(self) -> Path:
        return self.root / INPUT

    @property
    def boundary_path(self) -> Path:
        return self.root / BOUNDARY

    @property
    def checkpoint_path(self) -> Path:
        return self.root / CHECKPOINT / CHECKPOINT_FILE

    @property
    def stats_path(self) -> Path:
        return self.root / STATS

    @property
    def plot_path(self) -> Path:
        return self.root / PLOT

    @property
    def usd_path(self) -> Path:
        return self.root / USD

    def frame_path(self, folder: str, frame: int) -> Path:
        return self.root / folder / frame_name(frame, FRAME_FOLDERS[folder])

    def particles(self, frame: int) -> Path:
        return self.frame_path(PARTICLES, frame)

    def surface(self, frame: int) -> Path:
        return self.frame_path(SURFACE, frame)

    def mesh(self, frame: int) -> Path:
        return self.frame_path(MESH, frame)

    def preview(self, frame: int) -> Path:
        return self.frame_path(PREVIEW, frame)

    def input_file(self, name: str) -> tuple[Path, str]:
        """(path, the scene's relative path "input/NAME") of an input mesh copy."""
        return self.input_dir / name, f"{INPUT}/{name}"

    # -- frames on disk ------------------------------------------------------------------------

    def frames(self, folder: str = PARTICLES) -> list[int]:
        """Frames with a file in `folder` (particles, surface, mesh, preview), ascending;
        temporaries and other names ignored."""
        d = self.root / folder
        if not d.is_dir():
            return []
        ext = FRAME_FOLDERS[folder]
        return sorted(f for p in d.iterdir() if (f := frame_of(p.name, ext)) is not None)

    # -- manifest ------------------------------------------------------------------------------

    def is_cache(self) -> bool:
        return self.manifest_path.is_file()

    def manifest(self) -> Manifest:
        path = self.manifest_path
        try:
            text = read_regular(path, MANIFEST_BYTES).decode("utf-8")
        except FileNotFoundError:
            raise CacheError(f"{self.root}: not a capilla cache (no {MANIFEST})") from None
        except (OSError, ValueError) as e:  # NotReadable and UnicodeDecodeError included
            raise damaged(path, "manifest", e) from None
        try:
            doc = parse_json(text)
        except ValueError as e:
            raise damaged(path, "manifest", e) from None
        if (key := lone_surrogate(text, doc)) is not None:
            raise CacheError(
                f"{path}: {key}: holds a lone surrogate (a \\uD800-\\uDFFF escape without its "
                "pair), which is not text; capilla never writes one"
            )
        return Manifest.from_json(doc, path)

    @contextlib.contextmanager
    def _manifest_lock(self) -> Iterator[None]:
        if not self.root.is_dir():
            raise CacheError(f"{self.root}: no such cache folder")
        with self._flocked(MANIFEST_LOCK, oscompat.LOCK_EX):
            yield

    @contextlib.contextmanager
    def _flocked(self, name: str, mode: int) -> Iterator[None]:
        """flock a lock file of the cache; never through a link (it could reach outside). A
        lock that cannot be taken now (LOCK_NB) raises BlockingIOError; one that is not a
        file, or that free removed while this waited for it, raises CacheError / CacheInUse."""
        path = self.root / name
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | oscompat.O_NOFOLLOW, 0o644)
        except OSError as e:
            raise CacheError(f"{path}: cannot open the lock file: {e.strerror}") from None
        try:
            oscompat.flock(fd, mode)
            try:
                same = os.fstat(fd).st_ino == os.lstat(path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # a free removed it between our open and our flock
                raise CacheInUse(f"{self.root}: the cache was freed meanwhile; start again")
            yield
        finally:
            os.close(fd)  # closing releases the lock

    def write_manifest(self, manifest: Manifest) -> None:
        """Replace the manifest (a new bake, or tests). Stages that add to an existing one use
        update_manifest, which cannot lose another writer's update."""
        self.root.mkdir(parents=True, exist_ok=True)
        with self._manifest_lock():
            self._write_manifest(manifest)

    def _write_manifest(self, manifest: Manifest) -> None:
        text = json.dumps(manifest.to_json(), indent=1) + "\n"
        atomic_write(self.manifest_path, text.encode("utf-8"))

    @contextlib.contextmanager
    def update_manifest(self) -> Iterator[Manifest]:
        """Read-modify-write of the manifest under an exclusive flock of CACHE/.manifest.lock,
        re-reading inside the lock: a bake, a mesher and an export running at once each keep
        the others' records. Keep the body short (no meshing or simulating inside)."""
        with self._manifest_lock():
            m = self.manifest()
            yield m
            self._write_manifest(m)

    # -- frames --------------------------------------------------------------------------------

    def write_frame(
        self,
        frame: int,
        position: np.ndarray,
        velocity: np.ndarray,
        ids: np.ndarray,
        age: np.ndarray | None = None,
        source: np.ndarray | None = None,
        *,
        color: np.ndarray | None = None,
    ) -> None:
        """One frame's particles; `speed` is written as |velocity| of the float32 velocity, so
        the two agree in the file. age, source and color are left out when not given."""
        vel = np.asarray(velocity, np.float32)
        arrays = {
            "position": np.asarray(position, np.float32),
            "velocity": vel,
            "id": np.asarray(ids, np.uint32),
            "speed": np.sqrt((vel.astype(np.float64) ** 2).sum(axis=-1)).astype(np.float32),
        }
        for name, a, dtype in (("age", age, np.float32), ("source", source, np.int32)):
            if a is not None:
                arrays[name] = np.asarray(a, dtype)
        if color is not None:
            arrays["color"] = np.asarray(color, np.float32)
        atomic_write(self.particles(frame), _npz_bytes(**arrays))

    def read_frame(self, frame: int) -> dict[str, np.ndarray]:
        """One frame's particles: position (N,3) float32 m, velocity (N,3) float32 m/s, id (N,)
        uint32, and the attributes the frame has (FRAME_ATTRIBUTES: caches baked before them
        lack them). CacheError if it is not baked or cannot be read."""
        path = self.particles(frame)
        try:
            d = _load_npz(
                path, "particle file", ("position", "velocity", "id"), tuple(FRAME_ATTRIBUTES)
            )
        except FileNotFoundError:
            raise CacheError(f"{path}: frame {frame} is not baked") from None
        n = len(d["id"])
        if d["id"].ndim != 1 or d["position"].shape != (n, 3) or d["velocity"].shape != (n, 3):
            raise damaged(path, "particle file", "arrays of mismatched shapes")
        for name, (shape, kind) in FRAME_ATTRIBUTES.items():
            a = d.get(name)
            if a is not None and (a.shape != (n, *shape) or a.dtype.kind != kind):
                raise damaged(path, "particle file", f"its {name} is not one value a particle")
        return d

    def attributes(self, frame: int) -> list[str]:
        """The per-particle arrays a frame file holds (without reading the data)."""
        path = self.particles(frame)
        try:
            with open_regular(path, ARRAYS_BYTES) as f, zipfile.ZipFile(f) as z:
                names = [n[: -len(".npy")] for n in z.namelist() if n.endswith(".npy")]
        except (*_NPZ_ERRORS, IndexError) as e:
            raise damaged(path, "particle file", e) from None
        return [n for n in ("position", "velocity", "id", *FRAME_ATTRIBUTES) if n in names]

    def frame_count(self, frame: int) -> int:
        """A frame's particle count from the .npy header in its archive, without the data."""
        path = self.particles(frame)
        try:
            with open_regular(path, ARRAYS_BYTES) as f, zipfile.ZipFile(f) as z:
                return int(_npy_shape(z, "id")[0])
        except (*_NPZ_ERRORS, IndexError) as e:  # NotReadable included; IndexError: no rows
            raise damaged(path, "particle file", e) from None

    def wetness(self, frame: int) -> Path:
        return self.frame_path(WETNESS, frame)

    def write_wetness(self, frame: int, wetness: np.ndarray) -> None:
        """wetness/fluid_####.npz: each boundary particle's wetness (boundary.npz's order) at
        the frame, float16 (0 dry to 1 wet; half precision is 1/2048 near 1)."""
        atomic_write(self.wetness(frame), _npz_bytes(wetness=np.asarray(wetness, np.float16)))

    def read_wetness(self, frame: int) -> np.ndarray | None:
        """A frame's wetness as float32 (M,), None when the frame has none (a cache baked
        before wetness, or without boundaries); CacheError if the file is damaged."""
        path = self.wetness(frame)
        try:
            a = _load_npz(path, "wetness file", ("wetness",))["wetness"]
        except FileNotFoundError:
            return None
        if a.ndim != 1 or a.dtype.kind != "f":
            raise damaged(path, "wetness file", "not one value a boundary particle")
        return a.astype(np.float32)

    def write_boundary(self, position: np.ndarray, volume: np.ndarray, obj: np.ndarray) -> None:
        atomic_write(
            self.boundary_path,
            _npz_bytes(
                position=np.asarray(position, np.float32),
                volume=np.asarray(volume, np.float32),
                object=np.asarray(obj, np.int32),
            ),
        )

    def read_boundary(self) -> dict[str, np.ndarray]:
        """Boundary particles: position (M,3) float32 m, volume (M,) float32 m^3, object (M,)
        int32 (index of the scene's boundary)."""
        try:
            return _load_npz(self.boundary_path, "boundary file")
        except FileNotFoundError:
            raise CacheError(f"{self.boundary_path}: no boundary file") from None

    # -- step statistics -----------------------------------------------------------------------

    def append_stats(self, lines: list[dict]) -> None:
        """Append one JSON line per step to stats.jsonl."""
        if not lines:
            return
        try:
            with open(self.stats_path, "a", encoding="utf-8") as f:
                f.write("".join(json.dumps(line) + "\n" for line in lines))
                f.flush()
        except OSError as e:
            if _disk_full(e):
                raise DiskFull(f"the disk is full: could not write {self.stats_path}") from None
            raise

    def _stats_lines(self) -> list[tuple[str, dict]]:
        """(text, parsed) per step line. The one torn-line rule: the writer ends every line
        with a newline, so a last line without one is a writer killed mid-line and is left out;
        any other line that is not a step record makes the file damaged. Missing file: []."""
        path = self.stats_path
        try:
            raw = read_regular(path, STATS_BYTES)
        except FileNotFoundError:
            return []
        except (OSError, ValueError) as e:  # NotReadable included
            raise damaged(path, "step statistics", e) from None
        lines = raw.split(b"\n")[:-1]  # the last piece is b"" or a torn line
        out = []
        for number, line in enumerate(lines, 1):
            try:
                text = line.decode("utf-8")
                d = parse_json(text)
                if not isinstance(d, dict) or not isinstance(d.get("frame"), int):
                    raise ValueError("not a step record with a frame number")
            except ValueError as e:  # UnicodeDecodeError and JSONDecodeError included
                raise damaged(f"{path}, line {number}", "step statistics", e) from None
            out.append((text, d))
        return out

    def read_stats(self) -> list[dict]:
        """stats.jsonl's steps, in order: {"frame", "t", "dt", "iterations", "density_error",
        "v_max", "a_max", "n", ...}. CacheError if a line other than a torn last one is bad."""
        return [d for _, d in self._stats_lines()]

    def truncate_stats(self, before_frame: int) -> int:
        """Keep the steps of frames before `before_frame` (and drop a torn last line); returns
        how many steps were dropped."""
        if not self.stats_path.exists():
            return 0
        lines = self._stats_lines()
        keep = [text for text, d in lines if d["frame"] < before_frame]
        atomic_write(self.stats_path, "".join(t + "\n" for t in keep).encode("utf-8"))
        return len(lines) - len(keep)

    def clear_stats(self) -> None:
        self.stats_path.unlink(missing_ok=True)

    # -- checkpoint ----------------------------------------------------------------------------

    def write_checkpoint(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """checkpoint/state.npz: full-precision `arrays` and a JSON `meta` whose "next_frame" is
        the frame a resume bakes first."""
        if not isinstance(meta.get("next_frame"), int):
            raise ValueError("a checkpoint's meta needs next_frame")
        atomic_write(self.checkpoint_path, _npz_bytes(meta=np.array(json.dumps(meta)), **arrays))

    def has_checkpoint(self) -> bool:
        return self.checkpoint_path.is_file()

    def kept_checkpoint_path(self, frame: int) -> Path:
        """checkpoint/state_####.npz: the state after `frame`, kept for a re-bake from later."""
        return self.root / CHECKPOINT / f"state_{frame_key(frame)}.npz"

    def kept_checkpoints(self) -> dict[int, Path]:
        """frame -> the kept checkpoint of the state after it, in frame order."""
        folder = self.root / CHECKPOINT
        if not folder.is_dir():
            return {}
        found = {}
        for p in folder.iterdir():
            m = _KEPT_CHECKPOINT.match(p.name)
            if m and p.is_file():
                found[int(m.group(1))] = p
        return dict(sorted(found.items()))

    def keep_checkpoint(self, frame: int) -> None:
        """Keep the checkpoint just written (the state after `frame`) as state_####.npz: a hard
        link, so it costs no second write (a copy where the file system has no links)."""
        dest = self.kept_checkpoint_path(frame)
        with atomic_path(dest) as tmp:
            try:
                os.link(self.checkpoint_path, tmp)
            except OSError:
                tmp.write_bytes(read_regular(self.checkpoint_path, ARRAYS_BYTES))

    def read_checkpoint(
        self, names: tuple[str, ...], optional: tuple[str, ...] = (), path: Path | None = None
    ) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays `names` and those of `optional` it holds, meta) of the checkpoint (`path`:
        a kept one, default the latest); CacheError if there is none or it is damaged."""
        path = self.checkpoint_path if path is None else path
        try:
            data = _load_npz(path, "checkpoint", ("meta", *names), optional)
        except FileNotFoundError:
            raise CacheError(f"{self.root}: no checkpoint to resume from") from None
        return data, self._meta(path, data.pop("meta"))

    def checkpoint_next_frame(self) -> int | None:
        """The frame the checkpoint resumes with; None without a checkpoint."""
        try:
            data = _load_npz(self.checkpoint_path, "checkpoint", ("meta",))
        except FileNotFoundError:
            return None
        return self._meta(self.checkpoint_path, data["meta"])["next_frame"]

    @staticmethod
    def _meta(path: Path, arr: np.ndarray) -> dict:
        try:
            meta = parse_json(str(arr))
            if not isinstance(meta, dict) or not isinstance(meta.get("next_frame"), int):
                raise ValueError("its meta has no next_frame")
        except ValueError as e:
            raise damaged(path, "checkpoint", e) from None
        return meta

    # -- what is stale: the one answer meshing, export, the farm, info and the extension use -----

    def unmeshed(
        self,
        frames: list[int] | None = None,
        settings_id: str | None = None,
        manifest: Manifest | None = None,
    ) -> list[int]:
        """Baked frames (among `frames`; None: all) that meshing has still to do: no record in
        the manifest's meshing table (a run records a frame only once both its files are in
        place), a record made with other settings than `settings_id` (None: any settings), or
        a missing surface or mesh file."""
        m = self.manifest() if manifest is None else manifest
        records = m.meshed()
        todo = []
        for f in self.frames(PARTICLES) if frames is None else frames:
            rec = records.get(frame_key(f))
            done = (
                isinstance(rec, dict)
                and (settings_id is None or rec.get("settings") == settings_id)
                and self.surface(f).is_file()
                and self.mesh(f).is_file()
            )
            if not done:
                todo.append(f)
        return todo

    def export_stage(self, manifest: Manifest | None = None) -> Path | None:
        """The USD stage the manifest's export record names (None without a record)."""
        rec = (self.manifest() if manifest is None else manifest).export
        if not isinstance(rec, dict) or not isinstance(rec.get("usd"), str):
            return None
        usd = Path(rec["usd"])
        return usd if usd.is_absolute() else self.root / usd

    def export_current(self, manifest: Manifest | None = None) -> bool:
        """Whether the recorded export shows what the cache holds now: its stage exists, it
        spans the baked frames, and it has the surface of as many frames as are meshed."""
        m = self.manifest() if manifest is None else manifest
        stage, baked = self.export_stage(m), self.frames(PARTICLES)
        if stage is None or not stage.is_file() or not baked:
            return False
        meshed = len(baked) - len(self.unmeshed(baked, manifest=m))
        return m.export.get("frames") == [baked[0], baked[-1]] and (
            m.export.get("surface_frames") == meshed
        )

    # -- the locks -----------------------------------------------------------------------------

    @contextlib.contextmanager
    def _flocked_now(self, name: str, mode: int, refusal: Callable[[], str]) -> Iterator[None]:
        """_flocked without waiting: CacheInUse(refusal()) when another process holds it."""
        with contextlib.ExitStack() as stack:
            try:
                stack.enter_context(self._flocked(name, mode | oscompat.LOCK_NB))
            except BlockingIOError:
                raise CacheInUse(f"{self.root}: {refusal()}") from None
            yield

    @contextlib.contextmanager
    def writing(self, doing: str) -> Iterator[None]:
        """Hold the writers' lock shared while a bake, a mesh or an export writes ("baked",
        "meshed", "exported": what a free refused meanwhile says), registered as
        .writing-PID so the refusal can name the process; CacheInUse while a free holds it."""

        def refusal() -> str:
            return "the cache is being freed; wait for it to finish first"

        with self._flocked_now(WRITERS_LOCK, oscompat.LOCK_SH, refusal):
            mark = self.root / f"{WRITING_MARK}{os.getpid()}"
            if mark.exists():  # nested (an export called inside a bake's callback): the outer's
                yield
                return
            fd = os.open(
                mark,
                os.O_WRONLY | os.O_CREAT | os.O_EXCL | oscompat.O_NOFOLLOW | oscompat.O_BINARY,
                0o644,
            )
            _write_tag(fd, mark, doing)
            try:
                yield
            finally:
                mark.unlink(missing_ok=True)

    def writers(self) -> list[tuple[int, str]]:
        """(pid, what it does) of the live processes registered as writing this cache."""
        out = []
        for mark in self.root.glob(f"{WRITING_MARK}*"):
            pid_text = mark.name[len(WRITING_MARK) :]
            if not pid_text.isdigit() or not pid_alive(int(pid_text)):
                continue
            try:
                doing = read_regular(mark, LOCK_BYTES).decode(errors="replace").strip()
            except (OSError, ValueError):
                doing = "written"
            out.append((int(pid_text), doing or "written"))
        return sorted(out)

    def freeing(self) -> contextlib.AbstractContextManager[None]:
        """Hold the writers' lock exclusively (free); CacheInUse naming the writers while any
        holds it."""

        def refusal() -> str:
            who = " and ".join(f"{doing} by process {pid}" for pid, doing in self.writers())
            return (
                f"the cache is being {who or 'written by another command'}; "
                "wait for it to finish or stop it before freeing"
            )

        return self._flocked_now(WRITERS_LOCK, oscompat.LOCK_EX, refusal)

    def exporting(self) -> contextlib.AbstractContextManager[None]:
        """One export of a cache at a time (two would remove each other's clip layers):
        CacheInUse naming the other."""

        def refusal() -> str:
            others = [pid for pid, doing in self.writers() if doing == "exported"]
            return (
                f"the cache is being exported by process {others[0] if others else 'another'}; "
                "wait for it to finish first"
            )

        return self._flocked_now(EXPORT_LOCK, oscompat.LOCK_EX, refusal)

    def bake_lock(self, warn: Callable[[str], None]) -> BakeLock:
        return BakeLock(self, warn)

    def lock_pid(self) -> int | None:
        """The pid in CACHE/lock (None without a readable one)."""
        try:
            text = read_regular(self.root / LOCK, LOCK_BYTES).decode(errors="replace").strip()
        except (OSError, ValueError):  # NotReadable included: no pid to read
            return None
        return int(text) if text.isdigit() else None

    def baking_pid(self) -> int | None:
        """The pid of a live process baking this cache, else None."""
        pid = self.lock_pid()
        return pid if pid and pid != os.getpid() and pid_alive(pid) else None

    # -- input meshes --------------------------------------------------------------------------

    def write_input(self, name: str, source: Path) -> str:
        """Copy a mesh the scene uses into input/NAME (unless it is that file already); returns
        the scene's relative path to it."""
        dest, rel = self.input_file(name)
        if not (dest.exists() and dest.resolve() == source.resolve()):
            atomic_write(dest, read_regular(source, MESH_BYTES))
        return rel

    # -- what the format owns ------------------------------------------------------------------

    def _inputs(self, manifest: Manifest | None) -> set[str]:
        """input/ files the resolved scene refers to."""
        if manifest is None:
            return set()
        return {
            item[name]
            for _, item, name in scene_files(manifest.scene)
            if str(item[name]).startswith(INPUT + "/")
        }

    def _export_files(self, manifest: Manifest | None) -> tuple[set[Path], set[Path]]:
        """(files, folders) of USD exports inside the cache: the recorded one and the default
        names, with their clip layers."""
        files: set[Path] = set()
        folders: set[Path] = set()
        stages = [self.root / f"fluid{s}" for s in USD_SUFFIXES]
        rec = manifest.export if manifest is not None else None
        if isinstance(rec, dict):
            for key in ("usd", "topology", "clip_manifest"):
                if isinstance(rec.get(key), str):
                    files.add(self.root / rec[key])
            if isinstance(rec.get("usd"), str):
                stages.append(self.root / rec["usd"])
            if isinstance(rec.get("layers_folder"), str):
                folders.add(self.root / rec["layers_folder"])
        for stage in stages:
            files |= {
                stage,
                stage.with_name(f"{stage.stem}.topology{stage.suffix}"),
                stage.with_name(f"{stage.stem}.manifest{stage.suffix}"),
            }
            folders.add(stage.with_name(f"{stage.stem}_frames"))
        root = self.root.resolve()
        inside = {p for p in files if _within(p, root)}
        return inside, {p for p in folders if _within(p, root) and p.resolve() != root}

    def owned(self, manifest: Manifest | None = None, inputs: set[str] | None = None) -> list[Path]:
        """Every file on disk that the format wrote (or may write), deepest first: frame files,
        checkpoint, stats, boundary, manifest, scene, input meshes the scene uses, lock files,
        previews, the plot, USD exports inside the cache and temporaries. Folders are not
        listed; `remove` deletes a folder once nothing is left in it."""
        inputs = self._inputs(manifest) if inputs is None else inputs
        out: list[Path] = []
        export_files, export_folders = self._export_files(manifest)
        for dirpath, dirnames, filenames in os.walk(self.root):
            d = Path(dirpath)
            rel_dir = d.relative_to(self.root).as_posix()
            for name in filenames + [n for n in dirnames if (d / n).is_symlink()]:
                p = d / name
                rel = f"{rel_dir}/{name}" if rel_dir != "." else name
                if TMP_MARK in name or self._owns(rel, p, inputs, export_files, export_folders):
                    out.append(p)
        return sorted(out, key=lambda p: (-len(p.parts), str(p)))

    def _owns(self, rel: str, p: Path, inputs, export_files, export_folders) -> bool:
        parts = rel.split("/")
        if len(parts) == 1:
            return rel in (
                MANIFEST,
                SCENE,
                BOUNDARY,
                STATS,
                LOCK,
                MANIFEST_LOCK,
                WRITERS_LOCK,
                EXPORT_LOCK,
                STOP_REQUEST,
                PLOT,
            ) or (p in export_files or rel.startswith(WRITING_MARK))
        if len(parts) == 2:
            folder, name = parts
            if folder in FRAME_FOLDERS:
                return frame_of(name, FRAME_FOLDERS[folder]) is not None
            if folder == CHECKPOINT:
                return name == CHECKPOINT_FILE or _KEPT_CHECKPOINT.match(name) is not None
            if folder == INPUT:
                return rel in inputs
        if p.parent in export_folders:
            stem = p.parent.name[: -len("_frames")]
            return re.fullmatch(rf"{re.escape(stem)}_\d{{4,}}\.usd[ac]?", p.name) is not None
        return p in export_files

    def foreign(
        self, manifest: Manifest | None = None, inputs: set[str] | None = None
    ) -> list[str]:
        """Files (and empty folders) in the cache that the format did not write, relative."""
        owned = set(self.owned(manifest, inputs))
        out = []
        for dirpath, dirnames, filenames in os.walk(self.root):
            d = Path(dirpath)
            for name in filenames + [n for n in dirnames if (d / n).is_symlink()]:
                if d / name not in owned:
                    out.append((d / name).relative_to(self.root).as_posix())
            empty = d != self.root and not dirnames and not filenames
            if empty and d.relative_to(self.root).as_posix() not in _FOLDERS:
                out.append(d.relative_to(self.root).as_posix() + "/")
        return sorted(out)

    def remove(self, paths: list[Path]) -> list[str]:
        """Delete `paths` (owned files), then every folder of theirs left empty, up to and
        including the cache folder itself; returns the relative paths removed."""
        removed = []
        folders = set()
        for p in paths:
            if p.is_symlink() or p.exists():
                p.unlink()
                removed.append(p.relative_to(self.root).as_posix())
            folders |= {q for q in p.parents if _within(q, self.root.resolve())}
        if paths:  # and the format's folders a failed writer left empty
            folders |= {self.root / n for n in _FOLDERS if not (self.root / n).is_symlink()}
        for d in sorted(folders, key=lambda q: -len(q.parts)):
            with contextlib.suppress(FileNotFoundError, OSError):
                d.rmdir()  # only when empty: a foreign file keeps its folder
        return removed

    def remove_temporaries(self) -> int:
        """Delete `*.tmp-PID` files a killed writer left behind (a live writer's, say an export
        beside this bake, stay); returns how many."""
        n = 0
        for p in self.root.rglob(f"*{TMP_MARK}*"):
            if live_writer(p.name) is None and (not p.is_dir() or p.is_symlink()):
                p.unlink(missing_ok=True)
                n += 1
        return n


def _within(p: Path, root: Path) -> bool:
    try:
        p.resolve().relative_to(root)
        return True
    except ValueError:
        return False


# ---------------------------------------------------------------------------------------------
# Shortcuts over Cache for scripts, benchmarks and tests.


def read_manifest(cache: str | Path) -> dict:
    """The manifest as its JSON document (validated)."""
    return Cache(cache).manifest().to_json()


def write_manifest(cache: str | Path, doc: dict) -> None:
    """Write a manifest given as its JSON document (validated first)."""
    c = Cache(cache)
    c.write_manifest(Manifest.from_json(doc, c.manifest_path))


def baked_frames(cache: str | Path) -> list[int]:
    return Cache(cache).frames(PARTICLES)


def read_frame(cache: str | Path, frame: int) -> dict[str, np.ndarray]:
    return Cache(cache).read_frame(frame)


def read_boundary(cache: str | Path) -> dict[str, np.ndarray]:
    return Cache(cache).read_boundary()


def particles_path(cache: str | Path, frame: int) -> Path:
    return Cache(cache).particles(frame)


def surface_path(cache: str | Path, frame: int) -> Path:
    return Cache(cache).surface(frame)


def mesh_path(cache: str | Path, frame: int) -> Path:
    return Cache(cache).mesh(frame)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    atomic_write(path, data)


def write_npz_atomic(path: str | Path, **arrays: np.ndarray) -> None:
    atomic_write(path, _npz_bytes(**arrays))
