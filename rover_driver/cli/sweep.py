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
import csv
import itertools
import math
from pathlib import Path

import numpy as np

from rover_driver.app.config import load_config
from rover_driver.app.trajectory_catalog import build_trajectory, resolve_duration_s
from rover_driver.cli.output import ProgressBar, add_config_argument, config_path
from rover_driver.control.batch import BatchDisturbance, BatchGains, simulate_batch
from rover_driver.control.trajectories import Trajectory, start_off_path
from rover_driver.errors import UsageError

HELP = "run a grid of gains on the simulated rover at once; CSV, best combinations, heat map"

GRID_NAMES = {
    "k1": "k1",
    "k2": "k2",
    "k3": "k3",
    "eta3": "eta3",
    "eta": "eta3",
    "boundary_layer_rad": "boundary_layer_rad",
    "phi": "boundary_layer_rad",
    "bandwidth_R": "bandwidth_R",
    "R": "bandwidth_R",
}
DISTURBANCES = ("v_bias_mps", "omega_bias_radps", "v_noise_std_mps", "omega_noise_std_radps")
#: disturbances that are one number for every rover (BatchDisturbance's scalar fields)
SCENARIO_DISTURBANCES = (
    "omega_sine_amplitude_radps",
    "omega_sine_frequency_radps",
    "pose_noise_xy_m",
    "pose_noise_theta_rad",
)
CHUNK = 5000  # rovers per vectorised pass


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
        default=0.0,
        metavar="S",
        help="count the RMS and max errors from S seconds on (the start left out)",
    )
    parser.add_argument("--seeds", type=int, default=1, help="noise seeds per combination")
    parser.add_argument("--shard", default="0/1", metavar="I/N", help="this shard of N")
    parser.add_argument("--duration", type=float, metavar="S", help="[trajectory] duration_s")
    parser.add_argument("--rate", type=float, metavar="HZ", help="[service] rate_hz")
    parser.add_argument("-o", "--output", type=Path, default=Path("sweep.csv"), help="CSV file")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw the mean RMS error")
    parser.add_argument("--top", type=int, default=5, help="print this many best combinations")


def parse_grid(specs: list[str]) -> dict[str, np.ndarray]:
    grid: dict[str, np.ndarray] = {}
    for spec in specs:
        name, _, values = spec.partition("=")
        field = GRID_NAMES.get(name.strip())
        parts = values.split(":")
        if field is None:
            raise UsageError(f"--grid {spec!r}: unknown gain; use one of {', '.join(GRID_NAMES)}")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except (IndexError, ValueError) as exc:
            raise UsageError(f"--grid {spec!r}: expected NAME=START:STOP:COUNT") from exc
        if not (math.isfinite(start) and math.isfinite(stop) and 1 <= count <= 10_000):
            raise UsageError(f"--grid {spec!r}: finite bounds and 1..10000 values")
        if min(start, stop) <= 0.0 and field != "eta3":
            raise UsageError(f"--grid {spec!r}: {field} must be > 0")
        grid[field] = np.linspace(start, stop, count)
    if not grid:
        raise UsageError("give at least one --grid NAME=START:STOP:COUNT")
    return grid


def parse_shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(p) for p in text.split("/"))
    except ValueError as exc:
        raise UsageError(f"--shard {text!r}: expected I/N") from exc
    if not (count >= 1 and 0 <= index < count):
        raise UsageError(f"--shard {text!r}: need 0 <= I < N")
    return index, count


