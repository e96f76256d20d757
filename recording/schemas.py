"""JSON Schemas for the recording's JSON channels, in the form Foxglove-compatible viewers parse.

A viewer (Lichtblick, Foxglove) turns a channel's JSON Schema into message
definitions for its panels (Plot, Raw Messages, message paths) and rejects the
whole channel when it meets a schema it cannot map. It needs:

- ``"type": "object"`` at the top, with ``properties`` (no ``$ref``/``$defs``);
- a plain ``type`` on every property: one of boolean, string, number,
  integer, object, array; no type lists, no ``anyOf``;
- array items of one plain type, not arrays (no ``prefixItems``, no nesting).

``viewer_schema`` builds that from ``msgspec.json.schema`` of a protocol type:
references inlined, every ``enum`` given its type, a tuple's ``prefixItems``
folded into ``items`` of one type (its length kept by ``minItems``/``maxItems``),
and a nullable field (``X | None``) given the type of X and made optional: on
the JSON channels a field that is None is left out (``encode``), so every
message still validates against its channel's schema.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import msgspec

PLAIN_TYPES = ("boolean", "string", "number", "integer", "object", "array")


class SchemaError(ValueError):
    """A type whose JSON Schema a viewer cannot parse (names the field)."""


def _enum_type(values: list[Any], where: str) -> str:
    kinds = {
        "boolean"
        if isinstance(v, bool)
        else "integer"
        if isinstance(v, int)
        else "number"
        if isinstance(v, float)
        else "string"
        if isinstance(v, str)
        else "?"
        for v in values
    }
    if kinds == {"integer", "number"}:
        return "number"
    if len(kinds) != 1 or "?" in kinds:
        raise SchemaError(f"{where}: enum {values!r} mixes types")
    return kinds.pop()


class _Converter:
    def __init__(self, defs: dict[str, Any]) -> None:
        self.defs = defs

    def node(self, schema: dict[str, Any], where: str, depth: int = 0) -> dict[str, Any]:
        """One schema node in the viewer's form (``where`` names it in errors)."""
        if depth > 32:
            raise SchemaError(f"{where}: a recursive type")
        schema = {k: v for k, v in schema.items() if k != "$defs"}
        if "$ref" in schema:
            target = self.defs[schema["$ref"].rsplit("/", 1)[1]]
            rest = {k: v for k, v in schema.items() if k != "$ref"}
            return self.node({**target, **rest}, where, depth + 1)
        if "anyOf" in schema:
            alternatives = [a for a in schema["anyOf"] if a.get("type") != "null"]
            if len(alternatives) != 1:
                raise SchemaError(f"{where}: a union of {len(alternatives)} types")
            rest = {k: v for k, v in schema.items() if k not in ("anyOf", "default")}
            return self.node({**alternatives[0], **rest}, where, depth + 1)
        out = dict(schema)
        if "enum" in out and "type" not in out:
            out["type"] = _enum_type(out["enum"], where)
        if out.get("type") == "object":
            self._object(out, where, depth)
        elif out.get("type") == "array":
            self._array(out, where, depth)
        if out.get("type") not in PLAIN_TYPES:
            raise SchemaError(f"{where}: no plain type ({out.get('type')!r})")
        return out

    def _object(self, out: dict[str, Any], where: str, depth: int) -> None:
        properties = out.get("properties", {})
        optional = {name for name, field in properties.items() if _nullable(field)}
        out["properties"] = {name: self.node(field, f"{where}.{name}", depth + 1) for name, field in properties.items()}
        if "required" in out:
            out["required"] = [name for name in out["required"] if name not in optional]
        extra = out.get("additionalProperties")
        if isinstance(extra, dict):  # a dict's values: the viewer lists no fields for them
            out["additionalProperties"] = self._values(extra, f"{where}[*]", depth + 1)

    def _values(self, schema: dict[str, Any], where: str, depth: int) -> dict[str, Any]:
        if "anyOf" in schema and not _nullable(schema):
            return {"anyOf": [self.node(a, where, depth + 1) for a in schema["anyOf"]]}
        return self.node(schema, where, depth + 1)

    def _array(self, out: dict[str, Any], where: str, depth: int) -> None:
        prefix = out.pop("prefixItems", None)
        if prefix is not None:  # a tuple: items of one type
            items = [self.node(p, f"{where}[]", depth + 1) for p in prefix]
            if all(i == items[0] for i in items):
                out["items"] = items[0]
            elif len({i["type"] for i in items}) == 1:
                out["items"] = {"type": items[0]["type"]}
            else:
                raise SchemaError(f"{where}: a tuple of different types")
        else:
            out["items"] = self.node(out.get("items", {}), f"{where}[]", depth + 1)
        if out["items"]["type"] == "array":
            raise SchemaError(f"{where}: an array of arrays (make the items objects)")


def _nullable(schema: dict[str, Any]) -> bool:
    return any(a.get("type") == "null" for a in schema.get("anyOf", ()))


@cache
def viewer_schema(kind: type) -> dict[str, Any]:
    """``kind``'s JSON Schema as a viewer parses it (see the module docstring)."""
    raw = msgspec.json.schema(kind)
    root = _Converter(raw.get("$defs", {})).node(raw, getattr(kind, "__name__", str(kind)))
    if root["type"] != "object":
        raise SchemaError(f"{kind}: a channel's schema must be an object, not {root['type']}")
    return root


_NULLABLE: dict[type, bool] = {}


def has_nullable(kind: type) -> bool:
    """Whether a message of ``kind`` can hold a None somewhere (then ``encode`` drops it)."""
    if kind not in _NULLABLE:
        _NULLABLE[kind] = b'"type":"null"' in msgspec.json.encode(msgspec.json.schema(kind))
    return _NULLABLE[kind]


def _without_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list) and value and isinstance(value[0], (dict, list)):
        return [_without_none(v) for v in value]
    return value  # a message's lists are of one type: one of numbers or strings holds no None


def encode(message: Any) -> bytes:
    """``message`` as JSON for its channel: the fields that are None left out."""
    data = msgspec.json.encode(message)
    if b"null" in data and has_nullable(type(message)):
        data = msgspec.json.encode(_without_none(msgspec.to_builtins(message)))
    return data
