"""``rover-driver``: one module per subcommand, each with ``add_arguments`` and ``run``.

``main(argv)`` returns the exit code (tests call it directly). An error a user can cause
prints one ``error: ...`` line on stderr and exits with the code its kind documents
(:mod:`rover_driver.errors`: 1 config or other, 2 usage, 3 link or vehicle); a traceback is
shown only with ``--debug``. ``--debug``, ``--log-level`` and ``--log-file`` work before or
after the subcommand.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType

from rover_driver import __version__
from rover_driver.cli import (
    campaign,
    check_config,
    demo,
    export,
    identify,
    layout,
    link_check,
    logs,
    report,
    run,
    simulate,
    sweep,
)
from rover_driver.console import DefaultsHelpFormatter, add_logging_arguments, run_command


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
    "campaign": _module(campaign),
    "link-check": _module(link_check),
    "info": Subcommand(logs.INFO_HELP, logs.add_info_arguments, logs.run_info),
    "plot": Subcommand(logs.PLOT_HELP, logs.add_plot_arguments, logs.run_plot),
    "replay": Subcommand(logs.REPLAY_HELP, logs.add_replay_arguments, logs.run_replay),
    "report": _module(report),
    "export": _module(export),
    "identify": _module(identify),
    "layout": _module(layout),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rover-driver",
        description="Double-loop trajectory tracking for differential-drive rovers.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_logging_arguments(parser, top=True)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in SUBCOMMANDS.items():
        sub = commands.add_parser(
            name,
            help=command.help,
            description=command.help,
            formatter_class=DefaultsHelpFormatter,
        )
        command.add_arguments(sub)
        add_logging_arguments(sub, top=False)
        sub.set_defaults(run=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command: Callable[[argparse.Namespace], int] = args.run
    return run_command(lambda: command(args), args, ("rover_driver", "sim_bridge"))