def parse_disturbances(items: list[str]) -> dict[str, float]:
    """``--disturbance KEY=VALUE`` items → every disturbance's value (0 where not given)."""
    values = dict.fromkeys((*DISTURBANCES, *SCENARIO_DISTURBANCES), 0.0)
    values["omega_sine_frequency_radps"] = 1.0
    for item in items:
        key, _, text = item.partition("=")
        if key not in values:
            raise UsageError(f"--disturbance {item!r}: use one of {', '.join(values)}")
        try:
            number = float(text)
        except ValueError:
            raise UsageError(f"--disturbance {item!r}: {text!r} is not a number") from None
        if not (math.isfinite(number) and abs(number) <= 10.0):
            raise UsageError(f"--disturbance {item!r}: must be a finite number within ±10")
        if ("_std_" in key or key.startswith("pose_noise")) and number < 0.0:
            raise UsageError(f"--disturbance {item!r}: a standard deviation is >= 0")
        values[key] = number
    return values


def parse_start_offset(
    text: str | None, trajectory: Trajectory
) -> tuple[float, float, float] | None:
    """``--start-offset M[,RAD]`` → the start pose: M metres to the left of the path's start
    (its heading's normal), the heading RAD off the path's; None when not given."""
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
    return start_off_path(trajectory, offset_m, turn_rad)


def combinations(
    grid: dict[str, np.ndarray], shard: tuple[int, int]
) -> list[tuple[int, dict[str, float]]]:
    """(index, values) of every grid point in this shard, in a fixed order."""
    names = list(grid)
    points = itertools.product(*(grid[name] for name in names))
    index, count = shard
    return [
        (i, dict(zip(names, map(float, point), strict=True)))
        for i, point in enumerate(points)
        if i % count == index
    ]


def run(args: argparse.Namespace) -> int:
    overrides = []
    if args.duration is not None:
        overrides.append(f"trajectory.duration_s={args.duration!r}")
    if args.rate is not None:
        overrides.append(f"service.rate_hz={args.rate!r}")
    config = load_config(config_path(args), overrides)
    grid = parse_grid(args.grid)
    shard = parse_shard(args.shard)
    if not 1 <= args.seeds <= 1000:
        raise UsageError(f"--seeds {args.seeds}: must be 1..1000")
    disturbance_values = parse_disturbances(args.disturbance)
    if not (math.isfinite(args.score_after) and args.score_after >= 0.0):
        raise UsageError(f"--score-after {args.score_after}: must be >= 0")
    periods = args.pose_latency * config.service.rate_hz
    if not (0.0 <= args.pose_latency <= 1.0 and abs(periods - round(periods)) < 1e-6):
        raise UsageError(
            f"--pose-latency {args.pose_latency}: a whole number of periods "
            f"(1/{config.service.rate_hz:g} s) from 0 to 1 s"
        )
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    offset_start = parse_start_offset(args.start_offset, trajectory)
    duration_s = resolve_duration_s(config.trajectory.duration_s, trajectory)
    points = combinations(grid, shard)
    rows = [(i, values, seed) for i, values in points for seed in range(args.seeds)]
    if not rows:  # more shards than grid points: this one has nothing to do
        _write_csv(args.output, [], list(grid))
        total = math.prod(len(values) for values in grid.values())
        print(f"shard {shard[0]}/{shard[1]}: no combinations (the grid has {total}); {args.output}")
        return 0
    results: list[dict[str, float]] = []
    bar = ProgressBar()
    start_pose = config.simulator.start_pose()
    start = offset_start or (start_pose.x, start_pose.y, start_pose.theta)
    for begin in range(0, len(rows), CHUNK):
        chunk = rows[begin : begin + CHUNK]
        gains = BatchGains.uniform(config.controller, len(chunk))
        for field in grid:
            setattr(gains, field, np.array([values[field] for _, values, _ in chunk]))
        n = len(chunk)
        disturbance = BatchDisturbance(
            np.full(n, disturbance_values["v_bias_mps"]),
            np.full(n, disturbance_values["omega_bias_radps"]),
            np.full(n, disturbance_values["v_noise_std_mps"]),
            np.full(n, disturbance_values["omega_noise_std_radps"]),
            np.array([seed for _, _, seed in chunk], dtype=np.int64),
            **{key: disturbance_values[key] for key in SCENARIO_DISTURBANCES},
        )
        batch = simulate_batch(
            trajectory,
            duration_s,
            config.service.rate_hz,
            gains,
            config.vehicle,
            start=start,
            disturbance=disturbance,
            score_after_s=args.score_after,
            pose_latency_s=args.pose_latency,
        )
        for j, (i, values, seed) in enumerate(chunk):
            results.append(
                {
                    "combination": i,
                    **values,
                    "seed": seed,
                    "rms_error_m": float(batch.rms_error_m[j]),
                    "max_error_m": float(batch.max_error_m[j]),
                    "final_error_m": float(batch.final_error_m[j]),
                    "max_abs_omega_radps": float(batch.max_abs_omega_radps[j]),
                    "saturated_s": float(batch.saturated_s[j]),
                }
            )
        bar.fraction((begin + n) / len(rows), f"{begin + n}/{len(rows)} rovers")
    bar.finish()
    _write_csv(args.output, results, list(grid))
    best = _best(results, list(grid), args.top)
    print(
        f"{len(points)} combinations × {args.seeds} seeds on {config.trajectory.name} "
        f"({duration_s:g} s at {config.service.rate_hz:g} Hz), shard {shard[0]}/{shard[1]}: "
        f"{args.output}"
    )
    print("best (mean RMS error over the seeds):")
    for values, rms in best:
        print("  " + ", ".join(f"{k} = {v:g}" for k, v in values.items()) + f": {rms:.6g} m")
    if args.plot is not None:
        _plot(args.plot, grid, results)
        print(f"plot written to {args.plot}")
    return 0


