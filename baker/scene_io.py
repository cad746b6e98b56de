"""Reading, overriding and writing scenes: everything around the model in baker/scene.py.

Loading never raises anything but `SceneError`, whose message names the file, the key path
(`boundary[1].adhesion`) and the problem. `--set KEY=VALUE` overrides, the resolved TOML that a
cache keeps (and its hash), the JSON schema and docs/scene.md are generated here from the
model's declarations; nothing here restates a default.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import reprlib
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import BaseModel, ValidationError

from baker.errors import SceneError
from baker.limits import (
    MAX_FRAME,
    MESH_BYTES,
    MESH_FORMATS,
    NAME_BYTES,
    SCENE_BYTES,
    NotReadable,
    read_regular,
)
from baker.scene import Scene

# ---------------------------------------------------------------------------------------------
# Loading


def _key_path(loc: tuple) -> str:
    """('boundary', 1, 'mesh', 'adhesion') -> 'boundary[1].adhesion' (drops union tags)."""
    tags = {"box", "sphere", "mesh", "disk"}
    scalar_branches = {"float", "int", "bool", "str", "none"}
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in tags and i > 0 and isinstance(loc[i - 1], int):
            continue
        elif isinstance(part, str) and (part.startswith("function-") or part in scalar_branches):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _first_error(err: ValidationError) -> tuple[str, str]:
    errors = err.errors(include_url=False)
    e = errors[0]
    loc = first_loc = tuple(e["loc"])
    msg = e["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    elif e["type"] == "missing" and loc and isinstance(loc[-1], int):
        msg = "too few values (a point needs 3 numbers, a range 2)"
        loc = loc[:-1]
    elif e["type"] == "missing":
        msg = "required key is missing"
    elif e["type"] == "too_long":
        msg = "too many values (a point needs 3 numbers, a range 2)"
    elif e["type"] == "union_tag_invalid":
        msg = f"shape must be one of {e.get('ctx', {}).get('expected_tags', '')}"
    elif e["type"] == "union_tag_not_found":
        msg = "shape is missing"
    elif e["type"] in ("float_type", "int_type") or msg.startswith("Input should be a valid"):
        kind = "whole number" if e["type"] == "int_type" else "number"
        msg = f"must be a {kind} (got {e.get('input')!r})"
        msg = msg if e["type"] != "bool_type" else f"must be true or false (got {e.get('input')!r})"
    elif "input" in e and not isinstance(e["input"], dict | list):
        got = repr(e["input"])
        msg = f"{msg} (got {got if len(got) <= 80 else got[:60] + '...'})"
    more = len({_key_path(tuple(x["loc"])) for x in errors} - {_key_path(first_loc)})
    if more:
        msg += f" (and {more} more problem{'s' if more > 1 else ''})"
    return _key_path(loc), msg


# Both parsers recurse once a level of arrays or tables and hit Python's recursion limit (about
# a thousand) on deeper text; a scene is four levels deep.
TOO_DEEP = "arrays or tables nested too deeply (a scene is a few levels deep)"


def parse_document(text: str, suffix: str, file: str | Path) -> dict:
    """TOML or JSON text to a plain dict; syntax errors become SceneError."""
    if suffix == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise SceneError(file, None, f"JSON syntax error at line {e.lineno}: {e.msg}") from None
        except RecursionError:
            raise SceneError(file, None, TOO_DEEP) from None
    else:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(file, None, f"TOML syntax error: {e}") from None
        except RecursionError:
            raise SceneError(file, None, TOO_DEEP) from None
    if not isinstance(doc, dict):
        raise SceneError(file, None, "the scene must be a table of sections")
    return doc


def validate(doc: dict, file: str | Path = "<scene>") -> Scene:
    """A plain dict to a Scene; every mistake becomes SceneError with the key path."""
    try:
        scene = Scene.model_validate(doc)
    except ValidationError as err:
        key, msg = _first_error(err)
        raise SceneError(file, key, msg) from None
    except (TypeError, ValueError, RecursionError) as err:
        raise SceneError(file, None, f"malformed scene: {err}") from None
    _check_values(scene.model_dump(), file, "")
    return scene


_SURROGATE = re.compile("[\ud800-\udfff]")


def _check_values(value: Any, file: str | Path, path: str) -> None:
    """Numbers are finite; text is Unicode that UTF-8 and TOML can hold: a JSON escape or a
    command-line byte that is not UTF-8 gives a lone surrogate, which no file can store."""
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(file, path, f"must be a finite number (got {value})")
    if isinstance(value, str) and (bad := _SURROGATE.search(value)):
        raise SceneError(
            file,
            path,
            f"holds a lone surrogate ({ascii(bad[0])} at character {bad.start()}), not a "
            "character: write the text as UTF-8",
        )
    if isinstance(value, dict):
        for k, v in value.items():
            _check_values(v, file, f"{path}.{k}" if path else k)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            sub = f"{path}[{i}]" if not all(isinstance(x, float) for x in value) else path
            _check_values(v, file, sub)


def read_document(path: str | Path) -> dict:
    """A scene file (at most SCENE_BYTES, a regular file) as its plain dict."""
    path = Path(path)
    try:
        # Newlines as a text-mode read gives them, as before: the resolved scene (and the
        # cache's hash) of a CRLF scene stays.
        text = read_regular(path, SCENE_BYTES).decode("utf-8")
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    except FileNotFoundError:
        raise SceneError(path, None, "scene file not found") from None
    except NotReadable as e:
        raise SceneError(path, None, f"cannot read the scene file: {e}") from None
    except UnicodeDecodeError as e:
        raise SceneError(path, None, f"cannot read the scene file: not UTF-8 text ({e})") from None
    except OSError as e:
        raise SceneError(path, None, f"cannot read the scene file: {e.strerror}") from None
    return parse_document(text, path.suffix.lower(), path)


def load(path: str | Path, overrides: list[str] | None = None) -> tuple[Scene, dict]:
    """Read, override (`--set`) and validate a scene. Returns the scene and its raw document."""
    doc = read_document(path)
    for item in overrides or []:
        apply_override(doc, item, path)
    return validate(doc, path), doc


# ---------------------------------------------------------------------------------------------
# --set KEY=VALUE


def _parse_value(text: str, file: str | Path, key: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise SceneError(file, key, f"--set: {TOO_DEEP}") from None


_KEY_PIECE = re.compile(r"([A-Za-z_]\w*)((?:\[\d+\])*)")


def _split_key(key: str) -> list[str | int]:
    """`boundary[1].adhesion` -> ['boundary', 1, 'adhesion']; ValueError if malformed."""
    parts: list[str | int] = []
    for piece in key.split("."):
        m = _KEY_PIECE.fullmatch(piece.strip())
        if not m:
            raise ValueError(key)
        parts.append(m[1])
        parts += [int(i) for i in re.findall(r"\d+", m[2])]
    return parts


def _models_of(ann: Any) -> list[type[BaseModel]]:
    if get_origin(ann) is Annotated:
        ann = get_args(ann)[0]
    return [
        c for c in (get_args(ann) or (ann,)) if isinstance(c, type) and issubclass(c, BaseModel)
    ]


def _declared(model: type[BaseModel], parts: list[str | int]) -> bool:
    """Is this key path one the scene model declares?"""
    current: Any = model
    for part in parts:
        if isinstance(part, int):
            if get_origin(current) is not list:
                return False
            current = get_args(current)[0]
            continue
        fields = [c.model_fields[part] for c in _models_of(current) if part in c.model_fields]
        if not fields:
            return False
        current = fields[0].annotation
    return True


def _join(parts: list[str | int]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts).lstrip(".")


def apply_override(doc: dict, item: str, file: str | Path = "<scene>") -> None:
    """Apply one `KEY=VALUE` to the raw document; the value is read as TOML, else as a string.
    Tables the key passes through are made where the scene lacks them; a key that runs through
    a value that is not a table (`fluid = 3`, then `--set fluid.viscosity=1`) is a SceneError."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError(
            file, None, f"--set {item!r}: expected KEY=VALUE, e.g. fluid.viscosity=0.02"
        )
    try:
        parts = _split_key(key)
    except ValueError:
        raise SceneError(
            file, key, "--set: malformed key (e.g. fluid.viscosity, boundary[0].name)"
        ) from None
    if not _declared(Scene, parts):
        raise SceneError(file, key, "--set: no such scene key (see docs/scene.md)")
    node: Any = doc
    for i, part in enumerate(parts):
        here = _join(parts[:i])
        if isinstance(part, int):
            if not isinstance(node, list):
                raise SceneError(file, key, f"--set: {here} in the scene is not a list")
            if part >= len(node):
                raise SceneError(
                    file, key, f"--set: {here} has {len(node)} element(s), no [{part}]"
                )
        elif not isinstance(node, dict):
            what = "a list" if isinstance(node, list) else reprlib.repr(node)
            raise SceneError(
                file, key, f"--set: {here or 'the scene'} is {what} in the scene, not a table"
            )
        elif i < len(parts) - 1 and part not in node:
            node[part] = [] if isinstance(parts[i + 1], int) else {}
        if i == len(parts) - 1:
            node[part] = _parse_value(text.strip(), file, key)
        else:
            node = node[part]


