"""``rover-driver simulate``: the controller against the exact kinematic plant, offline."""

from __future__ import annotations

import argparse
from pathlib import Path

from rover_driver.app.config import Config
from rover_driver.app.plotting import plot_tracking
from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.app.trajectory_catalog import (
    TRAJECTORY_KINDS,
    build_trajectory,
    resolve_duration_s,
)
from rover_driver.cli.output import add_config_argument, config_from_args, print_summary
from rover_driver.control.double_loop import HeadingMode
from rover_driver.control.kinematics import VehicleParams
from rover_driver.tracking import summarize
from rover_driver.types import Pose2D

HELP = "run the controller against the simulated rover offline and print a tracking summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(
        parser, required=False, help="TOML config file (default: built-in defaults)"
    )
    parser.add_argument(
        "--trajectory",
        choices=tuple(TRAJECTORY_KINDS),
        metavar="NAME",
        help="trajectory name ([trajectory] name): %(choices)s",
    )
    parser.add_argument(
        "--mode",
        choices=tuple(m.value for m in HeadingMode),
        help="heading mode ([controller] mode)",
    )
    parser.add_argument("--duration", type=float, metavar="S", help="run length in seconds")
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate ([service] rate_hz)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config key, e.g. --set controller.k3=5 (repeatable)",
    )
    parser.add_argument(
        "--limits",
        choices=("none", "vehicle"),
        default="none",
        help="none: the paper's ideal unicycle (default); vehicle: apply the [vehicle] limits",
    )
    parser.add_argument("--plot", type=Path, metavar="PATH", help="write the four-panel PNG here")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def setup_from_config(config: Config, *, vehicle_limits: bool) -> SimulationSetup:
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    start = config.simulator
    vehicle = config.vehicle
    return SimulationSetup(
        trajectory=trajectory,
        duration_s=resolve_duration_s(config.trajectory.duration_s, trajectory),
        rate_hz=config.service.rate_hz,
        controller=config.controller,
        vehicle=vehicle
        if vehicle_limits
        else VehicleParams.unlimited(vehicle.wheel_radius_m, vehicle.track_width_m),
        initial_pose=Pose2D(0.0, start.initial_x_m, start.initial_y_m, start.initial_theta_rad),
    )


def describe(config: Config, setup: SimulationSetup) -> str:
    return (
        f"trajectory {config.trajectory.name}, mode {config.controller.mode}, "
        f"{setup.duration_s:g} s at {setup.rate_hz:g} Hz"
    )


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    setup = setup_from_config(config, vehicle_limits=args.limits == "vehicle")
    trace = simulate(setup)
    summary = summarize(trace)
    print_summary(summary, as_json=args.json, heading=describe(config, setup))
    if args.plot is not None:
        vehicle = config.vehicle
        limits = (vehicle.max_speed_mps, vehicle.max_yaw_rate_radps)
        plot_tracking(
            trace,
            args.plot,
            title=describe(config, setup),
            limits=limits if args.limits == "vehicle" else None,
        )
        if not args.json:
            print(f"plot written to {args.plot}")
    return 0
