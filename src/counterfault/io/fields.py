"""The fields a scenario or plant file may give, read from their pydantic models.

Two uses, one source: an unknown-field error lists the fields allowed where it stands
(:func:`allowed_fields`), and the documentation's field tables (docs/scenarios.md,
docs/plants.md) are generated from the same models (:func:`field_rows`, :func:`markdown_table`;
``python -m counterfault.io.fields`` rewrites them, and a test checks that the documents hold
the current tables), so neither can go stale.
"""

from __future__ import annotations

import math
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined


def _members(annotation: Any) -> list[Any]:
    """The plain types an annotation admits (through Annotated, unions and Optional)."""
    if get_origin(annotation) is Annotated:
        return _members(get_args(annotation)[0])
    if get_origin(annotation) in (Union, UnionType):
        return [m for a in get_args(annotation) for m in _members(a)]
    return [annotation]


def _models(annotation: Any) -> list[type[BaseModel]]:
    return [m for m in _members(annotation) if isinstance(m, type) and issubclass(m, BaseModel)]


def _step(annotation: Any, part: str | int) -> Any:
    """The annotation one step down a pydantic error location (a field, a list index, a
    dict key, or the tag of a discriminated union); None when the path leaves the schema."""
    for m in _models(annotation):
        if isinstance(part, str) and part in m.model_fields:
            return m.model_fields[part].annotation
        kind = m.model_fields.get("kind")
        if kind is not None and part in get_args(kind.annotation):
            return m
    for m in _members(annotation):
        origin = get_origin(m)
        if origin in (list, tuple) and isinstance(part, int):
            args = [a for a in get_args(m) if a is not Ellipsis]
            return args[0] if len(args) == 1 or get_args(m)[-1] is Ellipsis else args[part]
        if origin is dict:
            return get_args(m)[1]
    return None


def allowed_fields(root: type[BaseModel], loc: tuple[str | int, ...]) -> list[str] | None:
    """The fields allowed beside the unknown field at pydantic location ``loc`` (the last
    part is the unknown field's name), or None if the location is not inside a model."""
    annotation: Any = root
    for part in loc[:-1]:
        annotation = _step(annotation, part)
        if annotation is None:
            return None
    models = _models(annotation)
    if not models:
        return None
    names: list[str] = []
    for m in models:
        names += [n for n in m.model_fields if n not in names]
    return names


def _elsewhere(root: type[BaseModel], name: str, prefix: str = "") -> list[str]:
    """Every section path below ``root`` (sections of sections) with a field ``name``."""
    out = []
    for field, info in root.model_fields.items():
        for m in _models(info.annotation):
            if "kind" in m.model_fields:  # a profile: not a section
                continue
            if name in m.model_fields:
                out.append(f"{prefix}{field}")
            out += _elsewhere(m, name, f"{prefix}{field}.")
    return out


def unknown_field(root: type[BaseModel], loc: tuple[str | int, ...]) -> str:
    """The message of an unknown field: what is allowed there (and where a field of that
    name goes, if it belongs to a section below)."""
    allowed = allowed_fields(root, loc)
    if not allowed:
        return "unknown field (not allowed here)"
    msg = f"unknown field (not allowed here; allowed: {', '.join(allowed)})"
    if loc and isinstance(loc[-1], str):
        here = ".".join(str(p) for p in loc[:-1] if isinstance(p, str))
        below = [p for p in _elsewhere(root, loc[-1]) if p.startswith(here)]
        if below:
            msg += f"; {loc[-1]} is a field of {' or '.join(sorted(set(below)))}"
    return msg


# -- documentation ----------------------------------------------------------------------------
def _is_profile_union(annotation: Any) -> bool:
    """Several models told apart by their ``kind`` (a profile): documented by kind."""
    ms = _models(annotation)
    return len(ms) > 1 and all("kind" in m.model_fields for m in ms)