# ---------------------------------------------------------------------------------------------
# Resolved form, hash and docs


def resolved_toml(scene: Scene) -> str:
    """The scene with every default filled in, as TOML (the cache's scene.toml)."""
    data = scene.model_dump(mode="json")
    return _to_toml(data)


# JSON's escapes, which are TOML's too, within the Basic Multilingual Plane (so the resolved
# scenes, and the hashes, of existing caches stay as they were); beyond it TOML's \UXXXXXXXX,
# where JSON writes a surrogate pair that TOML rejects.
_TOML_ESCAPE = re.compile(r'[\x00-\x1f"\\\x7f-\U0010ffff]')


def _toml_escape(m: re.Match) -> str:
    code = ord(m[0])
    return f"\\U{code:08x}" if code > 0xFFFF else json.dumps(m[0])[1:-1]


def toml_string(text: str) -> str:
    """`text` as a TOML basic string (lone surrogates are refused before: _check_values)."""
    return '"' + _TOML_ESCAPE.sub(_toml_escape, text) + '"'


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return (
            "{ "
            + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None)
            + " }"
        )
    raise TypeError(v)


def _to_toml(data: dict, prefix: str = "") -> str:
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            body = _to_toml(v, name)
            out += f"\n[{name}]\n{body}"
        else:
            for item in v:
                out += f"\n[[{name}]]\n{_to_toml(item, name)}"
    return out


