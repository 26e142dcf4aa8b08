"""The soak test: a long lock-step run with seeded random faults, and what it measured.

The whole stack (service, CAN link, simulated rover on a virtual bus, MCAP recorder) runs
in simulated time while a seeded schedule injects, one after another with 15–45 s of
quiet between them: pose dropouts (0.3–3 s), bursts of corrupted frames (20 % for 2 s),
losses of the vehicle status (2–4 s) and a dead bus (1–3 s). Afterwards the log is read
back and the report says: faults by kind, failsafe entries, the time from the last valid
pose to the first stop command and to the command reaching zero, crashes (an exception out
of the run), setpoints outside the limits, messages lost from the log, and the tracking
error a few seconds after each recovery.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rover_driver.app.config import load_config
from rover_driver.app.stack import LockStepCanHooks, build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.recording.reader import read_log
from rover_driver.recording.recorder import McapRecorder
from rover_driver.types import WheelSpeeds

FAULT_KINDS = ("pose_dropout", "corrupt_burst", "status_loss", "dead_bus")


@dataclass
class SoakReport:
    simulated_s: float = 0.0
    wall_s: float = 0.0
    periods: int = 0
    faults: Counter[str] = field(default_factory=Counter)
    failsafe_entries: int = 0
    time_to_stop_command_s: list[float] = field(default_factory=list)
    time_to_zero_s: list[float] = field(default_factory=list)
    crashes: int = 0
    crash: str = ""
    out_of_limit_setpoints: int = 0
    setpoints: int = 0
    log_messages_lost: int = 0
    error_after_recovery_m: list[float] = field(default_factory=list)
    exit_reason: str = ""


class _Faults(LockStepCanHooks):
    """Lock-step hooks that also run the fault schedule on the simulated rover."""

    def __init__(self, hooks: LockStepCanHooks, seed: int, report: SoakReport) -> None:
        super().__init__(hooks.node, hooks.link)
        self.rng = random.Random(seed)
        self.report = report
        self.next_fault_s = 10.0
        self.undo: list[tuple[float, Any]] = []

    def before_period(self, now_s: float) -> None:
        node = self.node
        for item in [u for u in self.undo if u[0] <= now_s]:
            item[1]()
            self.undo.remove(item)
        if now_s >= self.next_fault_s:
            kind = self.rng.choice(FAULT_KINDS)
            self.report.faults[kind] += 1
            if kind == "pose_dropout":
                node.pose_dropout = (now_s, now_s + self.rng.uniform(0.3, 3.0))
            elif kind == "corrupt_burst":
                node.corrupt_probability = 0.2
                self.undo.append((now_s + 2.0, lambda: setattr(node, "corrupt_probability", 0.0)))
            elif kind == "status_loss":
                node.status_stop_s = now_s
                end = now_s + self.rng.uniform(2.0, 4.0)
                self.undo.append((end, lambda: setattr(node, "status_stop_s", math.inf)))
            else:
                node.silent_from_s = now_s
                end = now_s + self.rng.uniform(1.0, 3.0)
                self.undo.append((end, lambda: setattr(node, "silent_from_s", math.inf)))
            self.next_fault_s = now_s + self.rng.uniform(15.0, 45.0)
        super().before_period(now_s)


def run_soak(
    minutes: float, directory: Path, *, seed: int = 7, rate_hz: float = 50.0
) -> SoakReport:
    report = SoakReport()
    duration_s = 60.0 * minutes
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            f"service.rate_hz={rate_hz}",
            "trajectory.name=figure_eight",
            f"trajectory.duration_s={duration_s}",
            "service.pose_timeout_s=0.2",
            "service.reconnect_after_s=1.0",
            'link.can.channel="soak"',
            f'recording.directory="{directory}"',
            "recording.queue_size=1000000",
            "recording.raw_wire=false",
        ],
    )
    limit = config.vehicle.max_wheel_speed_radps
    with build_stack(config) as stack:
        assert isinstance(stack.service.hooks, LockStepCanHooks)
        stack.service.hooks = _Faults(stack.service.hooks, seed, report)
        link = stack.service.link
        send = link.send

        def checked_send(command: Any) -> None:
            report.setpoints += 1
            if not (
                isinstance(command, WheelSpeeds)
                and all(math.isfinite(w) and abs(w) <= limit for w in (command.left, command.right))
            ):
                report.out_of_limit_setpoints += 1
            send(command)

        link.send = checked_send  # type: ignore[method-assign]
        try:
            result = stack.service.run()
            report.exit_reason = result.reason.name
            report.failsafe_entries = result.stats.failsafes
            report.periods = result.stats.periods
            report.simulated_s = result.stats.ended_s - result.stats.started_s
            report.wall_s = result.stats.wall_s
        except Exception as exc:
            report.crashes += 1
            report.crash = f"{type(exc).__name__}: {exc}"
        recorder = stack.service.recorder
        written = recorder.written if isinstance(recorder, McapRecorder) else 0
        dropped = recorder.dropped if isinstance(recorder, McapRecorder) else 0
        log_path = stack.log_path
    if log_path is not None:
        contents = read_log(log_path)
        report.log_messages_lost = dropped + max(written - sum(contents.counts.values()), 0)
        _analyse(contents.control, report)
    return report


def _analyse(rows: list[ControlRow], report: SoakReport) -> None:
    """Times to stop and errors after recovery, from the recorded periods."""
    last_fresh_pose_s = math.nan
    in_failsafe = reached_zero = False
    resumed_at: float | None = None
    for row in rows:
        t, state, age = row.t, row.state, row.pose_age_s
        if state == "TRACKING" and age is not None and age < 0.05:
            last_fresh_pose_s = t - age
        if state == "FAILSAFE" and not in_failsafe:  # a new episode: the stop command
            in_failsafe, reached_zero = True, False
            report.time_to_stop_command_s.append(t - last_fresh_pose_s)
        if in_failsafe and not reached_zero and row.v == 0.0 and row.omega == 0.0:
            reached_zero = True
            report.time_to_zero_s.append(t - last_fresh_pose_s)
        if in_failsafe and state == "TRACKING":  # resumed
            in_failsafe, resumed_at = False, t
        if resumed_at is not None and t - resumed_at >= 5.0 and row.tracked:
            assert row.x is not None and row.y is not None
            assert row.x_ref is not None and row.y_ref is not None
            report.error_after_recovery_m.append(math.hypot(row.x - row.x_ref, row.y - row.y_ref))
            resumed_at = None
