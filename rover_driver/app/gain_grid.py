"""A grid of gains on one scenario, evaluated with the vectorised simulator.

What ``rover-driver sweep`` and each task of ``rover-driver campaign`` compute: for rows of
(combination index, gain values, seed), the batch simulator
(:mod:`rover_driver.control.batch`) runs the config's trajectory, vehicle and start pose
under one :class:`Scenario` (loop rate, pose latency, start offset, disturbances) in
passes of :data:`CHUNK` rovers, one result row per input row. Also the tables both make of
the rows: the CSV, the best combinations (mean RMS over the seeds) and the heat map.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rover_driver.app.config import Config
from rover_driver.app.trajectory_catalog import build_trajectory, resolve_duration_s
from rover_driver.control.batch import BatchDisturbance, BatchGains, simulate_batch
from rover_driver.control.drivetrain import DrivetrainParams
from rover_driver.control.trajectories import start_off_path
from rover_driver.errors import ConfigError, UsageError
from rover_driver.extras import need
from rover_driver.params import parse_section

#: gain names a grid may use (short aliases too) → BatchGains' field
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
#: disturbances with one value per rover (BatchDisturbance's array fields)
DISTURBANCES = ("v_bias_mps", "omega_bias_radps", "v_noise_std_mps", "omega_noise_std_radps")
#: disturbances that are one number for every rover (BatchDisturbance's scalar fields)
SCENARIO_DISTURBANCES = (
    "omega_sine_amplitude_radps",
    "omega_sine_frequency_radps",
    "pose_noise_xy_m",
    "pose_noise_theta_rad",
)
CHUNK = 5000  # rovers per vectorised pass
RESULT_COLUMNS = (
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "max_abs_omega_radps",
    "saturated_s",
)
#: one input row: (combination index, gain values by BatchGains field, seed)
Row = tuple[int, dict[str, float], int]


@dataclass(frozen=True)
class Scenario:
    """The conditions a grid runs under (the config's own where a field is None/empty)."""

    name: str = "nominal"
    rate_hz: float | None = None
    pose_latency_s: float = 0.0
    #: metres to the left of the path's start (negative: right), heading offset (rad)
    start_offset: tuple[float, float] | None = None
    score_after_s: float = 0.0
    disturbance: Mapping[str, float] = field(default_factory=dict)
    #: the rover's drivetrain, which the controller is not told (the envelope's knobs)
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams)

    def disturbance_values(self) -> dict[str, float]:
        """Every disturbance's value: the scenario's, else 0 (the sine's frequency 1)."""
        values = dict.fromkeys((*DISTURBANCES, *SCENARIO_DISTURBANCES), 0.0)
        values["omega_sine_frequency_radps"] = 1.0
        values.update(self.disturbance)
        return values


def check_disturbance(key: str, value: float, where: str) -> None:
    """UsageError naming ``where`` for an unknown key or a value out of range."""
    known = (*DISTURBANCES, *SCENARIO_DISTURBANCES)
    if key not in known:
        raise UsageError(f"{where}: unknown disturbance {key!r}; use one of {', '.join(known)}")
    if not (math.isfinite(value) and abs(value) <= 10.0):
        raise UsageError(f"{where}: {key} must be a finite number within ±10")
    if ("_std_" in key or key.startswith("pose_noise")) and value < 0.0:
        raise UsageError(f"{where}: {key} is a standard deviation: >= 0")


