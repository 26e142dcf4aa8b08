"""The robustness envelope: the default controller on rovers it is *not* told about
(``python -m benchmarks.envelope [--quick] [--campaign] [--plot FILE]``).

Every cell is one trajectory (the paper's aperiodic, the circle, the figure-eight; clean
and with the suite's heading disturbance) behind one drivetrain the driver's config does
not describe (:class:`rover_driver.control.drivetrain.DrivetrainParams`: first-order lag
0–0.3 s, dead time 0–0.1 s, linear acceleration limit 0.3 m/s²–∞, yaw acceleration limit 1 rad/s²–∞,
speed and turn gain 0.8–1.2), or with poses at 5–100 Hz or noisy — one factor at a time
from the ideal rover, then combinations. The driver runs its default config for the
trajectory (the suite's, :mod:`benchmarks.tracking_suite`), Kanayama's law beside it
through the same limiter.

Verdicts, for t > 10 s (the suite's metrics):

* *followable* — Kanayama's RMS stays below ``FOLLOWABLE_M`` (0.2 m): the rover can follow
  the reference. There the default must stay below 0.2 m, and is a *win* (≤ Kanayama, or
  within ``TIE_M``), a *close* (≤ 1.5× Kanayama or within 1 mm) or a *loss*;
* *beyond* — Kanayama does not follow: the reference is beyond the rover, or beyond the
  classical law. There the default either *tracks* (below 0.2 m), *recovers* (above it,
  but following within 0.2 m over the run's last 5 s: it caught up late), or its run ends
  in the divergence failsafe (``row.diverging``): never a *runaway* (none of these).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rover_driver.control.drivetrain import DrivetrainParams

from benchmarks.common import Row, report
from benchmarks.tracking_suite import (
    CellResult,
    Scenario,
    cell_task,
    default_law,
    kanayama_law,
)

FOLLOWABLE_M = 0.2
CLOSE_RATIO = 1.5
CLOSE_M = 1e-3
TIE_M = 1e-4
TRAJECTORIES = ("aperiodic", "circle", "figure_eight")
#: the issue's measured failure: wheel rims behind 0.15 s and a 1 m/s² ramp
ISSUE_CASE = DrivetrainParams(time_constant_s=0.15, accel_mps2=1.0)


@dataclass(frozen=True)
class Condition:
    """One column of the envelope: what the rover does that the config does not say."""

    name: str
    drivetrain: DrivetrainParams = dataclasses.field(default_factory=DrivetrainParams)
    rate_hz: float = 50.0
    pose_rate_hz: float | None = None
    noisy: bool = False


def conditions() -> list[Condition]:
    a = DrivetrainParams
    out = [Condition("ideal")]
    out += [Condition(f"lag {s:g} s", a(time_constant_s=s)) for s in (0.05, 0.1, 0.15, 0.2, 0.3)]
    out += [Condition(f"dead {s:g} s", a(dead_time_s=s)) for s in (0.02, 0.05, 0.1)]
    out += [Condition(f"accel {s:g} m/s²", a(accel_mps2=s)) for s in (0.3, 1.0, 3.0)]
    out += [Condition(f"yaw accel {s:g} rad/s²", a(yaw_accel_radps2=s)) for s in (1.0, 3.0, 10.0)]
    out += [Condition(f"speed ×{g:g}", a(speed_gain=g)) for g in (0.8, 1.2)]
    out += [Condition(f"turn ×{g:g}", a(turn_gain=g)) for g in (0.8, 1.2)]
    out += [Condition(f"poses {r:g} Hz", pose_rate_hz=r) for r in (5.0, 10.0)]
    out += [Condition("100 Hz", rate_hz=100.0), Condition("noisy", noisy=True)]
    out += [
        Condition("lag 0.15 s + accel 1", ISSUE_CASE),
        Condition(
            "lag 0.1 + dead 0.05 + accel 1 + yaw 3",
            a(time_constant_s=0.1, dead_time_s=0.05, accel_mps2=1.0, yaw_accel_radps2=3.0),
        ),
        Condition(
            "lag 0.15 + accel 1, gains 0.8/1.2",
            dataclasses.replace(ISSUE_CASE, speed_gain=0.8, turn_gain=1.2),
        ),
        Condition(
            "lag 0.15 + accel 1, noisy, poses 10 Hz", ISSUE_CASE, pose_rate_hz=10.0, noisy=True
        ),
        Condition(
            "lag 0.3 + dead 0.1 + accel 0.3 + yaw 1",
            a(time_constant_s=0.3, dead_time_s=0.1, accel_mps2=0.3, yaw_accel_radps2=1.0),
        ),
    ]
    return out


def quick_conditions() -> list[Condition]:
    """The test suite's subset: the issue's case, a pure delay, a yaw limit, a lag with a
    dead time and both ramps (the cascade fallback's case), the worst."""
    names = {
        "lag 0.15 s + accel 1",
        "dead 0.1 s",
        "yaw accel 1 rad/s²",
        "lag 0.1 + dead 0.05 + accel 1 + yaw 3",
        "lag 0.3 + dead 0.1 + accel 0.3 + yaw 1",
    }
    return [c for c in conditions() if c.name in names]


def scenario_of(trajectory: str, disturbed: bool, condition: Condition) -> Scenario:
    return Scenario(
        trajectory,
        condition.rate_hz,
        disturbed,
        noisy=condition.noisy,
        drivetrain=None if condition.drivetrain.ideal else condition.drivetrain,
        pose_rate_hz=condition.pose_rate_hz,
    )


@dataclass(frozen=True)
class Cell:
    trajectory: str
    disturbed: bool
    condition: Condition

    @property
    def scenario(self) -> Scenario:
        return scenario_of(self.trajectory, self.disturbed, self.condition)

    @property
    def label(self) -> str:
        return f"{self.trajectory}{', disturbed' if self.disturbed else ''}"


def cells(chosen: Sequence[Condition]) -> list[Cell]:
    return [Cell(t, d, c) for c in chosen for t in TRAJECTORIES for d in (False, True)]


def verdict(ours: CellResult, baseline: CellResult) -> str:
    """win / close / loss where the rover can follow; tracks / failsafe / runaway beyond it
    (the default follows where Kanayama cannot; it stops; it does neither)."""
    if not baseline.rms_m < FOLLOWABLE_M:
        if ours.failsafe:
            return "failsafe"
        if ours.rms_m < FOLLOWABLE_M:
            return "tracks"
        return "recovers" if ours.tail_max_m < FOLLOWABLE_M else "runaway"
    if ours.diverged or ours.failsafe or not ours.rms_m < FOLLOWABLE_M:
        return "loss"
    if ours.rms_m <= baseline.rms_m + TIE_M:
        return "win"
    if ours.rms_m <= CLOSE_RATIO * baseline.rms_m or ours.rms_m <= baseline.rms_m + CLOSE_M:
        return "close"
    return "loss"


def cell_pair(cell: Cell) -> tuple[CellResult, CellResult]:
    """(default, kanayama) on one cell: one task of the envelope as a campaign."""
    scenario = cell.scenario
    return cell_task(scenario, default_law, 0)[1], cell_task(scenario, kanayama_law, 0)[1]


def run_envelope(chosen: Sequence[Cell], client: Any = None) -> list[tuple[CellResult, CellResult]]:
    if client is None:
        return [cell_pair(c) for c in chosen]
    futures = [client.submit(cell_pair, c, retries=2, pure=False) for c in chosen]
    return list(client.gather(futures))


def table(chosen: Sequence[Cell], results: Sequence[tuple[CellResult, CellResult]]) -> str:
    lines = [
        "| condition | trajectory | default RMS (mm) | Kanayama RMS (mm) | verdict |",
        "|---|---|---:|---:|---|",
    ]
    for cell, (ours, base) in zip(chosen, results, strict=True):
        lines.append(
            f"| {cell.condition.name} | {cell.label} | {_mm(ours)} | {_mm(base)} | "
            f"{verdict(ours, base)} |"
        )
    return "\n".join(lines)


def _mm(result: CellResult) -> str:
    if result.failsafe:
        return f"failsafe at {result.failsafe_s:.1f} s"
    if result.diverged:
        return "diverged"
    return f"{result.rms_m * 1000:.1f}"


FOLLOWABLE_VERDICTS = ("win", "close", "loss")
BEYOND_VERDICTS = ("tracks", "recovers", "failsafe", "runaway")


def counts(results: Sequence[tuple[CellResult, CellResult]]) -> dict[str, int]:
    verdicts = [verdict(a, b) for a, b in results]
    return {k: verdicts.count(k) for k in (*FOLLOWABLE_VERDICTS, *BEYOND_VERDICTS)}


def rows(results: Sequence[tuple[CellResult, CellResult]]) -> list[Row]:
    tally = counts(results)
    followable = tally["win"] + tally["close"] + tally["loss"]
    out = [
        Row("envelope", f"followable cells: {k}", tally[k], "cells")
        for k in ("win", "close", "loss")
    ]
    out.append(
        Row(
            "envelope",
            "followable cells where default ≤ Kanayama",
            100.0 * tally["win"] / max(followable, 1),
            "%",
        )
    )
    out += [Row("envelope", f"beyond the rover: {k}", tally[k], "cells") for k in BEYOND_VERDICTS]
    return out


def plot(
    chosen: Sequence[Cell], results: Sequence[tuple[CellResult, CellResult]], path: str
) -> None:
    """The envelope as a picture: one row a condition, one column a trajectory, coloured by
    verdict, each square labelled with the default's RMS / Kanayama's."""
    import matplotlib  # noqa: PLC0415 - the plot extra

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    colours = {
        "win": "#2e7d32",
        "close": "#9ccc65",
        "loss": "#c62828",
        "tracks": "#1565c0",
        "recovers": "#64b5f6",
        "failsafe": "#90a4ae",
        "runaway": "#000000",
    }
    names = list(dict.fromkeys(c.condition.name for c in chosen))
    columns = [(t, d) for t in TRAJECTORIES for d in (False, True)]
    fig, ax = plt.subplots(figsize=(11, 0.38 * len(names) + 1.6))
    for cell, (ours, base) in zip(chosen, results, strict=True):
        row, col = (
            names.index(cell.condition.name),
            columns.index((cell.trajectory, cell.disturbed)),
        )
        v = verdict(ours, base)
        ax.add_patch(plt.Rectangle((col, row), 0.96, 0.9, color=colours[v]))
        text = v if v in ("failsafe", "runaway") else f"{_mm(ours)} / {_mm(base)}"
        ax.text(
            col + 0.48,
            row + 0.45,
            text,
            ha="center",
            va="center",
            fontsize=7,
            color="white" if v in ("win", "loss", "runaway") else "black",
        )
    ax.set_xlim(0, len(columns))
    ax.set_ylim(len(names), 0)
    ax.set_xticks([i + 0.48 for i in range(len(columns))])
    ax.set_xticklabels([f"{t}{' dist.' if d else ''}" for t, d in columns], fontsize=8)
    ax.set_yticks([i + 0.45 for i in range(len(names))])
    ax.set_yticklabels(names, fontsize=8)
    ax.set_title("default vs Kanayama RMS (mm, t > 10 s) on rovers the config does not describe")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    ax.legend(
        handles,
        list(colours),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.03),
        ncol=7,
        fontsize=8,
        frameon=False,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the test suite's subset")
    parser.add_argument("--campaign", action="store_true", help="every cell a task on Dask")
    parser.add_argument("--workers", type=int, help="--campaign: embedded workers (default cores)")
    parser.add_argument("--plot", help="draw the envelope into this PNG")
    args = parser.parse_args(argv)
    chosen = cells(quick_conditions() if args.quick else conditions())
    started = time.perf_counter()
    if args.campaign:
        from rover_driver.app.campaign import open_client  # noqa: PLC0415 - loads Dask

        named = importlib.import_module("benchmarks.envelope")  # importable by the workers
        with open_client(None, args.workers) as client:
            results = named.run_envelope(chosen, client)
    else:
        results = run_envelope(chosen)
    wall_s = time.perf_counter() - started
    print(table(chosen, results))
    print()
    if args.plot:
        plot(chosen, results, args.plot)
        print(f"envelope drawn to {args.plot}")
    how = "as a campaign on Dask" if args.campaign else "in this process"
    report([*rows(results), Row("envelope", f"wall time, {how}", wall_s, "s")], "envelope")


if __name__ == "__main__":
    main()


@functools.cache
def quick_envelope() -> tuple[tuple[Cell, ...], tuple[tuple[CellResult, CellResult], ...]]:
    """The quick subset's cells and results, computed once a process (deterministic: the
    benchmark and the test suite's check of it share one run)."""
    chosen = tuple(cells(quick_conditions()))
    return chosen, tuple(run_envelope(chosen))


def run() -> list[Row]:
    """The quick variant, for ``python -m benchmarks``."""
    return rows(quick_envelope()[1])
