"""Operators: capilla.bake, capilla.bake_from_frame, capilla.resume, capilla.cancel,
capilla.estimate, capilla.free, capilla.load and capilla.export_scene, the timer that watches
running bakes, and the handlers that stop them when Blender quits or loads another file."""

from __future__ import annotations

import atexit
import contextlib
import json
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path

import bpy

from . import export, layout, load, runner, schema

POLL_INTERVAL = 0.25  # s between timer polls while a bake runs
WAIT_INTERVAL = 0.1  # s between polls of a bake the operator waits for


class Session:
    """What the extension holds while it is enabled: the scene model's table, the running bakes
    and what is known about the configured capilla executable."""

    def __init__(self, table: dict, package: str):
        self.table = table
        self.package = package
        # The table is fixed while the extension is enabled: the panel, drawn on every redraw,
        # reads these instead of walking the schema again.
        self.scene_params = schema.scene_params(table)
        self.role_params = schema.role_params(table)
        self._supports: dict[tuple, bool] = {}
        self._flags: dict[tuple[str, str], bool] = {}
        self.names: dict[str, dict[str, str]] = {}  # cache -> {"fluid.source[0]": object name}
        self.jobs = runner.Jobs()
        # cache -> capilla's estimate (the `estimate` event's fields), from Estimate or a bake
        self.estimates: dict[str, dict] = {}
        self.noted: dict[str, runner.BakeJob] = {}  # cache -> the bake whose estimate it has
        self.staging: dict[str, Path] = {}  # cache -> the folder a re-bake's scene was written to
        self._checked: dict[str, tuple[str, str, str]] = {}  # name -> (path, version, problem)

    def supports(self, list_key: str, shape: str, field: str | None = None) -> bool:
        """schema.supports on this session's table, looked up once per question."""
        key = (list_key, shape, field)
        if key not in self._supports:
            self._supports[key] = schema.supports(self.table, list_key, shape, field)
        return self._supports[key]

    def accepts(self, exe: str, flag: str) -> bool:
        """Does this capilla's `bake` take `flag`? Asked once per executable, from its --help."""
        key = (exe, flag)
        if key not in self._flags:
            result = runner.run(exe, "bake", "--help", timeout=60)
            self._flags[key] = result.returncode == 0 and flag in result.stdout
        return self._flags[key]

    def executable_name(self, context) -> str:
        addon = context.preferences.addons.get(self.package)
        name = addon.preferences.capilla_executable if addon else "capilla"
        return bpy.path.abspath(name) if name.startswith("//") else name

    def check(self, context) -> tuple[str, str, str]:
        """(path, version, problem) for the configured capilla; problem is "" when usable and
        "warning: ..." when it works but was built for another scene model. Checked once per
        name."""
        name = self.executable_name(context)
        if name not in self._checked:
            try:
                path, version, theirs = runner.check_executable(name)
                problem = (
                    ""
                    if theirs == self.table
                    else "warning: this capilla's scene model differs from the one the "
                    "extension was built with; rebuild the extension (make blender-extension)"
                )
                self._checked[name] = (path, version, problem)
            except runner.CapillaNotFound as e:
                self._checked[name] = ("", "", str(e))
        return self._checked[name]

    def executable(self, context) -> str:
        path, _, problem = self.check(context)
        if not path:
            self._checked.pop(self.executable_name(context), None)  # look again next time
            raise runner.CapillaNotFound(problem)
        return path


session: Session | None = None


def _report_end(op, job: runner.BakeJob) -> set[str]:
    if job.state == "DONE":
        op.report({"INFO"}, f"capilla: {job.message}")
        return {"FINISHED"}
    if job.state == "CANCELLED":  # a script that goes on after Ctrl-C can tell by the result
        if bpy.app.background:  # the console line a Ctrl-C ends with, through Python's stdout
            print(f"capilla: {job.message}", flush=True)
        else:
            op.report({"WARNING"}, f"capilla: {job.message}")
        return {"CANCELLED"}
    op.report({"ERROR"}, f"capilla: {job.message}")
    return {"CANCELLED"}


