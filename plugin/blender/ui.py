"""The capilla panel, in Physics properties and in the 3D view's sidebar (same controls)."""

from __future__ import annotations

import bpy

from . import export, ops, runner, schema


def _draw_object(layout, obj) -> None:
    settings = obj.capilla
    layout.prop(settings, "role")
    role = settings.role
    if role == "NONE":
        return
    session = ops.session
    if role in schema.ROLE_LISTS:
        list_key, shape = schema.ROLE_LISTS[role]
        if not session.supports(list_key, shape):
            layout.label(text="This capilla has no emitters: ignored", icon="ERROR")
            return
    if obj.type != "MESH" and role != "EMITTER":
        layout.label(text="Only mesh objects take part", icon="ERROR")
    for p in session.role_params.get(role, ()):
        layout.prop(settings, p.prop)
    if role == "OBSTACLE" and export.is_animated(obj):
        if session.supports("boundary", "mesh", "keyframe"):
            layout.label(text="Animated: its motion is baked (one key a frame)", icon="INFO")
        else:
            col = layout.column(align=True)
            col.label(text="Animated obstacle: this capilla bakes static", icon="ERROR")
            col.label(text="obstacles only; it stays at the first frame's pose")


def _draw_bake(layout, context) -> None:
    scene = context.scene
    session = ops.session
    layout.prop(scene.capilla, "cache_dir")
    if not scene.capilla.cache_dir.strip():
        layout.label(text=f"Cache: {export.default_cache_dir()}")
    path, version, problem = session.check(context)
    if problem:
        icon = "INFO" if path else "ERROR"
        for i, line in enumerate(_wrap(problem, 48)):
            layout.label(text=line, icon=icon if i == 0 else "BLANK1")
    try:
        cache = export.cache_folder(scene)
    except export.ExportError:
        cache = None
    job = session.jobs.get(cache) if cache is not None else None
    made = ops.other_blend(cache) if cache is not None else ""
    if made:
        for i, line in enumerate(_wrap(f"This cache was made by {made}", 48)):
            layout.label(text=line, icon="ERROR" if i == 0 else "BLANK1")
    running = job is not None and job.running
    _draw_estimate(layout, session.estimates.get(runner.Jobs.key(cache)) if cache else None)
    row = layout.row(align=True)
    row.enabled = not running  # without a usable capilla, Bake looks again and says why not
    row.operator("capilla.bake", icon="PHYSICS")
    row.operator("capilla.resume", icon="PLAY")
    row = layout.row(align=True)
    row.enabled = not running
    row.operator(
        "capilla.bake_from_frame",
        text=f"Bake from Current Frame ({scene.frame_current})",
        icon="FRAME_NEXT",
    )
    row = layout.row(align=True)
    cancel = row.row(align=True)
    cancel.enabled = running
    cancel.operator("capilla.cancel", icon="CANCEL")
    free = row.row(align=True)
    free.enabled = not running
    free.operator("capilla.free", icon="TRASH")
    row = layout.row(align=True)
    row.operator("capilla.load", icon="IMPORT")
    row.operator("capilla.export_scene", icon="EXPORT")
    if job is not None:
        icon = {"RUNNING": "TIME", "DONE": "CHECKMARK", "CANCELLED": "PAUSE"}.get(
            job.state, "ERROR"
        )
        for i, line in enumerate(_wrap(job.status_text, 48)):
            layout.label(text=line, icon=icon if i == 0 else "BLANK1")
    if version:
        layout.label(text=version)


def estimate_lines(est: dict | None) -> list[str]:
    """The panel's lines for capilla's estimate (the Estimate button's, or the last bake's):
    fluid and boundary particles and the memory the bake needs."""
    if not est:
        return ["Estimate: particle counts and memory"]

    def count(key: str) -> str:
        n = est.get(key)
        return "too many to count" if n is None else f"{n:,}"

    fluid = f"Fluid: {count('fluid_particles')} particles"
    if est.get("emitted_particles"):
        fluid += f" ({count('emitted_particles')} emitted)"
    need = est.get("bytes")
    if need is None:
        memory = "Memory: more than any machine has"
    elif need < 2**30:
        memory = f"Memory: about {need / 2**20:,.0f} MiB"
    else:
        memory = f"Memory: about {need / 2**30:,.1f} GiB"
    return [fluid, f"Boundary: {count('boundary_particles')} particles", memory]


def _draw_estimate(layout, est: dict | None) -> None:
    col = layout.column(align=True)
    lines = estimate_lines(est)
    row = col.row(align=True)
    row.label(text=lines[0], icon="INFO")
    row.operator("capilla.estimate", text="", icon="FILE_REFRESH")
    for line in lines[1:]:
        col.label(text=line, icon="BLANK1")


def _wrap(text: str, width: int) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*lines, line] if line else lines


def _draw_settings(layout, context) -> None:
    settings = context.scene.capilla
    section = None
    box = layout
    for p in ops.session.scene_params:
        head = p.key.split(".", 1)[0]
        if head != section:
            section = head
            box = layout.box()
            box.label(text=head.replace("_", " ").capitalize())
        box.prop(settings, p.prop)


def panel_classes() -> list[type]:
    classes = []
    for space, region, extra in (
        ("PROPERTIES", "WINDOW", {"bl_context": "physics"}),
        ("VIEW_3D", "UI", {"bl_category": "capilla"}),
    ):
        tag = "PT_physics" if space == "PROPERTIES" else "PT_sidebar"

        def draw_main(self, context):
            layout = self.layout
            layout.use_property_split = True
            if context.object is not None:
                _draw_object(layout, context.object)
                layout.separator()
            _draw_bake(layout, context)

        def draw_settings(self, context):
            self.layout.use_property_split = True
            _draw_settings(self.layout, context)

        common = {"bl_space_type": space, "bl_region_type": region, **extra}
        main = type(
            f"CAPILLA_{tag}",
            (bpy.types.Panel,),
            {"bl_label": "capilla", "draw": draw_main, **common},
        )
        settings = type(
            f"CAPILLA_{tag}_settings",
            (bpy.types.Panel,),
            {
                "bl_label": "Scene settings",
                "bl_parent_id": main.__name__,
                "bl_options": {"DEFAULT_CLOSED"},
                "draw": draw_settings,
                **common,
            },
        )
        classes += [main, settings]
    return classes
