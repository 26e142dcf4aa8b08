"""``rover-driver campaign FILE``: a gain grid × scenarios × seeds on a Dask cluster.

The campaign file (:mod:`rover_driver.app.campaign`) names the config, the grid, the
seeds and the scenarios. The tasks run on an embedded ``LocalCluster`` (``--workers``, one
per core by default) or on a running scheduler (``--scheduler tcp://HOST:8786``); each
finished task is kept in ``-o DIR`` at once, so a re-run resumes. It prints the most robust
combinations (lowest worst-case RMS error over every scenario and seed) and writes
``DIR/campaign.csv`` (every row) and ``DIR/robustness.csv`` (per combination).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

from rover_driver.app import gain_grid
from rover_driver.app.campaign import BASELINE, load_campaign, open_client, plan, run_campaign
from rover_driver.cli.output import ProgressBar
from rover_driver.console import INTERRUPTED_EXIT, stop_requests
from rover_driver.errors import RoverError, UsageError

HELP = "run a gain grid over scenarios and seeds on a Dask cluster; resumable"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="the campaign file (TOML)")
    parser.add_argument(
        "-o", "--output", type=Path, default=Path("campaign"), help="results directory"
    )
    parser.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:8786)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="embedded cluster: worker processes (default: cores)",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw the mean RMS error")
    parser.add_argument(
        "--top", type=int, default=5, metavar="N", help="print this many best combinations"
    )


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UsageError(f"--workers {args.workers}: must be 1..256")
    if args.scheduler and args.workers is not None:
        raise UsageError("--workers is for the embedded cluster; not with --scheduler")
    campaign = load_campaign(args.file)
    tasks = plan(campaign)
    rovers = sum(len(task.rows) for task in tasks)
    bar = ProgressBar()
    started = time.perf_counter()

    def progress(done: int, total: int) -> None:
        bar.fraction(done / total, f"{done}/{total} tasks")

    stopped = threading.Event()
    # SIGINT/SIGTERM/SIGHUP only set a flag that the loop takes: a KeyboardInterrupt raised
    # inside Dask's client could leave it holding a lock and the close waiting for ever
    with stop_requests(stopped.set), open_client(args.scheduler, args.workers) as client:
        result = run_campaign(campaign, args.output, client, on_done=progress, stop=stopped.is_set)
    bar.finish()
    if result.stopped:  # the cluster is closed: say what is kept
        kept = len(list((args.output / "tasks").glob("*.csv")))
        print(
            f"interrupted: {kept} of {len(tasks)} tasks are kept in {args.output}; run the "
            "campaign again to resume",
            file=sys.stderr,
        )
        return INTERRUPTED_EXIT
    wall_s = time.perf_counter() - started
    if result.failed:
        for key, error in sorted(result.failed.items()):
            print(f"task {key} failed after {campaign.retries} retries: {error}")
        raise RoverError(
            f"{len(result.failed)} of {result.tasks} tasks failed (the others are kept in "
            f"{args.output}: run the campaign again to retry only the failed ones)"
        )
    names = list(campaign.grid)
    print(
        f"{len(campaign.scenarios)} scenarios × {rovers // len(campaign.scenarios)} rovers "
        f"({math.prod(len(v) for v in campaign.grid.values())} combinations × "
        f"{campaign.seeds} seeds): {result.tasks} tasks, {result.run} run now, "
        f"{result.tasks - result.run} from {args.output}; {wall_s:.1f} s"
    )
    print(f"results: {args.output / 'campaign.csv'}, {args.output / 'robustness.csv'}")
    scenarios = len(campaign.scenarios)
    print("most robust (worst RMS error over every scenario and seed; against the config's")
    print(f"gains, the scenarios won / tied / lost of {scenarios}):")
    for row in [r for r in result.robust if r["combination"] != BASELINE][: max(args.top, 1)]:
        print(f"  {_line(row, names)}")
    baseline = next(r for r in result.robust if r["combination"] == BASELINE)
    print(f"baseline, the config's gains: {_line(baseline, names)}")
    print("best (mean RMS error over every scenario and seed):")
    for values, rms in gain_grid.best(result.rows, names, args.top):
        print("  " + ", ".join(f"{k} = {v:g}" for k, v in values.items()) + f": {rms:.6g} m")
    if args.plot is not None:
        gain_grid.plot(args.plot, campaign.grid, result.rows, "rover-driver campaign")
        print(f"plot written to {args.plot}")
    return 0


def _line(row: dict[str, Any], names: list[str]) -> str:
    gains = ", ".join(f"{name} = {row[name]:g}" for name in names)
    return (
        f"{gains}: worst {row['worst_rms_m']:.6g} m ({row['worst_scenario']}), mean "
        f"{row['mean_rms_m']:.6g} m, {row['wins']} / {row['ties']} / {row['losses']}"
    )
