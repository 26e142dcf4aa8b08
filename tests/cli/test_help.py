"""Every command's ``--help`` shows each real default once: none of argparse's
``(default: None)`` or a flag's ``(default: False)``, and never a default twice (issue 27:
``(default: logs) (default: logs)``, ``--workers (default: cores) (default: None)``)."""

import argparse
import re

import pytest
from rover_driver.cli import build_parser as driver_parser
from rover_driver.cli.reference import command_markdown, subcommands
from sim_bridge.cli import build_parser as bridge_parser


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return {name: sub for name, _, sub in subcommands(parser)}


COMMANDS = [
    (f"{prog} {name}", sub)
    for prog, parser in (("rover-driver", driver_parser()), ("sim-bridge", bridge_parser()))
    for name, sub in _subcommands(parser).items()
]


@pytest.mark.parametrize(("command", "parser"), COMMANDS, ids=[c for c, _ in COMMANDS])
def test_help_shows_each_real_default_once(command: str, parser: argparse.ArgumentParser) -> None:
    text = " ".join(parser.format_help().split())  # argparse wraps lines anywhere
    assert "(default: None)" not in text, command
    assert "(default: False)" not in text, command
    assert re.search(r"\(default:? [^)]*\)\s*\(default:", text) is None, command


def test_a_real_default_is_shown_once() -> None:
    demo = _subcommands(driver_parser())["demo"]
    text = " ".join(demo.format_help().split())
    assert text.count("(default: logs)") == 1
    open_loop = _subcommands(bridge_parser())["open-loop"]
    assert "forward speed (m/s) (default: 0.5)" in " ".join(open_loop.format_help().split())


def _reference_rows(prog: str, parser: argparse.ArgumentParser) -> dict[str, list[str]]:
    table = command_markdown(prog, "", parser).split("| --- | --- | --- |\n")[1]
    rows = [line.strip("|").split(" | ") for line in table.splitlines()]
    return {row[0].strip(): [cell.strip() for cell in row[1:]] for row in rows}


def test_the_reference_tells_each_default_once_as_help_does() -> None:
    """docs/cli.md: a default the help already states stays in the meaning only; one it
    does not state gets its own column; a required option says so."""
    demo = _reference_rows("rover-driver demo", _subcommands(driver_parser())["demo"])
    assert demo["`--output-dir DIR`"] == ["", "where the figure goes (default: logs)"]
    assert demo["`--realtime`"][0] == ""  # a flag
    bridge = _subcommands(bridge_parser())
    open_loop = _reference_rows("sim-bridge open-loop", bridge["open-loop"])
    assert open_loop["`--v MPS`"] == ["`0.5`", "forward speed (m/s)"]
    mavlink = _reference_rows("sim-bridge mavlink", bridge["mavlink"])
    assert mavlink["`--connect STRING`"][0] == "required"
    assert mavlink["`--set KEY=VALUE`"] == ["", "override a config key (repeatable)"]


def test_the_reference_lists_long_choices_in_the_meaning() -> None:
    run = _reference_rows("rover-driver run", _subcommands(driver_parser())["run"])
    assert run["`--trajectory NAME`"][1].endswith("circle, figure_eight, waypoints")
    assert run["`--log-level {debug,info,warning,error}`"] == ["", "log level (default: info)"]
    replay = _subcommands(driver_parser())["replay"]
    assert "`LOG`" in _reference_rows("rover-driver replay", replay)  # a positional