def parse_drivetrain(table: Mapping[str, Any], where: str) -> DrivetrainParams:
    """A drivetrain from ``KEY = value`` items (DrivetrainParams' fields and ranges):
    UsageError naming ``where``."""
    try:
        return parse_section(DrivetrainParams, table, where, "drivetrain")
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def check_scenario(scenario: Scenario, config: Config, where: str) -> None:
    """The scenario's numbers against the config: UsageError naming ``where``."""
    rate_hz = scenario.rate_hz or config.service.rate_hz
    if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 10_000.0):
        raise UsageError(f"{where}: rate_hz = {rate_hz}: must be within 1..10000")
    periods = scenario.pose_latency_s * rate_hz
    if not (0.0 <= scenario.pose_latency_s <= 1.0 and abs(periods - round(periods)) < 1e-6):
        raise UsageError(
            f"{where}: pose_latency_s = {scenario.pose_latency_s}: a whole number of periods "
            f"(1/{rate_hz:g} s) from 0 to 1 s"
        )
    if not (math.isfinite(scenario.score_after_s) and scenario.score_after_s >= 0.0):
        raise UsageError(f"{where}: score_after_s = {scenario.score_after_s}: must be >= 0")
    if scenario.start_offset is not None:
        offset_m, turn_rad = scenario.start_offset
        finite = math.isfinite(offset_m) and math.isfinite(turn_rad)
        if not (finite and abs(offset_m) <= 1000.0 and abs(turn_rad) <= math.pi):
            raise UsageError(f"{where}: the start offset must be within ±1000 m and ±π rad")
    for key, value in scenario.disturbance.items():
        check_disturbance(key, value, where)


def parse_grid(specs: Sequence[str]) -> dict[str, np.ndarray]:
    """``NAME=START:STOP:COUNT`` items → each gain's evenly spaced values (inclusive)."""
    grid: dict[str, np.ndarray] = {}
    for spec in specs:
        name, _, values = spec.partition("=")
        parts = values.split(":")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except (IndexError, ValueError) as exc:
            raise UsageError(f"--grid {spec!r}: expected NAME=START:STOP:COUNT") from exc
        grid_field, points = grid_axis(name.strip(), start, stop, count, f"--grid {spec!r}")
        grid[grid_field] = points
    if not grid:
        raise UsageError("give at least one --grid NAME=START:STOP:COUNT")
    return grid


def grid_axis(
    name: str, start: float, stop: float, count: int, where: str
) -> tuple[str, np.ndarray]:
    """One gain's field and values from its name and (start, stop, count)."""
    grid_field = GRID_NAMES.get(name)
    if grid_field is None:
        raise UsageError(f"{where}: unknown gain; use one of {', '.join(GRID_NAMES)}")
    if not (math.isfinite(start) and math.isfinite(stop) and 1 <= count <= 10_000):
        raise UsageError(f"{where}: finite bounds and 1..10000 values")
    if min(start, stop) <= 0.0 and grid_field != "eta3":
        raise UsageError(f"{where}: {grid_field} must be > 0")
    return grid_field, np.linspace(start, stop, count)


#: the most runs (grid points × scenarios × seeds) a sweep or campaign takes by default: a
#: run's row is about a kilobyte, so this is about a gigabyte of results
MAX_RUNS = 1_000_000


def refuse_too_many_runs(
    grid: Mapping[str, np.ndarray], per_point: int, limit: int, where: str, fix: str
) -> int:
    """The number of runs (grid points × ``per_point``), or a UsageError before anything is
    allocated when it is more than ``limit`` (3 gains × 10,000 values died of MemoryError)."""
    points = math.prod(len(values) for values in grid.values())
    runs = points * per_point
    if runs > limit:
        sizes = " × ".join(f"{len(v)} {name}" for name, v in grid.items())
        raise UsageError(
            f"{where}: {sizes} × {per_point} (scenarios × seeds) = {runs:,} runs, more than "
            f"{limit:,}: {fix}"
        )
    return runs


