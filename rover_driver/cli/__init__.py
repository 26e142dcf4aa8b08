"""``rover-driver``: one module per subcommand, each with ``add_arguments`` and ``run``.

``main(argv)`` returns the exit code (tests call it directly). Errors the driver raises on
purpose print ``error: ...`` and exit 1; a traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType

from rover_driver import __version__
from rover_driver.cli import check_config, demo, link_check, logs, run, simulate, sweep
from rover_driver.errors import RoverError


@dataclass(frozen=True)
class Subcommand:
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def _module(module: ModuleType) -> Subcommand:
    return Subcommand(module.HELP, module.add_arguments, module.run)


#: the literal registry of subcommands
SUBCOMMANDS: dict[str, Subcommand] = {
    "run": _module(run),
    "check-config": _module(check_config),
    "demo": _module(demo),
    "simulate": _module(simulate),
    "sweep": _module(sweep),
    "link-check": _module(link_check),
    "info": Subcommand(logs.INFO_HELP, logs.add_info_arguments, logs.run_info),
    "plot": Subcommand(logs.PLOT_HELP, logs.add_plot_arguments, logs.run_plot),
    "replay": Subcommand(logs.REPLAY_HELP, logs.add_replay_arguments, logs.run_replay),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rover-driver",
        description="Double-loop trajectory tracking for differential-drive rovers.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in SUBCOMMANDS.items():
        sub = commands.add_parser(name, help=command.help, description=command.help)
        command.add_arguments(sub)
        sub.set_defaults(run=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    for ours in ("rover_driver", "sim_bridge"):  # our INFO, not every library's
        logging.getLogger(ours).setLevel(logging.DEBUG if args.debug else logging.INFO)
    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return run(args)
    except RoverError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
