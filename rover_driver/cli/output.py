"""What the subcommands share: flag overrides, summaries, status lines, a progress bar."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TextIO

from rover_driver.service import RunResult, Status
from rover_driver.tracking import TrackingSummary, format_summary

#: common flags → the config keys they override (flags win over --set)
FLAG_KEYS = {
    "trajectory": "trajectory.name",
    "mode": "controller.mode",
    "duration": "trajectory.duration_s",
    "rate": "service.rate_hz",
}


def flag_overrides(args: argparse.Namespace) -> list[str]:
    """``--set`` items, then the common flags given (``--trajectory``, ``--mode``,
    ``--duration``, ``--rate``) as overrides of their config keys."""
    overrides = list(getattr(args, "set", []))
    for flag, key in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(f"{key}={value!r}" if isinstance(value, float) else f"{key}={value}")
    return overrides


def print_summary(summary: TrackingSummary, *, as_json: bool, heading: str) -> None:
    if as_json:
        print(json.dumps(summary.as_dict(), sort_keys=True))
    else:
        print(heading)
        print(format_summary(summary))


def print_run_result(result: RunResult, *, as_json: bool, heading: str) -> None:
    """The tracking summary of a service run (if it tracked) and its loop figures."""
    stats = result.stats
    loop = {
        "exit_reason": result.reason.name.lower(),
        "periods": stats.periods,
        "loop_rate_hz": stats.loop_rate_hz,
        "overruns": stats.overruns,
        "failsafes": stats.failsafes,
        "max_pose_age_s": stats.max_pose_age_s,
        "speed_vs_wall_clock": stats.speed_vs_wall_clock,
    }
    tracked = result.tracking.samples > 0
    if as_json:
        payload = {**(result.tracking.summary().as_dict() if tracked else {}), **loop}
        print(json.dumps(payload, sort_keys=True))
        return
    print(heading)
    if tracked:
        print(format_summary(result.tracking.summary()))
    else:
        print("no tracking: the rover never reached the TRACKING state")
    speed = stats.speed_vs_wall_clock
    print(
        f"loop: {stats.periods} periods at {stats.loop_rate_hz:.1f} Hz, "
        f"{stats.overruns} overruns, {stats.failsafes} failsafes, "
        f"max pose age {stats.max_pose_age_s * 1000:.1f} ms, "
        f"{speed:.1f}× wall-clock speed; ended: {result.reason.name}"
    )


class StatusPrinter:
    """One status line per call on ``stream`` (the service calls at most once a second)."""

    def __init__(self, stream: TextIO = sys.stderr) -> None:
        self.stream = stream

    def __call__(self, status: Status) -> None:
        print(status.line(), file=self.stream, flush=True)


class ProgressBar:
    """``[#####.....]  50 %  t 10.0/20 s`` redrawn in place on a terminal; silent elsewhere
    (logs and pipes get the summary only)."""

    WIDTH = 30

    def __init__(self, stream: TextIO = sys.stderr) -> None:
        self.stream = stream
        self.enabled = stream.isatty()
        self._drawn = False

    def __call__(self, status: Status) -> None:
        if not self.enabled or status.trajectory_t is None:
            return
        fraction = min(max(status.trajectory_t / status.duration_s, 0.0), 1.0)
        filled = round(fraction * self.WIDTH)
        bar = "#" * filled + "." * (self.WIDTH - filled)
        t = status.trajectory_t
        self.stream.write(f"\r[{bar}] {fraction * 100:3.0f} %  t {t:5.1f}/{status.duration_s:g} s")
        self.stream.flush()
        self._drawn = True

    def fraction(self, fraction: float, label: str) -> None:
        """Draw a plain fraction done (for work that is not a run)."""
        if not self.enabled:
            return
        filled = round(min(max(fraction, 0.0), 1.0) * self.WIDTH)
        bar = "#" * filled + "." * (self.WIDTH - filled)
        self.stream.write(f"\r[{bar}] {fraction * 100:3.0f} %  {label}")
        self.stream.flush()
        self._drawn = True

    def finish(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
