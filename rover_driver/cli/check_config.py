"""``rover-driver check-config FILE``: validate a config without touching the vehicle: every
key, the cross-checks, the link's protocol limits and signing key file, and the reference
(finite, inside ``[trajectory] workspace_m``)."""

from __future__ import annotations

import argparse

from rover_driver.app.config import check_link, checked_trajectory_of
from rover_driver.cli.output import add_config_argument, config_from_args

HELP = "validate a config file (every section, key, value and cross-check); sends nothing"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser, required=True, help="TOML config file")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    check_link(config)
    _, duration = checked_trajectory_of(config)
    simulator = " with the in-process simulated rover" if config.simulator.in_process else ""
    print(
        f"{config.source}: OK — link {config.link.name}{simulator}, trajectory "
        f"{config.trajectory.name} ({duration:g} s, {config.trajectory.anchor}), controller "
        f"{config.controller.mode}, {config.service.rate_hz:g} Hz {config.service.clock}"
    )
    return 0