def combinations(
    grid: Mapping[str, np.ndarray], shard: tuple[int, int] = (0, 1)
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


def evaluate(config: Config, scenario: Scenario, rows: Sequence[Row]) -> list[dict[str, float]]:
    """One result per row (in order): the combination, its gains, the seed and the figures
    of the batch simulator under ``scenario``."""
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    duration_s = resolve_duration_s(config.trajectory.duration_s, trajectory)
    rate_hz = scenario.rate_hz or config.service.rate_hz
    if scenario.start_offset is not None:
        start = start_off_path(trajectory, *scenario.start_offset)
    else:
        pose = config.simulator.start_pose()
        start = (pose.x, pose.y, pose.theta)
    values = scenario.disturbance_values()
    results: list[dict[str, float]] = []
    for begin in range(0, len(rows), CHUNK):
        chunk = rows[begin : begin + CHUNK]
        n = len(chunk)
        gains = BatchGains.uniform(config.controller, n)
        for name in chunk[0][1] if chunk else ():
            setattr(gains, name, np.array([gains_of[name] for _, gains_of, _ in chunk]))
        disturbance = BatchDisturbance(
            np.full(n, values["v_bias_mps"]),
            np.full(n, values["omega_bias_radps"]),
            np.full(n, values["v_noise_std_mps"]),
            np.full(n, values["omega_noise_std_radps"]),
            np.array([seed for _, _, seed in chunk], dtype=np.int64),
            **{key: values[key] for key in SCENARIO_DISTURBANCES},
        )
        batch = simulate_batch(
            trajectory,
            duration_s,
            rate_hz,
            gains,
            config.vehicle,
            start=start,
            disturbance=disturbance,
            score_after_s=scenario.score_after_s,
            pose_latency_s=scenario.pose_latency_s,
            drivetrain=scenario.drivetrain,
        )
        for j, (i, gains_of, seed) in enumerate(chunk):
            results.append(
                {
                    "combination": i,
                    **gains_of,
                    "seed": seed,
                    "rms_error_m": float(batch.rms_error_m[j]),
                    "max_error_m": float(batch.max_error_m[j]),
                    "final_error_m": float(batch.final_error_m[j]),
                    "max_abs_omega_radps": float(batch.max_abs_omega_radps[j]),
                    "saturated_s": float(batch.saturated_s[j]),
                }
            )
    return results


def write_csv(
    path: Path,
    results: Sequence[Mapping[str, object]],
    names: Sequence[str],
    leading: Sequence[str] = (),
) -> None:
    """The rows as CSV: ``leading`` columns (e.g. the scenario), the combination, the
    gains, the seed, the figures."""
    fieldnames = [*leading, "combination", *names, "seed", *RESULT_COLUMNS]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = path.open("w", newline="", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot write the CSV: {exc}") from exc
    with handle:
        writer = csv.DictWriter(handle, fieldnames=fieldnames)
        writer.writeheader()
        writer.writerows(results)


def mean_rms(
    results: Sequence[Mapping[str, float]], names: Sequence[str]
) -> dict[tuple[float, ...], float]:
    """The mean RMS error of each combination (its gains' values) over its rows."""
    totals: dict[tuple[float, ...], list[float]] = {}
    for row in results:
        totals.setdefault(tuple(row[n] for n in names), []).append(row["rms_error_m"])
    return {key: float(np.mean(values)) for key, values in totals.items()}


def best(
    results: Sequence[Mapping[str, float]], names: Sequence[str], top: int
) -> list[tuple[dict[str, float], float]]:
    """The ``top`` combinations by mean RMS error, best first."""
    ranked = sorted(mean_rms(results, names).items(), key=lambda item: item[1])[: max(top, 1)]
    return [(dict(zip(names, key, strict=True)), rms) for key, rms in ranked]


def plot(
    path: Path,
    grid: Mapping[str, np.ndarray],
    results: Sequence[Mapping[str, float]],
    title: str,
    configured: Mapping[str, float] | None = None,
) -> None:
    """The mean RMS error over a one- or two-gain grid (a line, or a heat map), the best
    cell marked (a star) and the config's gains (``configured``, a cross) where known."""
    matplotlib = need("matplotlib", "plot", "sweep --plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = list(grid)
    means = mean_rms(results, names)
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
        if means:
            best = min(means, key=lambda k: means[k])
            ax.plot(
                [best[0]],
                [best[1]],
                "w*",
                markersize=16,
                markeredgecolor="k",
                label=f"best: {means[best]:.3g} m",
            )
        if configured and a in configured and b in configured:
            ax.plot(
                [configured[a]],
                [configured[b]],
                "rx",
                markersize=12,
                mew=2,
                label="the config's gains",
            )
    else:
        keys = sorted(means)
        ax.plot([k[0] for k in keys], [means[k] for k in keys], "o-")
        ax.set(xlabel=names[0], ylabel="mean RMS position error (m)")
        if keys:
            best = min(keys, key=lambda k: means[k])
            ax.plot(
                [best[0]], [means[best]], "k*", markersize=14, label=f"best: {means[best]:.3g} m"
            )
        if configured and names[0] in configured:
            ax.axvline(configured[names[0]], color="r", linestyle="--", label="the config's gain")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")
    ax.set_title(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
