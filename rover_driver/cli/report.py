"""``rover-driver report DIR|GLOB...``: many run logs summarised in parallel.

Every MCAP log under a directory (recursively) or matching a glob is read on the campaign
engine (Dask: an embedded ``LocalCluster``, ``--workers``, or ``--scheduler``); one row per
log — the tracking figures, failsafes, how it ended, rejections, the link's traffic and
pose rate — printed as a table, written as CSV (``-o``) and, with ``--plot``, drawn.
"""

from __future__ import annotations

import argparse
import csv
import glob
from pathlib import Path
from typing import Any

from rover_driver.app.campaign import open_client
from rover_driver.app.log_report import COLUMNS, finite, report
from rover_driver.cli.logs import add_log_arguments, max_record_bytes
from rover_driver.errors import UsageError
from rover_driver.extras import need

HELP = "summarise many run logs (a directory or globs) in parallel: table, CSV, plot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_log_arguments(parser, many=True)
    parser.add_argument("-o", "--output", type=Path, help="write the table as CSV")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw RMS error and failsafes")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler")
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="embedded cluster: worker processes (default: cores)",
    )


def find_logs(specs: list[str]) -> list[str]:
    """Every log the arguments name, each once, sorted."""
    found: set[str] = set()
    for spec in specs:
        path = Path(spec)
        if path.is_dir():
            found.update(str(p) for p in path.rglob("*.mcap"))
        else:
            found.update(glob.glob(spec, recursive=True))
    if not found:
        raise UsageError(f"no logs found in {' '.join(specs)}")
    return sorted(found)


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UsageError(f"--workers {args.workers}: must be 1..256")
    if args.scheduler and args.workers is not None:
        raise UsageError("--workers is for the embedded cluster; not with --scheduler")
    paths = find_logs(args.logs)
    with open_client(args.scheduler, args.workers) as client:
        rows = report(paths, client, max_record_bytes(args))
    shown = ("log", "duration_s", "link", "rms_error_m", "failsafes", "rejected", "pose_rate_hz")
    print("  ".join(shown))
    for row in rows:
        cells = [_cell(row[c]) for c in shown]
        print("  ".join(cells) + (f"  ({row['error']})" if row["error"] else ""))
    rms = [row["rms_error_m"] for row in rows if finite(row["rms_error_m"])]
    print(
        f"{len(rows)} logs, {sum(int(r['failsafes'] or 0) for r in rows)} failsafes"
        + (f", RMS error {min(rms):.4g} … {max(rms):.4g} m" if rms else "")
    )
    if args.output is not None:
        _write(args.output, rows)
        print(f"table written to {args.output}")
    if args.plot is not None:
        _plot(args.plot, rows)
        print(f"plot written to {args.plot}")
    return 0


def _cell(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _write(path: Path, rows: list[dict[str, Any]]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    except OSError as exc:
        raise UsageError(f"-o {path}: cannot write the CSV: {exc}") from exc


def _short_name(name: str) -> str:
    """A log's name for an axis: ``rover-20261223T213845.278595Z.mcap`` →
    ``2026-12-23 21:38:45`` (the run's start); any other name as it is."""
    stamp = name.removeprefix("rover-").removesuffix(".mcap")
    if len(stamp) >= 15 and stamp[8] == "T" and stamp[:8].isdigit() and stamp[9:15].isdigit():
        day, clock = stamp[:8], stamp[9:15]
        return f"{day[:4]}-{day[4:6]}-{day[6:]} {clock[:2]}:{clock[2:4]}:{clock[4:]}"
    return name


def _plot(path: Path, rows: list[dict[str, Any]]) -> None:
    matplotlib = need("matplotlib", "plot", "report --plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.ticker import MaxNLocator  # noqa: PLC0415

    names = [_short_name(Path(r["log"]).name) for r in rows]
    rms = [r["rms_error_m"] if finite(r["rms_error_m"]) else 0.0 for r in rows]
    # one row per log, names horizontal and readable: the logs down the side
    height = max(4.0, 1.2 + 0.32 * len(rows))
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(11, height), sharey=True, constrained_layout=True
    )
    left.barh(range(len(rows)), rms)
    left.set_xlabel("RMS position error (m)")
    left.set_yticks(range(len(rows)), names, fontsize=9)
    left.invert_yaxis()  # the first log on top
    right.barh(range(len(rows)), [int(r["failsafes"] or 0) for r in rows], color="tab:red")
    right.set_xlabel("failsafes")
    right.xaxis.set_major_locator(MaxNLocator(integer=True))  # a count: whole ticks
    fig.suptitle("rover-driver report")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
