"""Blender properties generated from the scene model's parameter table (schema.py):
`Scene.capilla` (cache_dir, surface_kernel and one property per artist-settable scene key),
`Object.capilla`
(role and the role's item keys) and the preference `capilla_executable`."""

from __future__ import annotations

import math

import bpy

from . import schema

ROLES = (
    ("NONE", "None", "Not part of the capilla scene"),
    ("DOMAIN", "Domain", "Its bounding box is the simulation domain; fluid leaving it is removed"),
    ("FLUID", "Fluid", "A closed mesh filled with fluid at the first frame"),
    ("OBSTACLE", "Obstacle", "A solid (or, with Inside, a container) that the fluid meets"),
    (
        "EMITTER",
        "Emitter",
        "A round nozzle: flow along the object's local Z axis, radius from its size",
    ),
)

# `capilla mesh --kernel`: how Load meshes the particles. Not a scene key (the bake never reads
# it): the cache's meshing record names it, and Load re-meshes when it changes.
KERNELS = (
    (
        "ISOTROPIC",
        "Isotropic",
        "Zhu & Bridson 2005: round kernels, capilla's default",
    ),
    (
        "ANISOTROPIC",
        "Anisotropic (Yu & Turk 2013)",
        "Kernels stretched along the surface: flatter sheets and thinner splashes, about 1.5x "
        "the meshing time",
    ),
)


def _precision(p: schema.Param) -> int:
    """Enough decimals to show the default (1e-7 s needs 6; Blender shows at most 6)."""
    value = abs(p.default) or 1.0
    return max(3, min(6, 2 - math.floor(math.log10(value))))


def bpy_property(p: schema.Param):
    """The bpy property for one parameter, with the schema's default, limits and doc."""
    common = {"name": p.label, "description": p.tooltip}
    limits = {}
    if p.minimum is not None:
        limits["min"] = p.minimum
    if p.maximum is not None:
        limits["max"] = p.maximum
    if p.kind == "float":
        if p.nullable:
            limits["min"] = schema.UNSET
        return bpy.props.FloatProperty(
            default=p.default, precision=_precision(p), **common, **limits
        )
    if p.kind == "int":
        limits = {k: int(v) for k, v in limits.items()}
        return bpy.props.IntProperty(default=p.default, **common, **limits)
    if p.kind == "bool":
        return bpy.props.BoolProperty(default=p.default, **common)
    if p.kind == "enum":
        items = [(v, v.replace("_", " ").capitalize(), p.tooltip) for v in p.items]
        return bpy.props.EnumProperty(items=items, default=p.default, **common)
    if p.kind == "string":
        return bpy.props.StringProperty(default=p.default, **common)
    if p.kind == "float_vector":
        return bpy.props.FloatVectorProperty(default=p.default, size=p.size, **common)
    if p.kind == "int_vector":
        return bpy.props.IntVectorProperty(default=p.default, size=p.size, **common)
    raise schema.SchemaError(f"{p.key}: no Blender property for kind {p.kind!r}")


def scene_settings_class(table: dict) -> type:
    annotations = {
        "cache_dir": bpy.props.StringProperty(
            name="Cache",
            description="Cache folder; empty: //capilla_<blend name>/ next to the .blend",
            subtype="DIR_PATH",
            default="",
            # Blender 4.5+ warns about "//" paths unless the property says it takes them.
            options={"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (4, 5, 0) else set(),
        ),
        "surface_kernel": bpy.props.EnumProperty(
            name="Surface kernel",
            description="How Load meshes the particles into the surface; a change re-meshes "
            "the loaded frames",
            items=KERNELS,
            default="ISOTROPIC",
        ),
    }
    for p in schema.scene_params(table):
        annotations[p.prop] = bpy_property(p)
    return type("CAPILLA_PG_scene", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


def object_settings_class(table: dict) -> type:
    annotations = {
        "role": bpy.props.EnumProperty(
            name="Role", description="What this object is in the capilla scene", items=ROLES
        )
    }
    kinds: dict[str, str] = {}
    for params in schema.role_params(table).values():
        for p in params:
            if p.prop in kinds:  # the same item key in two lists (e.g. velocity) shares one
                if kinds[p.prop] != p.kind:
                    raise schema.SchemaError(f"{p.prop}: two roles give it different types")
                continue
            kinds[p.prop] = p.kind
            annotations[p.prop] = bpy_property(p)
    return type("CAPILLA_PG_object", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


def preferences_class(package: str) -> type:
    def draw(self, _context):
        self.layout.prop(self, "capilla_executable")

    return type(
        "CAPILLA_AP_preferences",
        (bpy.types.AddonPreferences,),
        {
            "bl_idname": package,
            "draw": draw,
            "__annotations__": {
                "capilla_executable": bpy.props.StringProperty(
                    name="Capilla executable",
                    description="The `capilla` command (a name on PATH or a full path) for farms "
                    "and custom installs; empty: bake on Blender's own Python with the packages "
                    "this extension carries",
                    subtype="FILE_PATH",
                    default="",
                )
            },
        },
    )