RESULT_COLUMNS = (
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "max_abs_omega_radps",
    "saturated_s",
)


def _write_csv(path: Path, results: list[dict[str, float]], names: list[str]) -> None:
    fieldnames = ["combination", *names, "seed", *RESULT_COLUMNS]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = path.open("w", newline="", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"-o {path}: cannot write the CSV: {exc}") from exc
    with handle:
        writer = csv.DictWriter(handle, fieldnames=fieldnames)
        writer.writeheader()
        writer.writerows(results)


def _means(results: list[dict[str, float]], names: list[str]) -> dict[tuple[float, ...], float]:
    totals: dict[tuple[float, ...], list[float]] = {}
    for row in results:
        totals.setdefault(tuple(row[n] for n in names), []).append(row["rms_error_m"])
    return {key: float(np.mean(values)) for key, values in totals.items()}


def _best(
    results: list[dict[str, float]], names: list[str], top: int
) -> list[tuple[dict[str, float], float]]:
    means = _means(results, names)
    ranked = sorted(means.items(), key=lambda item: item[1])[: max(top, 1)]
    return [(dict(zip(names, key, strict=True)), rms) for key, rms in ranked]


def _plot(path: Path, grid: dict[str, np.ndarray], results: list[dict[str, float]]) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = list(grid)
    means = _means(results, names)
    fig, ax = plt.subplots(figsize=(8, 6), constrained_layout=True)
    if len(names) >= 2:
        a, b = names[0], names[1]
        image = np.full((len(grid[b]), len(grid[a])), np.nan)
        for key, rms in means.items():
            i = int(np.argmin(np.abs(grid[a] - key[0])))
            j = int(np.argmin(np.abs(grid[b] - key[1])))
            image[j, i] = rms if math.isnan(image[j, i]) else min(image[j, i], rms)
        mesh = ax.pcolormesh(grid[a], grid[b], image, shading="nearest")
        fig.colorbar(mesh, ax=ax, label="mean RMS position error (m)")
        ax.set(xlabel=a, ylabel=b)
    else:
        keys = sorted(means)
        ax.plot([k[0] for k in keys], [means[k] for k in keys], "o-")
        ax.set(xlabel=names[0], ylabel="mean RMS position error (m)")
    ax.set_title("rover-driver sweep")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
