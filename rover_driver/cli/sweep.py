"""``rover-driver sweep``: evaluate a grid of gains (and disturbance seeds) at once.

Every combination of the ``--grid`` values runs on the config's trajectory, vehicle and
start pose with the vectorised simulator (:mod:`rover_driver.control.batch`), ``--seeds``
times with different disturbance noise. One CSV row per combination and seed; the best
combinations (lowest mean RMS error over the seeds) are printed; ``--plot`` draws the
mean RMS error over a one- or two-parameter grid. ``--shard i/n`` evaluates only the
combinations whose index is i modulo n, so n machines (or Ray/Dask/batch-scheduler tasks)
running shards 0..n−1 cover the grid exactly once; concatenate their CSVs.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from rover_driver.app import gain_grid
from rover_driver.app.config import load_config
from rover_driver.app.gain_grid import Scenario, combinations, parse_grid
from rover_driver.app.trajectory_catalog import build_trajectory, resolve_duration_s
from rover_driver.cli.output import ProgressBar, add_config_argument, config_layers, config_path
from rover_driver.control.drivetrain import DrivetrainParams
from rover_driver.control.trajectories import Trajectory, start_off_path
from rover_driver.errors import UsageError

HELP = "run a grid of gains on the simulated rover at once; CSV, best combinations, heat map"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser, required=False, help="TOML config (trajectory, vehicle, gains)")
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="NAME=START:STOP:COUNT",
        help="a gain and its values (inclusive, evenly spaced), e.g. k3=1:10:10; repeatable",
    )
    parser.add_argument(
        "--disturbance",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="v_bias_mps, omega_bias_radps, v_noise_std_mps, omega_noise_std_radps, "
        "omega_sine_amplitude_radps, omega_sine_frequency_radps (a heading disturbance "
        "A·sin(f·t)), pose_noise_xy_m or pose_noise_theta_rad (noise on the measured pose)",
    )
    parser.add_argument(
        "--drivetrain",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="the rover's drivetrain, which the controller is not told: time_constant_s, "
        "dead_time_s, accel_mps2, yaw_accel_radps2, speed_gain, turn_gain (docs/controller.md, "
        "robustness envelope)",
    )
    parser.add_argument(
        "--pose-latency",
        type=float,
        default=0.0,
        metavar="S",
        help="each pose reaches the controller S seconds late (whole periods; the "
        "controller is told, as [service] pose_latency_s tells it)",
    )
    parser.add_argument(
        "--start-offset",
        metavar="M[,RAD]",
        help="start M metres left of the path's start (negative: right), the heading RAD "
        "off the path's, instead of the config's start pose",
    )
    parser.add_argument(
        "--score-after",
        type=float,
        metavar="S",
        help="count the RMS and max errors from S seconds on (default: the suite's scored "
        f"window, from {SCORED_FROM_S:g} s, or half the duration if that is shorter; 0: all)",
    )
    parser.add_argument(
        "--seeds", type=int, default=1, metavar="N", help="noise seeds per combination"
    )
    parser.add_argument("--shard", default="0/1", metavar="I/N", help="this shard of N")
    parser.add_argument("--duration", type=float, metavar="S", help="[trajectory] duration_s")
    parser.add_argument("--rate", type=float, metavar="HZ", help="[service] rate_hz")
    parser.add_argument("-o", "--output", type=Path, default=Path("sweep.csv"), help="CSV file")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw the mean RMS error")
    parser.add_argument(
        "--top", type=int, default=5, metavar="N", help="print this many best combinations"
    )


def parse_shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(p) for p in text.split("/"))
    except ValueError as exc:
        raise UsageError(f"--shard {text!r}: expected I/N") from exc
    if not (count >= 1 and 0 <= index < count):
        raise UsageError(f"--shard {text!r}: need 0 <= I < N")
    return index, count


def parse_numbers(items: list[str], option: str) -> list[tuple[str, float, str]]:
    """``KEY=VALUE`` items of ``option`` → (key, number, the item as given)."""
    parsed = []
    for item in items:
        key, _, text = item.partition("=")
        try:
            number = float(text)
        except ValueError:
            raise UsageError(f"{option} {item!r}: {text!r} is not a number") from None
        parsed.append((key.strip(), number, item))
    return parsed


def parse_disturbances(items: list[str]) -> dict[str, float]:
    """``--disturbance KEY=VALUE`` items → the disturbances given."""
    values: dict[str, float] = {}
    for key, number, item in parse_numbers(items, "--disturbance"):
        gain_grid.check_disturbance(key, number, f"--disturbance {item!r}")
        values[key] = number
    return values


def parse_drivetrain(items: list[str]) -> DrivetrainParams:
    """``--drivetrain KEY=VALUE`` items → the drivetrain (the rest ideal)."""
    table = {key: number for key, number, _ in parse_numbers(items, "--drivetrain")}
    return gain_grid.parse_drivetrain(table, "--drivetrain")


def parse_offset(text: str | None) -> tuple[float, float] | None:
    """``--start-offset M[,RAD]`` → (metres left of the path's start, heading offset)."""
    if text is None:
        return None
    try:
        parts = [float(p) for p in text.split(",")]
    except ValueError:
        raise UsageError(f"--start-offset {text!r}: expected M or M,RAD") from None
    if not (1 <= len(parts) <= 2 and all(math.isfinite(p) for p in parts)):
        raise UsageError(f"--start-offset {text!r}: expected M or M,RAD (finite numbers)")
    offset_m, turn_rad = parts[0], parts[1] if len(parts) == 2 else 0.0
    if abs(offset_m) > 1000.0 or abs(turn_rad) > math.pi:
        raise UsageError(f"--start-offset {text!r}: within ±1000 m and ±π rad")
    return offset_m, turn_rad


def parse_start_offset(
    text: str | None, trajectory: Trajectory
) -> tuple[float, float, float] | None:
    """``--start-offset M[,RAD]`` → the start pose: M metres to the left of the path's start
    (its heading's normal), the heading RAD off the path's; None when not given."""
    offset = parse_offset(text)
    return None if offset is None else start_off_path(trajectory, *offset)


#: the tracking suite's scored window starts here (s): the start transient left out, so a
#: heat map shows the gains' tracking, not how fast they close the start's gap
SCORED_FROM_S = 10.0


def run(args: argparse.Namespace) -> int:
    overrides = []
    if args.duration is not None:
        overrides.append(f"trajectory.duration_s={args.duration!r}")
    if args.rate is not None:
        overrides.append(f"service.rate_hz={args.rate!r}")
    config = load_config(config_path(args), overrides, layers=config_layers(args))
    grid = parse_grid(args.grid)
    shard = parse_shard(args.shard)
    if not 1 <= args.seeds <= 1000:
        raise UsageError(f"--seeds {args.seeds}: must be 1..1000")
    disturbance_values = parse_disturbances(args.disturbance)
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    duration_s = resolve_duration_s(config.trajectory.duration_s, trajectory)
    score_after = args.score_after
    if score_after is None:
        score_after = min(SCORED_FROM_S, 0.5 * duration_s)
    if not (math.isfinite(score_after) and score_after >= 0.0):
        raise UsageError(f"--score-after {score_after}: must be >= 0")
    scenario = Scenario(
        "command line",
        pose_latency_s=args.pose_latency,
        start_offset=parse_offset(args.start_offset),
        score_after_s=score_after,
        disturbance=disturbance_values,
        drivetrain=parse_drivetrain(args.drivetrain),
    )
    periods = args.pose_latency * config.service.rate_hz
    if not (0.0 <= args.pose_latency <= 1.0 and abs(periods - round(periods)) < 1e-6):
        raise UsageError(
            f"--pose-latency {args.pose_latency}: a whole number of periods "
            f"(1/{config.service.rate_hz:g} s) from 0 to 1 s"
        )
    gain_grid.refuse_too_many_runs(  # a shard runs 1/n of the grid
        grid, args.seeds, gain_grid.MAX_RUNS * shard[1], "--grid", "fewer values, or --shard"
    )
    points = combinations(grid, shard)
    rows = [(i, values, seed) for i, values in points for seed in range(args.seeds)]
    names = list(grid)
    if not rows:  # more shards than grid points: this one has nothing to do
        gain_grid.write_csv(args.output, [], names)
        total = math.prod(len(values) for values in grid.values())
        print(f"shard {shard[0]}/{shard[1]}: no combinations (the grid has {total}); {args.output}")
        return 0
    results: list[dict[str, float]] = []
    bar = ProgressBar()
    for begin in range(0, len(rows), gain_grid.CHUNK):
        chunk = rows[begin : begin + gain_grid.CHUNK]
        results += gain_grid.evaluate(config, scenario, chunk)
        bar.fraction(len(results) / len(rows), f"{len(results)}/{len(rows)} rovers")
    bar.finish()
    gain_grid.write_csv(args.output, results, names)
    print(
        f"{len(points)} combinations × {args.seeds} seeds on {config.trajectory.name} "
        f"({duration_s:g} s at {config.service.rate_hz:g} Hz, scored from {score_after:g} s), "
        f"shard {shard[0]}/{shard[1]}: {args.output}"
    )
    print("best (mean RMS error over the seeds):")
    for values, rms in gain_grid.best(results, names, args.top):
        print("  " + ", ".join(f"{k} = {v:g}" for k, v in values.items()) + f": {rms:.6g} m")
    if args.plot is not None:
        configured = {
            n: float(getattr(config.controller, n)) for n in names if hasattr(config.controller, n)
        }
        title = f"rover-driver sweep: mean RMS error from {score_after:g} s on"
        gain_grid.plot(args.plot, grid, results, title, configured=configured)
        print(f"plot written to {args.plot}")
    return 0
