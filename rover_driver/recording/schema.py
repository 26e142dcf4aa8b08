"""JSON Schemas generated from the typed records the log holds, and records ↔ JSON.

Each JSON topic of a log is one typed record (a NamedTuple or dataclass): the control
row (:class:`~rover_driver.control.cycle.ControlRow`), the link's health
(:class:`~rover_driver.links.base.LinkHealth`) and each link's wire record. Its schema is
made from the field names and annotations here, so the writer, the schema and the reader
cannot disagree. Non-finite numbers are written as null (JSON has no NaN).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

_JSON_TYPES: dict[Any, str] = {float: "number", int: "integer", bool: "boolean", str: "string"}


def _field_types(record_type: type) -> dict[str, Any]:
    """Field name → annotation of a dataclass or NamedTuple (class variables left out)."""
    hints = typing.get_type_hints(record_type)
    if dataclasses.is_dataclass(record_type):
        return {f.name: hints[f.name] for f in dataclasses.fields(record_type)}
    return {name: hints[name] for name in record_type._fields}  # type: ignore[attr-defined]


def _json_type(annotation: Any) -> list[str] | str | None:
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        names = [_JSON_TYPES.get(a) for a in args if a is not type(None)]
        if len(names) == 1 and names[0] is not None:
            return [names[0], "null"] if type(None) in args else names[0]
        return None
    if annotation in _JSON_TYPES:
        return _JSON_TYPES[annotation]
    if typing.get_origin(annotation) in (dict, Mapping) or annotation in (dict, Mapping):
        return "object"
    return None


def json_schema(record_type: type, title: str, description: str = "") -> bytes:
    """The JSON Schema of ``record_type``'s records (numbers may be null: non-finite)."""
    properties: dict[str, Any] = {}
    for name, annotation in _field_types(record_type).items():
        json_type = _json_type(annotation)
        if json_type == "number":
            json_type = ["number", "null"]  # NaN and ±inf are written as null
        properties[name] = {} if json_type is None else {"type": json_type}
    schema: dict[str, Any] = {"title": title, "type": "object", "properties": properties}
    if description:
        schema["description"] = description
    return json.dumps(schema).encode()


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def as_json(record: Any) -> bytes:
    """A typed record as compact JSON."""
    if dataclasses.is_dataclass(record) and not isinstance(record, type):
        fields = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
    else:
        fields = record._asdict()
    return json.dumps({k: _plain(v) for k, v in fields.items()}, separators=(",", ":")).encode()


def from_json(record_type: type[Any], data: Mapping[str, Any]) -> Any:
    """A typed record from its JSON object (missing fields are None)."""
    return record_type(*(data.get(name) for name in _field_types(record_type)))
