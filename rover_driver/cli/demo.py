"""``rover-driver demo``: the paper's aperiodic case (section 5.1), summary and figure.

The paper's trajectory (x_d = t, y_d = sin(0.5 x_d) + 0.5 x_d + 1), gains
(k1 = k2 = 0.30, k3 = 3.0, η3 = 0.50, φ = 0.10, R = 100), start pose [0 0 0] and heading
law (``paper`` mode), simulated offline for 20 s at 1 kHz; the four-panel figure is written
to ``logs/``.
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from rover_driver.cli.simulate import describe, print_summary, setup_from_config
from rover_driver.config import load_config
from rover_driver.plotting import plot_tracking
from rover_driver.simulation import simulate
from rover_driver.tracking import summarize

HELP = "reproduce the paper's aperiodic example: print the summary and write the figure to logs/"

DEMO_OVERRIDES = (
    "trajectory.name=paper_aperiodic",
    "trajectory.duration_s=20.0",
    "controller.mode=paper",
    "service.rate_hz=1000.0",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--output-dir",
        type=Path,
        default=Path("logs"),
        help="where the figure goes (default: logs)",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    config = load_config(None, DEMO_OVERRIDES)
    setup = setup_from_config(config, vehicle_limits=False)
    trace = simulate(setup)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    plot_path = args.output_dir / f"demo-{stamp}.png"
    heading = "rover-driver demo: the paper's aperiodic case, " + describe(config, setup)
    print_summary(summarize(trace), as_json=args.json, heading=heading)
    plot_tracking(trace, plot_path, title=heading)
    if not args.json:
        print(f"figure written to {plot_path}")
    return 0
