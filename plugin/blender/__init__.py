"""capilla for Blender: mark objects as Domain, Fluid, Obstacle or Emitter, bake them with the
`capilla` command in a subprocess (Blender never imports the solver), watch, cancel, resume, free
and load the results. Every scene setting is generated from the scene model's JSON schema, which
the build (`make blender-extension`) wrote into scene_schema.json from `capilla scene-schema`."""

from __future__ import annotations

import bpy

from . import ops, props, schema, ui

_registered: list[type] = []


def register() -> None:
    table = schema.load()
    scene_settings = props.scene_settings_class(table)
    object_settings = props.object_settings_class(table)
    classes = [
        props.preferences_class(__package__),
        scene_settings,
        object_settings,
        *ops.CLASSES,
        *ui.panel_classes(),
    ]
    try:
        for cls in classes:
            bpy.utils.register_class(cls)
            _registered.append(cls)
    except (RuntimeError, ValueError, TypeError):
        _unregister_classes()  # leave nothing half-registered behind, then say why
        raise
    bpy.types.Scene.capilla = bpy.props.PointerProperty(type=scene_settings)
    bpy.types.Object.capilla = bpy.props.PointerProperty(type=object_settings)
    ops.start(table, __package__)


def unregister() -> None:
    ops.stop()
    del bpy.types.Object.capilla
    del bpy.types.Scene.capilla
    _unregister_classes()


def _unregister_classes() -> None:
    while _registered:
        bpy.utils.unregister_class(_registered.pop())
