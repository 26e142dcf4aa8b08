"""The config reference as Markdown, made from the parameter schema itself.

``python -m rover_driver.app.config_reference`` prints it; docs/configuration.md holds a
copy between ``<!-- config-reference:start -->`` and ``<!-- config-reference:end -->`` and a
test checks that the copy is current, so the documented keys, defaults and ranges cannot
drift.
"""

from __future__ import annotations

import dataclasses
import typing

from rover_driver.app.config import SECTIONS, LinkSectionParams, TrajectorySectionParams
from rover_driver.app.trajectory_catalog import TRAJECTORY_KINDS
from rover_driver.links.base import LINK_KINDS, params_class
from rover_driver.params import describe_bounds


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _default(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def section_markdown(cls: type, section: str) -> str:
    rows = [
        f"`[{section}]`",
        "",
        "| key | default | allowed | meaning |",
        "| --- | --- | --- | --- |",
    ]
    nested: list[tuple[type, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            nested.append((kind, f"{section}.{f.name}"))
            continue
        cells = (_default(f.default), describe_bounds(f), f.metadata["description"])
        rows.append(f"| `{f.name}` | " + " | ".join(_cell(c) for c in cells) + " |")
    text = "\n".join(rows) + "\n"
    for kind, name in nested:
        text += "\n" + section_markdown(kind, name)
    return text


def markdown() -> str:
    parts = [section_markdown(cls, name) for name, cls in SECTIONS.items()]
    parts.append(section_markdown(TrajectorySectionParams, "trajectory"))
    parts += [
        section_markdown(cls, f"trajectory.{name}")
        for name, cls in TRAJECTORY_KINDS.items()
        if dataclasses.fields(cls)
    ]
    parts.append(section_markdown(LinkSectionParams, "link"))
    parts += [section_markdown(params_class(name), f"link.{name}") for name in LINK_KINDS]
    return "\n".join(parts)


if __name__ == "__main__":
    print(markdown(), end="")
