"""``rover-driver export LOG --can FILE``: a run's CAN traffic for python-can and cantools."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "write a log's CAN frames to a .asc, .blf, .log, .csv or .trc file (python-can's writers)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="an MCAP log of a run")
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

    contents = read_with_progress(args.log, wire=True)
    count = export_can(contents, args.can)
    print(f"{count} CAN frames from {args.log} written to {args.can}")
    return 0
