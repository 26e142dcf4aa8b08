"""``rover-driver run``: the service — connect, track the trajectory, stop safely.

Exit codes: 0 the trajectory finished (or SIGINT/SIGTERM/SIGHUP stopped the run); 1 a bad
config, or an unexpected error (after zero setpoints were sent); 2 a command-line usage
error; 3 the link could not be opened or no pose arrived; 4 stopped in failsafe and not
allowed to resume, the vehicle stopped obeying, or the run-time limit.

SIGHUP (the SSH session that started the service dropped) is a stop request like SIGINT
and SIGTERM: the rover brakes and gets zero setpoints before the service exits
(:func:`rover_driver.console.stop_requests`).
"""

from __future__ import annotations

import argparse

from rover_driver.app.config import vehicle_problem
from rover_driver.app.stack import build_stack
from rover_driver.app.trajectory_catalog import TRAJECTORY_KINDS
from rover_driver.cli.output import (
    StatusPrinter,
    add_config_argument,
    add_live_arguments,
    config_from_args,
    live_view_from_args,
    print_run_result,
)
from rover_driver.console import stop_requests
from rover_driver.errors import LinkError

HELP = "run the service: connect to the vehicle, track the trajectory, stop safely"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser, required=True, help="TOML config file")
    parser.add_argument(
        "--trajectory",
        choices=tuple(TRAJECTORY_KINDS),
        metavar="NAME",
        help="[trajectory] name: %(choices)s",
    )
    parser.add_argument("--duration", type=float, metavar="S", help="[trajectory] duration_s")
    parser.add_argument("--rate", type=float, metavar="HZ", help="[service] rate_hz")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    parser.add_argument("--quiet", action="store_true", help="no status line on stderr")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    add_live_arguments(parser)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    problem = vehicle_problem(config)
    if problem:
        raise LinkError(problem)
    on_status = None if args.quiet else StatusPrinter()
    live = live_view_from_args(args)
    with (
        build_stack(config, on_status=on_status, live=live) as stack,
        stop_requests(stack.service.request_stop),
    ):
        result = stack.service.run()
    heading = (
        f"rover-driver run: {config.source}, trajectory {config.trajectory.name} "
        f"({stack.duration_s:g} s), link {config.link.name}, {config.service.rate_hz:g} Hz"
    )
    print_run_result(result, as_json=args.json, heading=heading, log_path=stack.log_path)
    return int(result.reason)
