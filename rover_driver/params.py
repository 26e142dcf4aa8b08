"""Declaring parameters: every tunable field carries its default, unit, range and description.

Parameter dataclasses live next to the code that uses them (the controller's gains in
``control/double_loop.py``, the vehicle limits in ``control/kinematics.py``, ...). They are
plain frozen dataclasses, so the pure control code never sees a config file; the schema in
their field metadata is what :func:`parse_section` validates a TOML table against, in the
spirit of ros2's ``generate_parameter_library``. Each loader (the driver's whole config in
:mod:`rover_driver.app.config`, the simulator's sections in :mod:`sim_bridge.config`)
parses only the sections it knows with it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import MISSING, Field, field
from pathlib import Path
from typing import Any, TypeVar

from rover_driver.errors import ConfigError

T = TypeVar("T")


def param(
    default: Any = MISSING,
    *,
    description: str,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[str, ...] | None = None,
    default_factory: Any = MISSING,
) -> Any:
    """A dataclass field with a schema: ``ge``/``gt``/``le``/``lt`` bound numbers,
    ``choices`` lists the allowed strings, ``unit`` is shown in messages and docs."""
    metadata = {
        "description": description,
        "unit": unit,
        "ge": ge,
        "gt": gt,
        "le": le,
        "lt": lt,
        "choices": choices,
    }
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


#: the bound on world coordinates in config files (m): 1000 km, far beyond any field
WORLD_LIMIT_M = 1e6


def coordinate(default: float, *, description: str) -> Any:
    """A world x or y coordinate in metres, within ±``WORLD_LIMIT_M``."""
    return param(default, unit="m", ge=-WORLD_LIMIT_M, le=WORLD_LIMIT_M, description=description)


def describe_bounds(f: Field[Any]) -> str:
    """Human-readable allowed values of a field, e.g. ``"> 0 and <= 100 (1/s)"``."""
    meta = f.metadata
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if isinstance(f.default, bool):
        return "true or false"
    if isinstance(f.default, str):
        return "a string"
    parts = []
    for key, symbol in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{symbol} {meta[key]:g}")
    text = " and ".join(parts) if parts else "any finite number"
    unit = meta.get("unit")
    return f"{text} ({unit})" if unit else text


# --- reading parameters from TOML tables -----------------------------------------------
# Shared by the driver's whole-config loader (rover_driver.app.config) and the simulator's
# own loader (sim_bridge.config): each validates the sections it knows with these.


def load_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a table; every problem is a ConfigError naming the file."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: config file not found") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file: {exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def apply_overrides(
    table: Mapping[str, Any], overrides: Sequence[str], source: str
) -> dict[str, Any]:
    """A copy of ``table`` with ``dotted.key=value`` overrides; values are TOML, and a bare
    word that is not TOML is taken as a string (``trajectory.name=circle``)."""
    result: dict[str, Any] = _deep_copy(table)
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = [p.strip() for p in key.strip().split(".")]
        if not sep or len(parts) < 2 or not all(parts):
            raise ConfigError(f"override {item!r}: expected section.key=value")
        try:
            value = tomllib.loads(f"value = {text.strip()}")["value"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        node = result
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{source}: override {item!r}: {part} is not a table")
            node = child
        node[parts[-1]] = value
    return result


def parse_section(
    cls: type[T], table: Mapping[str, Any], source: str, section: str, base: T | None = None
) -> T:
    """Build the parameter dataclass ``cls`` from a TOML table, checking every key's type,
    range and choices against its :func:`param` schema; keys the table leaves out keep
    ``base``'s values (default: the dataclass defaults)."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    for key in table:
        if key not in fields:
            allowed = ", ".join(fields) or "(no keys)"
            raise ConfigError(
                f"{source}: [{section}] unknown key {key!r}{did_you_mean(key, fields)}; "
                f"allowed: {allowed}"
            )
    values: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in table:
            continue
        kind = hints[name]
        raw = table[name]
        where = f"{source}: [{section}] {name} = {raw!r}"
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            nested = subtable(table, name, source, where=f"[{section}] {name}")
            values[name] = parse_section(kind, nested, source, f"{section}.{name}")
            continue
        values[name] = _check_value(kind, raw, f, where)
    if base is not None:
        return dataclasses.replace(base, **values)  # type: ignore[type-var]
    return cls(**values)


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """``" (did you mean 'k1'?)"`` for a close known word, else ``""``."""
    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def subtable(
    table: Mapping[str, Any], key: str, source: str, *, where: str | None = None
) -> Mapping[str, Any]:
    """``table[key]`` as a table (empty when missing); a non-table is a ConfigError."""
    value = table.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {where or key} = {value!r}: must be a table")
    return value


def _check_value(kind: Any, raw: Any, f: Field[Any], where: str) -> Any:
    meta = f.metadata
    if kind is bool:
        if not isinstance(raw, bool):
            raise ConfigError(f"{where}: must be true or false")
        return raw
    if kind is float or kind is int:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ConfigError(f"{where}: must be a number, {describe_bounds(f)}")
        if kind is int and not isinstance(raw, int):
            raise ConfigError(f"{where}: must be a whole number, {describe_bounds(f)}")
        number = float(raw)
        if not math.isfinite(number) or not _within(number, meta):
            raise ConfigError(f"{where}: must be {describe_bounds(f)}")
        return int(raw) if kind is int else number
    if kind is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{where}: must be a string, {describe_bounds(f)}")
        if meta.get("choices") and raw not in meta["choices"]:
            raise ConfigError(f"{where}: must be {describe_bounds(f)}")
        return raw
    raise ConfigError(f"{where}: unsupported parameter type {kind!r}")  # a programming error


def _within(number: float, meta: Mapping[str, Any]) -> bool:
    ge, gt, le, lt = (meta.get(key) for key in ("ge", "gt", "le", "lt"))
    return (
        (ge is None or number >= ge)
        and (gt is None or number > gt)
        and (le is None or number <= le)
        and (lt is None or number < lt)
    )


def layered(base: Mapping[str, Any], layer: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``layer`` on top: tables merge key by key, any other value of
    ``layer`` replaces the base's (a config fragment such as ``identify -o`` writes)."""
    result = _deep_copy(base)
    for key, value in layer.items():
        below = result.get(key)
        if isinstance(value, Mapping) and isinstance(below, Mapping):
            result[key] = layered(below, value)
        else:
            result[key] = _deep_copy(value) if isinstance(value, Mapping) else value
    return result


def _deep_copy(table: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in table.items()}