def scene_sha256(scene: Scene) -> str:
    return hashlib.sha256(resolved_toml(scene).encode()).hexdigest()


def docs_markdown() -> str:
    """docs/scene.md: every key with type, default, unit and doc, from the model's declarations."""
    out = [
        "# Scene keys",
        "",
        "Generated by `capilla scene-docs` from `baker/scene.py`; do not edit by hand.",
        "Lengths are metres, times seconds, SI throughout, Z up. "
        "Paths are relative to the scene file. A scene file is read only if it is a regular file "
        f"of at most {SCENE_BYTES // 2**20} MiB, a mesh file (by its extension: "
        f"{', '.join('.' + f for f in MESH_FORMATS)}) likewise of at most "
        f"{MESH_BYTES // 2**30} GiB; a name in a path has at most {NAME_BYTES} bytes, and frame "
        f"numbers go up to {MAX_FRAME}. Equation numbers (Liu et al. eq. N) are those of",
        "Liu, Ye, Ban, Wang, *Surface Tension Fluid Simulation with Adapting Time Steps*, the",
        "paper the method follows (docs/method.md). `capilla scene-schema` prints the same model",
        "as JSON schema.",
        "",
        "| key | type | default | unit | meaning |",
        "|---|---|---|---|---|",
    ]

    def type_name(ann: Any) -> str:
        if get_origin(ann) is Annotated:
            ann = get_args(ann)[0]
        origin = get_origin(ann)
        if origin is list:
            return "list of tables"
        if origin is tuple:
            return "[" + ", ".join(type_name(a) for a in get_args(ann)) + "]"
        if origin is Literal:
            return " \\| ".join(f'"{a}"' for a in get_args(ann))
        args = [a for a in get_args(ann) if a is not type(None)]
        if args and origin is not None:
            return type_name(args[0])
        return getattr(ann, "__name__", str(ann))

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, field in model.model_fields.items():
            key = f"{prefix}{name}"
            ann = field.annotation
            inner = get_args(ann)[0] if get_origin(ann) is list else None
            sub_models = _models_of(inner if inner is not None else ann)
            unit = (field.json_schema_extra or {}).get("unit", "")
            if sub_models and inner is None and len(sub_models) == 1:
                walk(sub_models[0], key + ".")
                continue
            default = "required" if field.is_required() else json.dumps(field.default)
            if sub_models:
                out.append(f"| `{key}` | {type_name(ann)} | {default} | | {field.description} |")
                for sm in sub_models:
                    shape = get_args(sm.model_fields["shape"].annotation)[0]
                    out.append(f'| `{key}[]` shape = "{shape}" | | | | |')
                    for n2, f2 in sm.model_fields.items():
                        if n2 == "shape":
                            continue
                        d2 = "required" if f2.is_required() else json.dumps(f2.default)
                        u2 = (f2.json_schema_extra or {}).get("unit", "")
                        out.append(
                            f"| `{key}[].{n2}` | {type_name(f2.annotation)} | {d2} | {u2} | "
                            f"{f2.description} |"
                        )
                        # A list of tables inside (boundary[].keyframe[]): its keys too.
                        listed = get_origin(f2.annotation) is list
                        for m3 in _models_of(get_args(f2.annotation)[0]) if listed else []:
                            for n3, f3 in m3.model_fields.items():
                                d3 = "required" if f3.is_required() else json.dumps(f3.default)
                                u3 = (f3.json_schema_extra or {}).get("unit", "")
                                out.append(
                                    f"| `{key}[].{n2}[].{n3}` | {type_name(f3.annotation)} | "
                                    f"{d3} | {u3} | {f3.description} |"
                                )
                continue
            out.append(f"| `{key}` | {type_name(ann)} | {default} | {unit} | {field.description} |")

    walk(Scene, "")
    out += ["", *_notes_markdown()]
    return "\n".join(out)