def _notify(job: runner.BakeJob) -> None:
    """A bake that ended while Blender runs its UI: console, status bar and a popup."""
    print(f"capilla: {job.message}")
    wm = bpy.context.window_manager
    if bpy.app.background or wm is None or not wm.windows:
        return  # no UI to show a popup in (blender -b, the bpy module)
    icon = {"DONE": "INFO", "CANCELLED": "CANCEL"}.get(job.state, "ERROR")

    def draw(menu, _context):
        menu.layout.label(text=job.message)

    try:
        with bpy.context.temp_override(window=wm.windows[0]):
            wm.popup_menu(draw, title="capilla", icon=icon)
    except RuntimeError as e:  # the message is on the console and in the panel already
        print(f"capilla: no popup ({e})")


def _redraw(text: str | None) -> None:
    wm = bpy.context.window_manager
    if bpy.app.background or wm is None:
        return
    for window in wm.windows:
        window.workspace.status_text_set(text)
        for area in window.screen.areas:
            if area.type in {"PROPERTIES", "VIEW_3D"}:
                area.tag_redraw()


def _manifest(cache: Path) -> dict:
    try:
        doc = json.loads((cache / layout.name("manifest")).read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def fluid_lost(cache: Path) -> str:
    """How much fluid left the domain (and was removed), from the manifest: '' when none."""
    doc = _manifest(cache)
    removed = doc.get("removed_particles", 0)
    stats = doc.get("frame_stats") or {}
    if not isinstance(removed, int) or removed <= 0 or not stats:
        return ""
    try:
        last = int(stats[max(stats, key=int)].get("particles", 0))
    except (ValueError, TypeError, AttributeError):  # not a manifest this extension knows
        return ""
    share = removed / (removed + last) if removed + last else 0.0
    return f"; {removed} particles ({share:.0%} of the fluid) left the Domain and were removed"


def _follow(job: runner.BakeJob) -> None:
    """A bake that ended (or stopped) whose cache the artist has loaded: load its new frames
    into the same objects."""
    if job.state == "FAILED" or not load.loaded_objects(job.cache):
        return
    try:
        load.load(bpy.context.scene, job.argv[0], job.cache)
    except load.LoadError as e:
        job.message += f" (loading the new frames failed: {e})"


def _ended(job: runner.BakeJob) -> None:
    """What every ended bake gets, on the blocking path and from the timer alike: messages in
    Blender's terms, the lost fluid in the report, the role objects out of the render once there
    are frames, and the loaded objects updated."""
    _drop_staging(job.cache)  # a re-bake's scene: the bake copied it into the cache at its start
    note_estimate(job)
    if job.state == "FAILED":
        job.message = export.name_objects(job.message, session.names.get(str(job.cache), {}))
    elif job.state == "DONE":
        job.message += fluid_lost(job.cache)
    if job.state != "FAILED" and layout.frame_files(job.cache, "particles"):
        load.hide_roles(bpy.context.scene)
    _follow(job)


def poll_jobs() -> float | None:
    """The timer's polling step: read every running bake's progress, report the ones that
    ended, refresh the panels and the status bar. Returns the next interval, None to stop."""
    ended = session.jobs.poll_all()
    running = session.jobs.running()
    for job in (*running, *ended):
        note_estimate(job)
    _redraw(" | ".join(j.status_text for j in running) if running else None)
    for job in ended:
        _ended(job)
        _notify(job)
    return POLL_INTERVAL if running else None


def _ensure_timer() -> None:
    if not bpy.app.timers.is_registered(poll_jobs):
        bpy.app.timers.register(poll_jobs, first_interval=POLL_INTERVAL)


def stop_all() -> None:
    """Interrupt every running bake (SIGINT: each checkpoints and stays resumable)."""
    if session is not None:
        session.jobs.interrupt_all()
        for folder in session.staging.values():  # re-bakes' scenes: no _ended() will see them
            shutil.rmtree(folder, ignore_errors=True)
        session.staging.clear()


@bpy.app.handlers.persistent
def on_load_pre(*_args) -> None:
    stop_all()


def current_job(cache: Path) -> runner.BakeJob | None:
    """The cache's bake, polled now: where no timer runs (blender -b, the bpy module) nothing
    else would notice that a cancelled bake has ended."""
    job = session.jobs.get(cache)
    if job is not None and job.running:
        job.poll()
        if not job.running:
            _ended(job)
    return job


def estimate_of(job: runner.BakeJob) -> dict | None:
    """The bake's `estimate` event (capilla prints it before its first frame, after the compile
    events of a first bake), if it printed one."""
    for event in job.events:
        if event.get("event") == "estimate":
            return event
        if event.get("event") == "frame":
            break
    return None


def note_estimate(job: runner.BakeJob) -> None:
    """A bake's estimate becomes its cache's, once: a later Estimate replaces it."""
    key = runner.Jobs.key(job.cache)
    est = estimate_of(job)
    if est is not None and session.noted.get(key) is not job:
        session.noted[key] = job
        session.estimates[key] = est


def wait(job: runner.BakeJob, header: str | None = None) -> None:
    """The blocking path: poll until the bake ends, printing a line for every frame (a headless
    run shows its progress on the console; frames that end between two polls get one each).
    With a header, the bake's estimate (its particle counts and memory) comes first, then the
    header. Ctrl-C interrupts the bake, which writes a checkpoint, and this waits for that: the
    cache stays resumable and no traceback ends the script."""
    stop: dict = {}
    with _sigint_to(stop):
        shown = 0
        while True:
            running = job.poll()
            if stop.pop("sigint", False):
                # A terminal's Ctrl-C reached the bake already; `kill -INT` of Blender did not.
                job.cancel()
            if header is not None and (estimate_of(job) or job.frame_lines or not running):
                note_estimate(job)
                est = estimate_of(job)
                if est is not None:
                    print(est.get("message", ""), flush=True)
                print(header, flush=True)
                header = None
            if header is None:
                for line in job.frame_lines[shown:]:
                    print(line, flush=True)
                shown = len(job.frame_lines)
            if not running:
                return
            time.sleep(WAIT_INTERVAL)


@contextlib.contextmanager
def _sigint_to(stop: dict):
    """While waiting, Ctrl-C sets stop["sigint"] instead of raising KeyboardInterrupt in the
    middle of reading the bake's pipe. Only Python's own handler is replaced (the bpy module);
    `blender -b` keeps its handler, which only flags a break, and the bake gets the terminal's
    SIGINT itself."""
    previous = signal.getsignal(signal.SIGINT)
    ours = (
        previous is signal.default_int_handler
        and threading.current_thread() is threading.main_thread()
    )
    if ours:
        signal.signal(signal.SIGINT, lambda *_: stop.update(sigint=True))
    try:
        yield
    finally:
        if ours:
            signal.signal(signal.SIGINT, previous)


_OTHER_BLEND = bpy.props.BoolProperty(
    name="From another .blend",
    description="Go on although the cache was made by another .blend file",
    default=False,
    options={"SKIP_SAVE", "HIDDEN"},
)


def other_blend(cache: Path) -> str:
    """The .blend the manifest says made the cache when it is not this file, else ''."""
    made = _manifest(cache).get("blend_file")
    if not isinstance(made, str) or not made:
        return ""
    here = bpy.data.filepath
    if here and Path(made).expanduser().resolve() == Path(here).resolve():
        return ""
    return made


class _CacheOperator:
    confirm_other = False  # Free asks in the UI even when this .blend made the cache

    def cache(self, context) -> Path:
        return export.cache_folder(context.scene)

    def check_owner(self, cache: Path) -> None:
        """RuntimeError when another .blend made the cache and nobody confirmed: in the UI the
        operator asked (invoke), a script passes other_blend=True."""
        made = other_blend(cache)
        if made and not self.other_blend:
            how = "pass other_blend=True to go on" if bpy.app.background else "confirm to go on"
            raise RuntimeError(
                f"{cache} was made by {made}, not by this file "
                f"({bpy.data.filepath or 'unsaved'}); {how}"
            )

    def invoke(self, context, event):
        try:
            made = other_blend(self.cache(context))
        except export.ExportError:
            made = ""
        if made and not bpy.app.background:
            self.other_blend = True  # confirming the dialog below is the artist's yes
            return context.window_manager.invoke_confirm(
                self,
                event,
                title=f"Cache of {Path(made).name}",
                message=f"Another .blend made this cache ({made}). {self.bl_label} it anyway?",
            )
        if self.confirm_other and not bpy.app.background:
            return context.window_manager.invoke_confirm(self, event)
        return self.execute(context)


class _BakeOperator(_CacheOperator):
    """Bake, Bake from Current Frame and Resume: the same subprocess, fresh, with --from-frame or
    with --resume (a registered operator class must not be subclassed, so all derive from this
    one)."""

    resume = False
    needs_flag = ""  # a `capilla bake` option this operator cannot do without
    from_frame = None  # set by prepare: the frame a re-bake starts from (no annotation: bpy
    # reads a class's annotations as its properties)

    def _argv(self, exe: str, scene_file: Path, cache: Path) -> list[str]:
        argv = [exe, "bake", str(scene_file), "--cache", str(cache), "--progress", "json"]
        if self.resume:
            argv.append("--resume")
            return argv
        if self.from_frame is not None:
            argv += ["--from-frame", str(self.from_frame)]
        if bpy.data.filepath and session.accepts(exe, "--blend-file"):
            argv += ["--blend-file", bpy.data.filepath]  # the cache remembers its .blend
        return argv

    def header(self, cache: Path) -> str:
        return f"capilla: baking into {cache}"

    def execute(self, context):
        scene = context.scene
        try:
            cache = self.cache(context)
            current = current_job(cache)
            if current is not None and current.running:
                raise RuntimeError(f"{cache} is being baked; cancel it first")
            exe = session.executable(context)
            if self.needs_flag and not session.accepts(exe, self.needs_flag):
                raise RuntimeError(f"this capilla has no `bake {self.needs_flag}`: update it")
            scene_file = self.prepare(context, scene, cache)
            try:
                job = session.jobs.start(self._argv(exe, scene_file, cache), cache)
            except BaseException:
                _drop_staging(cache)
                raise
        except (export.ExportError, runner.CapillaNotFound, RuntimeError, OSError) as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        # Headless, nothing keeps Blender alive for a bake in the background: wait for it unless
        # the caller says otherwise.
        blocking = self.blocking if self.properties.is_property_set("blocking") else None
        if blocking is None:
            blocking = bpy.app.background
        if blocking:
            wait(job, header=self.header(cache))
            _ended(job)
            return _report_end(self, job)
        _ensure_timer()
        self.report({"INFO"}, self.header(cache))
        return {"FINISHED"}


def _drop_staging(cache: Path) -> None:
    staged = session.staging.pop(runner.Jobs.key(cache), None)
    if staged is not None:
        shutil.rmtree(staged, ignore_errors=True)


def staged_scene(scene) -> tuple[Path, Path, export.Exported]:
    """(folder, scene file, export) of the scene as it is now, written into a new temporary
    folder: never into a cache that holds a bake (export.write refuses one)."""
    exported = export.build(scene, session.table)
    folder = Path(tempfile.mkdtemp(prefix="capilla-scene-"))
    try:
        return folder, export.write(folder, exported), exported
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def estimate(scene, exe: str) -> dict:
    """capilla's estimate for the scene as it is now (`bake --estimate`, which writes nothing):
    the `estimate` event's fields (fluid_particles, emitted_particles, boundary_particles,
    bytes, message)."""
    folder, scene_file, exported = staged_scene(scene)
    try:
        argv = ("bake", str(scene_file), "--estimate", "--progress", "json")
        result = runner.run(exe, *argv, timeout=300)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if result.returncode != 0:
        raise RuntimeError(export.name_objects(result.message, exported.names))
    for line in result.stdout.splitlines():
        try:
            event = json.loads(line)
        except ValueError:
            continue
        if isinstance(event, dict) and event.get("event") == "estimate":
            return event
    raise RuntimeError("capilla printed no estimate")


_BLOCKING = bpy.props.BoolProperty(
    name="Blocking",
    description="Wait for the bake to end; the default in background mode (blender -b, the bpy "
    "module), where nothing would keep it running",
    default=False,
    options={"SKIP_SAVE"},
)


class CAPILLA_OT_bake(bpy.types.Operator, _BakeOperator):
    """Write the scene and meshes into the cache folder and bake it with capilla"""

    bl_idname = "capilla.bake"
    bl_label = "Bake"
    blocking: _BLOCKING
    other_blend: _OTHER_BLEND

    def invoke(self, context, _event):
        if not bpy.data.filepath and not context.scene.capilla.cache_dir.strip():
            self.report({"WARNING"}, "Save the .blend file first: the cache goes next to it")
            bpy.ops.wm.save_as_mainfile("INVOKE_DEFAULT")
            return {"CANCELLED"}
        return self.execute(context)

    def prepare(self, context, scene, cache: Path) -> Path:
        if (cache / layout.name("manifest")).exists():
            raise RuntimeError(
                f"{cache} already holds a bake: Resume it, or Free it to bake again, or Bake from "
                "Current Frame"
            )
        exported = export.build(scene, session.table)
        for warning in exported.warnings:
            self.report({"WARNING"}, f"capilla: {warning}")
        scene_file = export.write(cache, exported)
        session.names[str(cache)] = exported.names
        if not scene.capilla.cache_dir.strip():
            scene.capilla.cache_dir = export.default_cache_dir()
        return scene_file


class CAPILLA_OT_resume(bpy.types.Operator, _BakeOperator):
    """Continue an interrupted bake from its last checkpoint"""

    bl_idname = "capilla.resume"
    bl_label = "Resume"
    blocking: _BLOCKING
    other_blend: _OTHER_BLEND
    resume = True

    def prepare(self, context, scene, cache: Path) -> Path:
        scene_file = cache / layout.name("scene")
        if not (cache / layout.name("manifest")).exists() or not scene_file.exists():
            raise RuntimeError(f"{cache} holds no bake to resume: Bake first")
        self.check_owner(cache)
        session.names[str(cache)] = export.item_names(scene, session.table)
        return scene_file


class CAPILLA_OT_bake_from_frame(bpy.types.Operator, _BakeOperator):
    """Bake again from the scene's current frame with the scene as it is now (settings, objects,
    meshes); the frames before it stay as they are. It starts from the checkpoint kept nearest
    before the frame (Scene settings: checkpoint every)"""

    bl_idname = "capilla.bake_from_frame"
    bl_label = "Bake from Current Frame"
    blocking: _BLOCKING
    other_blend: _OTHER_BLEND
    needs_flag = "--from-frame"

    def prepare(self, context, scene, cache: Path) -> Path:
        if not (cache / layout.name("manifest")).exists():
            raise RuntimeError(f"{cache} holds no bake yet: Bake first")
        self.check_owner(cache)
        folder, scene_file, exported = staged_scene(scene)
        for warning in exported.warnings:
            self.report({"WARNING"}, f"capilla: {warning}")
        # The bake copies the meshes into the cache's input/ and its scene into scene.toml at
        # its start; the folder goes when the bake ends (_ended).
        session.staging[runner.Jobs.key(cache)] = folder
        session.names[str(cache)] = exported.names
        self.from_frame = scene.frame_current
        return scene_file

    def header(self, cache: Path) -> str:
        return f"capilla: baking {cache} again from frame {self.from_frame}"


class CAPILLA_OT_estimate(bpy.types.Operator, _CacheOperator):
    """Count the fluid and boundary particles a bake of the scene as it is now makes and
    estimate the memory it needs (capilla's own estimate); nothing is baked"""

    bl_idname = "capilla.estimate"
    bl_label = "Estimate"

    def invoke(self, context, _event):
        return self.execute(context)

    def execute(self, context):
        try:
            cache = self.cache(context)
            exe = session.executable(context)
            if not session.accepts(exe, "--estimate"):
                raise RuntimeError("this capilla has no `bake --estimate`: update it")
            fields = estimate(context.scene, exe)
        except (export.ExportError, runner.CapillaNotFound, RuntimeError, OSError) as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        session.estimates[runner.Jobs.key(cache)] = fields
        self.report({"INFO"}, str(fields.get("message", "")))
        return {"FINISHED"}


class CAPILLA_OT_cancel(bpy.types.Operator, _CacheOperator):
    """Interrupt the running bake; it writes a checkpoint, so Resume continues it"""

    bl_idname = "capilla.cancel"
    bl_label = "Cancel"

    def invoke(self, context, _event):
        return self.execute(context)

    def execute(self, context):
        try:
            job = current_job(self.cache(context))
        except export.ExportError as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        if job is None or not job.running:
            self.report({"WARNING"}, "capilla: no bake is running")
            return {"CANCELLED"}
        job.cancel()
        if bpy.app.background:  # no timer will see it end: wait for the checkpoint here
            wait(job)
            _ended(job)
            self.report({"INFO"}, f"capilla: {job.message}")
            return {"FINISHED"}
        self.report({"INFO"}, "capilla: interrupting the bake (it writes a checkpoint)")
        return {"FINISHED"}


class CAPILLA_OT_free(bpy.types.Operator, _CacheOperator):
    """Delete the cache folder (every baked frame, mesh and checkpoint); the loaded objects stay,
    with their materials and modifiers, and show the next bake"""

    bl_idname = "capilla.free"
    bl_label = "Free"
    other_blend: _OTHER_BLEND
    confirm_other = True

    def execute(self, context):
        try:
            cache = self.cache(context)
            job = current_job(cache)
            if job is not None and job.running:
                raise RuntimeError("the cache is being baked; cancel the bake first")
            if not cache.exists():
                raise RuntimeError(f"{cache} does not exist: nothing to free")
            self.check_owner(cache)
            result = runner.run(session.executable(context), "free", str(cache), "--all")
            if result.returncode != 0:
                raise RuntimeError(result.message)
        except (export.ExportError, runner.CapillaNotFound, RuntimeError, OSError) as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        load.show_roles(context.scene)
        self.report({"INFO"}, f"capilla: freed {cache}")
        return {"FINISHED"}


class CAPILLA_OT_load(bpy.types.Operator, _CacheOperator):
    """Bring the baked surface (VDB volume), mesh and particles into the scene, ready to render,
    meshing and exporting first what is missing or stale; loading again updates them in place"""

    bl_idname = "capilla.load"
    bl_label = "Load"
    other_blend: _OTHER_BLEND

    def execute(self, context):
        try:
            cache = self.cache(context)
            self.check_owner(cache)
            objects = load.load(context.scene, session.executable(context), cache)
        except (
            export.ExportError,
            runner.CapillaNotFound,
            load.LoadError,
            RuntimeError,
            OSError,
        ) as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"capilla: loaded {len(objects)} objects from {cache}")
        return {"FINISHED"}


