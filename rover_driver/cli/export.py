"""``rover-driver export LOG --can FILE``: a run's CAN traffic for python-can and cantools."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "write a log's CAN frames to a .asc, .blf, .log, .csv or .trc file (python-can's writers)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from rover_driver.cli.logs import add_log_arguments  # noqa: PLC0415 - loads the log tools

    add_log_arguments(parser)
    parser.add_argument(
        "--can",
        type=Path,
        required=True,
        metavar="FILE",
        help="the CAN log to write; its suffix picks the format",
    )


def run(args: argparse.Namespace) -> int:
    from rover_driver.app.export import export_can  # noqa: PLC0415 - loads python-can
    from rover_driver.cli.logs import read_with_progress  # noqa: PLC0415

    contents = read_with_progress(args, wire=True)
    count, buses = export_can(contents, args.can)
    print(f"{count} CAN frames from {args.log} written to {args.can}")
    for channel, bus in enumerate(buses):
        kinds = " and ".join(bus.kinds)
        print(f"  channel {channel}: {bus.interface} {bus.channel} ({kinds}, {len(bus.frames)})")
        if bus.unreadable:
            print(f"  channel {channel}: {bus.unreadable} records that are not a frame left out")
    return 0
