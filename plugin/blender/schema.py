"""The scene model's parameter table, read from the JSON schema that `capilla scene-schema` wrote
into the extension at build time (scene_schema.json). Plain Python, no bpy: the properties, the
panel and the scene writer are all generated from the `Param` list below, so no default, limit,
unit or tooltip is restated in the extension.

Which keys are the artist's: every scalar (or fixed-size vector) key outside the object lists,
except the ones Blender's own scene provides (`FROM_BLENDER`). Keys of the object lists
(`fluid.source`, `boundary`, `fluid.emitter`) become object settings, except the geometry that
the object itself provides (`FROM_OBJECT`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA_FILE = Path(__file__).with_name("scene_schema.json")

# Scene keys taken from Blender: the blend's name, fps / fps_base, the frame range, the scene's
# gravity, the Domain object's bounds, and the cache folder (Scene.capilla.cache_dir).
FROM_BLENDER = (
    "scene.name",
    "scene.fps",
    "scene.frames",
    "scene.gravity",
    "scene.domain.min",
    "scene.domain.max",
    "output.cache",
)

# Object roles and the scene list each one fills, with the shape its objects are written as.
ROLE_LISTS = {
    "FLUID": ("fluid.source", "mesh"),
    "OBSTACLE": ("boundary", "mesh"),
    "EMITTER": ("fluid.emitter", "disk"),
}
# Keys of a list item that the object's geometry provides, not a property.
FROM_OBJECT = {
    "shape",
    "path",
    "name",
    "min",
    "max",
    "center",
    "normal",
    "radius",
    "keyframe",
    "deform",  # a deforming obstacle's vertex animation, sampled from the evaluated mesh
}

# An optional number (default null, "use the model's own choice") is a float property where
# 0 means "not set"; the scene writer leaves such a key out.
UNSET = 0.0


class SchemaError(ValueError):
    """The bundled schema is missing or has a shape this extension does not know."""


@dataclass(frozen=True)
class Param:
    key: str  # scene key path, e.g. "fluid.surface_tension.cohesion"
    prop: str  # property name: the key path with dots as underscores (or the item key)
    kind: str  # "float" | "int" | "bool" | "enum" | "string" | "float_vector" | "int_vector"
    default: Any
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_min: bool = False
    exclusive_max: bool = False
    items: tuple[str, ...] = ()  # enum values
    size: int = 0  # vector length
    nullable: bool = False  # default null, or required without a default: UNSET is "not set"
    required: bool = False  # the scene model has no default: the artist must set it
    excludes: tuple[str, ...] = ()  # sibling keys the scene model refuses beside this one

    @property
    def label(self) -> str:
        return self.key.rsplit(".", 1)[-1].replace("_", " ").capitalize()

    @property
    def tooltip(self) -> str:
        text = self.description
        if self.unit:
            text += f" [{self.unit}]"
        if self.required:
            text += " (required)"
        elif self.nullable:
            text += " (0: not set)"
        return f"{text}. Scene key {self.key}"


def load(path: Path = SCHEMA_FILE) -> dict:
    return read_built_json(path, "the scene schema", "`capilla scene-schema`")


def read_built_json(path: Path, what: str, source: str) -> dict:
    """A JSON file `make blender-extension` wrote into the extension from capilla (`source`):
    Blender never imports capilla, so this is how the extension learns the scene model and the
    cache layout. SchemaError when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SchemaError(
            f"{path}: {what} is missing; build the extension with `make blender-extension`, "
            f"which writes it from {source}"
        ) from None
    except (OSError, ValueError) as e:
        raise SchemaError(f"{path}: unreadable {what.removeprefix('the ')}: {e}") from None