def _notes_markdown() -> list[str]:
    """docs/scene.md's Notes: the longer story of the keys whose doc line is not all of it."""
    out = ["## Notes", ""]

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, field in model.model_fields.items():
            key = f"{prefix}{name}"
            note = (field.json_schema_extra or {}).get("note")
            line = f"- `{key}`: {note}"
            if note and line not in out:  # the shapes of one list share their base's keys
                out.extend([line, ""])
            ann = field.annotation
            inner = get_args(ann)[0] if get_origin(ann) is list else ann
            for sub in _models_of(inner):
                walk(sub, f"{key}[]." if inner is not ann else f"{key}.")

    walk(Scene, "")
    return out


# ---------------------------------------------------------------------------------------------
# JSON schema (`capilla scene-schema`, read by the Blender extension)

# pydantic keeps a union field's limits under its own names (the Float union is not a plain
# number to it); JSON Schema's names are what other tools read.
_LIMIT_NAMES = {
    "ge": "minimum",
    "gt": "exclusiveMinimum",
    "le": "maximum",
    "lt": "exclusiveMaximum",
}
_NUMBER = {"type": "number"}


def _tidy(node: Any) -> Any:
    """JSON Schema's limit names, and `number` for Float (StrictFloat | StrictInt), in which JSON
    Schema's `number` already includes the integers. Names under `properties` and `$defs` and
    the values of `default` are data, left as they are."""
    if isinstance(node, list):
        return [_tidy(x) for x in node]
    if not isinstance(node, dict):
        return node
    out: dict[str, Any] = {}
    for k, v in node.items():
        if k in ("properties", "$defs"):
            out[k] = {name: _tidy(sub) for name, sub in v.items()}
        elif k == "default":
            out[k] = v
        else:
            out[_LIMIT_NAMES.get(k, k)] = _tidy(v)
    branches = out.get("anyOf")
    if isinstance(branches, list) and {"type": "integer"} in branches and _NUMBER in branches:
        rest = [b for b in branches if b not in ({"type": "integer"}, _NUMBER)]
        del out["anyOf"]
        if rest:
            out["anyOf"] = [_NUMBER, *rest]
        else:
            out.update(_NUMBER)
    return out


def schema() -> dict:
    """The scene model as JSON Schema (draft 2020-12): every key with its type, `default`,
    limits (`minimum`, `exclusiveMinimum`, ...), one-line `description` and SI `unit` (empty
    when the value has none)."""
    doc = _tidy(Scene.model_json_schema())
    doc["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    doc["title"] = "capilla scene"
    doc["description"] = (
        "A capilla scene file (TOML, or JSON with the same keys); docs/scene.md lists the keys."
    )
    return doc


def schema_json() -> str:
    """`schema()` as text with sorted keys, so that it changes only when the model does."""
    return json.dumps(schema(), indent=2, sort_keys=True)
