"""Declaring parameters: every tunable field carries its default, unit, range and description.

Parameter dataclasses live next to the code that uses them (the controller's gains in
``control/double_loop.py``, the vehicle limits in ``control/kinematics.py``, ...). They are
plain frozen dataclasses, so the pure control code never sees a config file; the schema in
their field metadata is what :mod:`rover_driver.config` validates TOML against, in the
spirit of ros2's ``generate_parameter_library``.
"""

from __future__ import annotations

from dataclasses import MISSING, Field, field
from typing import Any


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