def _resolve(node: dict, defs: dict) -> dict:
    while "$ref" in node:
        name = node["$ref"].rsplit("/", 1)[-1]
        node = {**defs[name], **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _is_number(node: dict) -> bool:
    if node.get("type") == "number":
        return True
    kinds = [b.get("type") for b in node.get("anyOf", ())]
    return bool(kinds) and set(kinds) <= {"number", "integer"}


def _limits(node: dict) -> dict:
    """pydantic writes limits as JSON-schema keywords or, for unions, as its own (ge, gt, ...)."""
    out: dict[str, Any] = {}
    for key, name, exclusive in (
        ("minimum", "minimum", False),
        ("ge", "minimum", False),
        ("exclusiveMinimum", "minimum", True),
        ("gt", "minimum", True),
        ("maximum", "maximum", False),
        ("le", "maximum", False),
        ("exclusiveMaximum", "maximum", True),
        ("lt", "maximum", True),
    ):
        if key in node:
            out[name] = float(node[key])
            out["exclusive_min" if name == "minimum" else "exclusive_max"] = exclusive
    return out


def _leaf(key: str, prop: str, node: dict, required: bool = False) -> Param | None:
    """One scalar or fixed-size vector key as a Param; None for anything else (lists, tables)."""
    if required and _is_number(node) and "default" not in node:
        # A required number (an emitter's speed) has no default to show: UNSET until set.
        return Param(
            kind="float",
            default=UNSET,
            nullable=True,
            required=True,
            key=key,
            prop=prop,
            description=node.get("description", ""),
            unit=node.get("unit", ""),
            **_limits(node),
        )
    base = dict(
        key=key,
        prop=prop,
        description=node.get("description", ""),
        unit=node.get("unit", ""),
        excludes=tuple(node.get("excludes", ())),
    )
    default = node.get("default")
    branches = node.get("anyOf", ())
    non_null = [b for b in branches if b.get("type") != "null"]
    if branches and len(non_null) == 1 and len(non_null) < len(branches):
        inner = non_null[0]
        if _is_number(inner):  # optional number
            return Param(
                kind="float", default=UNSET, nullable=True, **base, **_limits({**inner, **node})
            )
        return None
    if _is_number(node):
        return Param(kind="float", default=float(default or 0.0), **base, **_limits(node))
    kind = node.get("type")
    if kind == "integer":
        return Param(kind="int", default=int(default or 0), **base, **_limits(node))
    if kind == "boolean":
        return Param(kind="bool", default=bool(default), **base)
    if kind == "string" and "enum" in node:
        return Param(kind="enum", default=default, items=tuple(node["enum"]), **base)
    if kind == "string":
        return Param(kind="string", default=default or "", **base)
    if kind == "array" and "prefixItems" in node:
        items = node["prefixItems"]
        if all(_is_number(i) for i in items):
            vec = tuple(float(x) for x in default) if default else (0.0,) * len(items)
            return Param(kind="float_vector", default=vec, size=len(items), **base)
        if all(i.get("type") == "integer" for i in items):
            vec = tuple(int(x) for x in default) if default else (0,) * len(items)
            return Param(kind="int_vector", default=vec, size=len(items), **base)
    return None


def _walk(node: dict, defs: dict, path: list[str], out: dict[str, dict]) -> None:
    """Collect every key path below `node` (not into lists) with its resolved schema node."""
    node = _resolve(node, defs)
    props = node.get("properties")
    if props is not None and node.get("type", "object") == "object":
        for name, sub in props.items():
            _walk(sub, defs, [*path, name], out)
    else:
        out[".".join(path)] = node


def leaves(schema: dict) -> dict[str, dict]:
    out: dict[str, dict] = {}
    _walk(schema, schema.get("$defs", {}), [], out)
    return out


def scene_params(schema: dict) -> list[Param]:
    """The artist's scene keys, in the schema's order (Scene.capilla properties)."""
    params = []
    for key, node in leaves(schema).items():
        if key in FROM_BLENDER:
            continue
        param = _leaf(key, key.replace(".", "_"), node)
        if param is not None:
            params.append(param)
    return params


def list_item(schema: dict, list_key: str, shape: str) -> dict | None:
    """The item schema of a scene list (e.g. `boundary`) for one shape; None when the scene model
    has no such list or shape (an older capilla)."""
    node = leaves(schema).get(list_key)
    if node is None or node.get("type") != "array":
        return None
    defs = schema.get("$defs", {})
    items = _resolve(node["items"], defs)
    for branch in items.get("oneOf", items.get("anyOf", [items])):
        branch = _resolve(branch, defs)
        tag = branch.get("properties", {}).get("shape", {})
        if tag.get("const") == shape or tag.get("enum") == [shape]:
            return branch
    return None


def role_params(schema: dict) -> dict[str, list[Param]]:
    """Per role, the item keys the artist sets on the object (Object.capilla properties)."""
    defs = schema.get("$defs", {})
    out: dict[str, list[Param]] = {}
    for role, (list_key, shape) in ROLE_LISTS.items():
        item = list_item(schema, list_key, shape)
        params = []
        required = set((item or {}).get("required", ()))
        for name, sub in (item or {}).get("properties", {}).items():
            if name in FROM_OBJECT:
                continue
            param = _leaf(f"{list_key}[].{name}", name, _resolve(sub, defs), name in required)
            if param is not None:
                params.append(param)
        out[role] = params
    return out


def supports(schema: dict, list_key: str, shape: str, field: str | None = None) -> bool:
    """Does the scene model have this list (and this field in its items)?"""
    item = list_item(schema, list_key, shape)
    if item is None:
        return False
    return field is None or field in item.get("properties", {})
