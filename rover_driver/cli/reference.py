"""The command-line reference as Markdown, made from the argparse parsers themselves.

``python -m rover_driver.cli.reference`` prints it; docs/cli.md holds a copy between
``<!-- cli-reference:start -->`` and ``<!-- cli-reference:end -->`` and a test checks that the
copy is current, so the documented options, defaults and choices cannot drift from
``--help`` (the same parsers, the same "default shown once" rule as
:class:`rover_driver.console.DefaultsHelpFormatter`).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

from sim_bridge.cli import build_parser as sim_bridge_parser

from rover_driver.cli import build_parser as rover_driver_parser

#: argparse's own options that every command has and the reference need not repeat
_SKIPPED = {"help", "version"}
#: defaults ``--help`` does not show (as DefaultsHelpFormatter)
_NO_DEFAULT: tuple[object, ...] = (None, False, argparse.SUPPRESS, [])
#: the usage lines' width: fixed, so the page does not depend on the terminal
_USAGE_WIDTH = 96
#: choices longer than this are listed in the meaning column
_SHORT_CHOICES = 32


def subcommands(
    parser: argparse.ArgumentParser,
) -> Iterator[tuple[str, str, argparse.ArgumentParser]]:
    """(name, help, parser) of each subcommand, in the order ``--help`` lists them."""
    for action in parser._actions:  # argparse keeps its sub-parsers only here
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help or "" for choice in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name, ""), sub


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _names(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest.upper()}`"
    spelled = ", ".join(action.option_strings)
    if action.nargs == 0:
        return f"`{spelled}`"
    metavar = action.metavar or _choices(action) or action.dest.upper()
    if action.nargs == "?":
        return f"`{spelled} [{metavar}]`"
    return f"`{spelled} {metavar}`"


def _choices(action: argparse.Action) -> str:
    """``{a,b}`` for a short list of choices; a long one goes to the meaning column."""
    spelled = "{" + ",".join(map(str, action.choices or ())) + "}"
    return spelled if action.choices and len(spelled) <= _SHORT_CHOICES else ""


def _default(action: argparse.Action) -> str:
    """What ``--help`` tells as the default: the value, once, unless the help says it
    itself (then the meaning column carries it) or there is none to tell."""
    if action.required and action.option_strings:
        return "required"
    default = action.default
    if "default" in (action.help or "").lower() or default in _NO_DEFAULT or action.nargs == 0:
        return ""
    return f"`{default}`"


def _meaning(action: argparse.Action) -> str:
    text = argparse.HelpFormatter("")._expand_help(action) if action.help else ""
    listed = "%(choices)" in (action.help or "")
    if (
        action.choices
        and action.option_strings
        and not listed
        and (action.metavar or not _choices(action))
    ):
        text += f" (one of: {', '.join(map(str, action.choices))})"
    if isinstance(action, argparse._AppendAction):
        text += " (repeatable)"
    return text


def command_markdown(prog: str, help_text: str, parser: argparse.ArgumentParser) -> str:
    formatter = argparse.HelpFormatter(prog, width=_USAGE_WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, "")
    usage = formatter.format_help().strip("\n")
    rows = [
        f"### `{prog}`",
        "",
        help_text[:1].upper() + help_text[1:] + ("" if help_text.endswith(".") else "."),
        "",
        "```",
        usage,
        "```",
        "",
        "| option | default | meaning |",
        "| --- | --- | --- |",
    ]
    for action in parser._actions:
        if action.dest in _SKIPPED or action.help == argparse.SUPPRESS:
            continue
        rows.append(f"| {_names(action)} | {_default(action)} | {_cell(_meaning(action))} |")
    return "\n".join(rows) + "\n"


def markdown() -> str:
    parts: list[str] = []
    for parser in (rover_driver_parser(), sim_bridge_parser()):
        parts.append(f"## `{parser.prog}`\n\n{parser.description}\n")
        parts += [
            command_markdown(f"{parser.prog} {name}", help_text, sub)
            for name, help_text, sub in subcommands(parser)
        ]
    return "\n".join(parts)


if __name__ == "__main__":
    print(markdown(), end="")