class CAPILLA_OT_export_scene(bpy.types.Operator, _CacheOperator):
    """Write the cache folder's scene.toml and input meshes without baking (for a farm job that
    runs `capilla bake CACHE/scene.toml`)"""

    bl_idname = "capilla.export_scene"
    bl_label = "Export Only"

    def invoke(self, context, _event):
        return self.execute(context)

    def execute(self, context):
        scene = context.scene
        try:
            cache = self.cache(context)
            exported = export.build(scene, session.table)
            scene_file = export.write(cache, exported)
        except (export.ExportError, RuntimeError, OSError) as e:
            self.report({"ERROR"}, f"capilla: {e}")
            return {"CANCELLED"}
        for warning in exported.warnings:
            self.report({"WARNING"}, f"capilla: {warning}")
        if not scene.capilla.cache_dir.strip():
            scene.capilla.cache_dir = export.default_cache_dir()
        self.report(
            {"INFO"}, f"capilla: wrote {scene_file}; bake it with `capilla bake {scene_file}`"
        )
        return {"FINISHED"}


CLASSES = (
    CAPILLA_OT_bake,
    CAPILLA_OT_bake_from_frame,
    CAPILLA_OT_resume,
    CAPILLA_OT_cancel,
    CAPILLA_OT_estimate,
    CAPILLA_OT_free,
    CAPILLA_OT_load,
    CAPILLA_OT_export_scene,
)


def start(table: dict, package: str) -> None:
    global session
    session = Session(table, package)
    bpy.app.handlers.load_pre.append(on_load_pre)
    atexit.register(stop_all)


def stop() -> None:
    global session
    stop_all()
    atexit.unregister(stop_all)
    if bpy.app.timers.is_registered(poll_jobs):
        bpy.app.timers.unregister(poll_jobs)
    if on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(on_load_pre)
    session = None
