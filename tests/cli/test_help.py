"""Every command's ``--help`` shows each real default once: none of argparse's
``(default: None)`` or a flag's ``(default: False)``, and never a default twice (issue 27:
``(default: logs) (default: logs)``, ``--workers (default: cores) (default: None)``)."""

import argparse
import re

import pytest
from rover_driver.cli import build_parser as driver_parser
from sim_bridge.cli import build_parser as bridge_parser


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no subcommands")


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