def _type(annotation: Any) -> str:
    """A field's type in the words of a TOML file."""
    names = {float: "number", int: "integer", str: "text", bool: "true/false"}
    if _is_profile_union(annotation):
        return "profile"
    if get_origin(annotation) is Annotated:
        return _type(get_args(annotation)[0])
    if get_origin(annotation) in (Union, UnionType):
        parts = [_type(a) for a in get_args(annotation) if a is not type(None)]
        return " or ".join(dict.fromkeys(parts))
    if get_origin(annotation) is Literal:
        return " / ".join(f'"{a}"' if isinstance(a, str) else str(a) for a in get_args(annotation))
    if get_origin(annotation) is list:
        inner = get_args(annotation)[0]
        if _models(inner) and not _is_profile_union(inner):
            return "list of sections"
        return f"list of {_type(inner)}"
    if get_origin(annotation) is tuple:
        return "[" + ", ".join(_type(a) for a in get_args(annotation) if a is not Ellipsis) + "]"
    if get_origin(annotation) is dict:
        k, v = get_args(annotation)
        if _models(v) and not _is_profile_union(v):
            return "sections by name"
        return f"table {_type(k)} -> {_type(v)}"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "section"
    return names.get(annotation, getattr(annotation, "__name__", str(annotation)))


def _limits(info: FieldInfo) -> str:
    words = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    out = []
    text = _members(info.annotation) == [str]
    for meta in info.metadata:
        for attr, sign in words.items():
            v = getattr(meta, attr, None)
            if v is not None:
                out.append(f"{sign} {v:g}" if isinstance(v, float) else f"{sign} {v}")
        n = getattr(meta, "min_length", None)
        if n is not None:
            out.append("not empty" if text else f"at least {n}")
        n = getattr(meta, "max_length", None)
        if n is not None:
            out.append(f"at most {n} character{'s' if n != 1 else ''}" if text else f"at most {n}")
    return ", ".join(out)


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    if info.default_factory is not None:
        v = info.default_factory()  # type: ignore[call-arg]
    else:
        v = info.default
    if v is PydanticUndefined:  # pragma: no cover
        return "required"
    if v is None:
        return "none"
    if isinstance(v, BaseModel):
        kind = getattr(v, "kind", None)
        if (
            kind is not None
            and "value" in type(v).model_fields
            and _is_profile_union(info.annotation)
        ):
            return f'{{ kind = "{kind}", value = {v.value:g} }}'  # type: ignore[attr-defined]
        return "its fields' defaults"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:g}"
    if isinstance(v, (dict, list)) and not v:
        return "empty"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


def field_rows(
    model: type[BaseModel], prefix: str = "", notes: dict[str, str] | None = None
) -> list[tuple[str, str, str, str, str]]:
    """(field, type, default, limits, meaning) of every field of ``model`` and of the sections
    it holds, depth first; the meaning is the field's description, else ``notes[field]``."""
    notes = notes or {}
    rows: list[tuple[str, str, str, str, str]] = []
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        desc = info.description or notes.get(path, "")
        rows.append((path, _type(info.annotation), _default(info), _limits(info), desc))
        if _is_profile_union(info.annotation):
            continue
        for m in _members(info.annotation):
            origin = get_origin(m)
            if isinstance(m, type) and issubclass(m, BaseModel):
                rows += field_rows(m, f"{path}.", notes)
            elif origin in (dict, list):
                inner = get_args(m)[-1]
                sub = _models(inner)
                if len(sub) == 1:
                    where = "[i]" if origin is list else ".NAME"
                    rows += field_rows(sub[0], f"{path}{where}.", notes)
    return rows


def markdown_table(rows: list[tuple[str, str, str, str, str]]) -> str:
    """The Markdown table of :func:`field_rows`."""
    lines = ["| field | type | default | limits | meaning |", "|---|---|---|---|---|"]
    for path, *rest in rows:
        cells = [f"`{path}`"] + [c.replace("|", "/") for c in rest]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
