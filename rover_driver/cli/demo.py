"""``rover-driver demo``: the whole stack on the paper's aperiodic trajectory.

The service drives the simulated rover on an in-process virtual CAN bus through the CAN
link, in lock-step (``--realtime``: at wall-clock speed), for 20 s at 100 Hz with the
paper's gains; prints the tracking summary and the loop figures and writes the run's MCAP
log and its four-panel figure (the same name, ``.png``) to ``logs/``. ``--live`` runs it at
wall-clock speed, to watch. The config is ``configs/sim-can.toml`` built
in, so the demo works from any directory. SIGINT (Ctrl-C), SIGTERM and SIGHUP stop it as
they stop ``run``: zero setpoints, the log closed, the summary of the part it drove.
"""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from pathlib import Path

from rover_driver.app.config import load_config
from rover_driver.app.plotting import plot_tracking
from rover_driver.app.stack import build_stack
from rover_driver.cli.output import (
    ProgressBar,
    StatusPrinter,
    add_live_arguments,
    live_view_from_args,
    print_run_result,
)
from rover_driver.console import stop_requests
from rover_driver.extras import need
from rover_driver.service import ExitReason

HELP = "the whole stack on the paper's trajectory: simulated rover on virtual CAN, summary, figure"

#: the demo's config: configs/sim-can.toml, in lock-step
DEMO_OVERRIDES = (
    "link.kind=can",
    'link.can.interface="virtual"',
    'link.can.channel="rover-driver-demo"',
    "simulator.in_process=true",
    "service.clock=lockstep",
    "service.rate_hz=100.0",
    "trajectory.name=paper_aperiodic",
    "trajectory.duration_s=20.0",
    "vehicle.max_speed_mps=2.0",
    "vehicle.max_yaw_rate_radps=3.0",
    "vehicle.max_wheel_speed_radps=30.0",
    "vehicle.max_accel_mps2=2.0",
    "vehicle.max_decel_mps2=3.0",
    "vehicle.max_yaw_accel_radps2=10.0",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run at wall-clock speed instead of lock-step (--live implies it)",
    )
    parser.add_argument(
        "--output-dir",
        type=Path,
        metavar="DIR",
        default=Path("logs"),
        help="where the figure goes (default: logs)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_live_arguments(parser)


def run(args: argparse.Namespace) -> int:
    need("matplotlib", "plot", "the demo's figure")  # said before the run, not after it
    overrides = [*DEMO_OVERRIDES, f"recording.directory={json.dumps(str(args.output_dir))}"]
    # a live view of a lock-step run is over in a second: --live implies --realtime
    realtime = args.realtime or args.live is not None
    if realtime:
        overrides.append("service.clock=realtime")
    config = load_config(None, overrides)
    progress = StatusPrinter() if realtime else ProgressBar()
    try:
        live = live_view_from_args(args)
        with build_stack(config, on_status=progress, keep_trace=True, live=live) as stack:
            stack.service.status_interval_s = 1.0 if realtime else 0.25
            with stop_requests(stack.service.request_stop):  # Ctrl-C stops it as it does run
                result = stack.service.run()
        if isinstance(progress, ProgressBar) and result.reason is ExitReason.FINISHED:
            duration = stack.duration_s  # the last status came a little before the end
            progress.fraction(1.0, f"t {duration:5.1f}/{duration:g} s")
    finally:
        if isinstance(progress, ProgressBar):
            progress.finish()
    mode = "real time" if realtime else "lock-step"
    heading = (
        "rover-driver demo: the paper's aperiodic trajectory, simulated rover on virtual CAN, "
        f"{stack.duration_s:g} s at {config.service.rate_hz:g} Hz in {mode}, "
        f"{config.controller.mode} mode"
    )
    figure_path = None
    if result.trace is not None:  # the figure is named after the run's log: one stem
        log_path = stack.log_path
        if log_path is None:
            log_path = args.output_dir / f"demo-{datetime.now(UTC):%Y%m%dT%H%M%SZ}.mcap"
        limits = (config.vehicle.max_speed_mps, config.vehicle.max_yaw_rate_radps)
        figure_path = plot_tracking(
            result.trace, log_path.with_suffix(".png"), title=heading, limits=limits
        )
    print_run_result(
        result,
        as_json=args.json,
        heading=heading,
        log_path=stack.log_path,
        figure_path=figure_path,
    )
    return int(result.reason)
