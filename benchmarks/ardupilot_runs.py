"""The three real closed-loop runs of ArduPilot Rover SITL, kept compact for the tests
and benchmarks (``python -m benchmarks.ardupilot_runs`` writes the copy).

The source: three runs of ``rover-driver run`` (commit e7d9e3f) against real ArduPilot
Rover SITL with their whole wire traffic (``../shared/data/ardupilot-sitl-closed-loop/``,
README there). The copy, ``tests/data/ardupilot-sitl-closed-loop/``: per run the setpoints
the driver sent and the LOCAL_POSITION_NED / ATTITUDE it received, each at its log time
and the vehicle's ``time_boot_ms`` (``<run>.csv.gz``), and in ``runs.csv`` the run's RMS
for trajectory t > 10 s from its own ``/rover/control`` rows and its first tracked pose.
"""

from __future__ import annotations

import csv
import gzip
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from rover_driver.control.cycle import ControlRow
from rover_driver.recording.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data" / "ardupilot-sitl-closed-loop"
SHARED = ROOT.parent / "shared" / "data" / "ardupilot-sitl-closed-loop"
SCORE_AFTER_S = 10.0
#: a setpoint's way from the driver to the vehicle (loopback TCP)
SETPOINT_LATENCY_MS = 1
#: each run's ``--set`` beyond the shipped config (as the data's README lists them)
RUN_OVERRIDES = {
    "circle1": (),
    "fig8_1": ('trajectory.name="figure_eight"',),
    "aper_1": ('trajectory.name="paper_aperiodic"', "vehicle.max_speed_mps=2"),
}


@dataclass(frozen=True)
class Run:
    """One real run: its overrides, its first tracked pose and the recorded traffic."""

    name: str
    overrides: tuple[str, ...]
    start: tuple[float, float, float]  # x, y, θ at the first tracked pose
    real_rms_m: float
    setpoints: np.ndarray  # (t_s, v, ω): arrival at the vehicle, on its clock
    poses: np.ndarray  # (t_s, x, y, θ, v, ω): vehicle time, as reported
    velocity: np.ndarray  # (vx, vy) of each pose, as LOCAL_POSITION_NED reports it


def extract(source: Path = SHARED, target: Path = DATA) -> None:
    """Write the compact copy of each run (``<run>.csv.gz`` and the RMS in ``runs.csv``)."""
    target.mkdir(parents=True, exist_ok=True)
    summary = []
    for name in RUN_OVERRIDES:
        contents = read_log(source / f"{name}.mcap", wire=True)
        parser = mavlink.MAVLink(None)
        rows: list[tuple[str, float, float, float, float, float, float]] = []
        for ns, _, record in contents.wire:
            if record["type"] not in _KEPT:
                continue
            for m in parser.parse_buffer(bytes.fromhex(record["bytes"])) or []:
                t = ns * 1e-9
                boot = m.time_boot_ms * 1e-3
                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    speed = math.copysign(math.hypot(m.vx, m.vy), m.vx)
                    rows.append(("tx", t, boot, speed, m.yaw_rate, 0.0, 0.0))
                elif m.get_type() == "LOCAL_POSITION_NED":
                    rows.append(("lp", t, boot, m.x, m.y, m.vx, m.vy))
                else:
                    rows.append(("att", t, boot, m.yaw, m.yawspeed, 0.0, 0.0))
        with gzip.open(target / f"{name}.csv.gz", "wt", newline="") as f:
            out = csv.writer(f)
            out.writerow(("kind", "log_time_s", "time_boot_s", "a", "b", "c", "d"))
            out.writerows(
                (kind, f"{t:.6f}", f"{boot:.3f}", *(f"{v:.6g}" for v in rest))
                for kind, t, boot, *rest in rows
            )
        start = contents.metadata["start_pose"]
        summary.append(
            (name, _tracking_rms(contents.control), start["x"], start["y"], start["theta"])
        )
    with (target / "runs.csv").open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(("run", "rms_after_10s_m", "start_x_m", "start_y_m", "start_theta_rad"))
        out.writerows(summary)


_KEPT = ("SET_POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED", "ATTITUDE")


def _tracking_rms(rows: Sequence[ControlRow]) -> float:
    """RMS position error of the control rows with trajectory t > 10 s."""
    errors = [
        math.hypot(r.x - r.x_ref, r.y - r.y_ref)
        for r in rows
        if r.trajectory_t is not None
        and r.trajectory_t > SCORE_AFTER_S
        and None not in (r.x, r.y, r.x_ref, r.y_ref)
    ]
    return float(np.sqrt(np.mean(np.square(errors))))


def load_runs(data: Path = DATA) -> list[Run]:
    with (data / "runs.csv").open(newline="") as f:
        summary = {row["run"]: row for row in csv.DictReader(f)}
    runs = []
    for name, overrides in RUN_OVERRIDES.items():
        with gzip.open(data / f"{name}.csv.gz", "rt", newline="") as f:
            table = list(csv.DictReader(f))
        lp = _columns(table, "lp", ("log_time_s", "time_boot_s", "a", "b", "c", "d"))
        att = _columns(table, "att", ("log_time_s", "time_boot_s", "a", "b"))
        tx = _columns(table, "tx", ("log_time_s", "a", "b"))
        offset = float(np.min(lp[:, 0] - lp[:, 1]))  # the vehicle clock: the fastest arrival
        yaw = np.interp(lp[:, 1], att[:, 1], np.unwrap(att[:, 2]))
        turn_rate = np.interp(lp[:, 1], att[:, 1], att[:, 3])
        speed = np.hypot(lp[:, 4], lp[:, 5]) * np.sign(
            lp[:, 4] * np.cos(yaw) + lp[:, 5] * np.sin(yaw)
        )
        poses = np.column_stack((lp[:, 1], lp[:, 2], lp[:, 3], yaw, speed, turn_rate))
        setpoints = np.column_stack((tx[:, 0] - offset + SETPOINT_LATENCY_MS / 1000.0, tx[:, 1:]))
        row = summary[name]
        start = (float(row["start_x_m"]), float(row["start_y_m"]), float(row["start_theta_rad"]))
        rms = float(row["rms_after_10s_m"])
        runs.append(Run(name, overrides, start, rms, setpoints, poses, lp[:, 4:6]))
    return runs


def _columns(table: list[dict[str, str]], kind: str, keys: tuple[str, ...]) -> np.ndarray:
    return np.array([[float(r[k]) for k in keys] for r in table if r["kind"] == kind])


def estimate_floor(run: Run, window_s: float) -> float:
    """What no simulated vehicle whose position follows its velocity can beat: the
    recorded velocity integrated from the recorded position at the start of every
    ``window_s``, its RMS distance from the recorded positions (the real estimate's own
    position and velocity disagree by that much)."""
    t = run.poses[:, 0]
    keep = np.concatenate(([True], np.diff(t) > 0.0))  # (a repeated pose sample)
    t, xy, v = t[keep], run.poses[keep, 1:3], run.velocity[keep]
    moving = np.nonzero(np.abs(run.setpoints[:, 1]) > 0.0)[0][0]
    start = float(run.setpoints[moving, 0])
    squares: list[np.ndarray] = []
    while start < t[-1]:
        inside = (t >= start) & (t < start + window_s)
        if inside.sum() > 1:
            dt = np.diff(t[inside])[:, None]
            steps = 0.5 * (v[inside][1:] + v[inside][:-1]) * dt
            path = xy[inside][0] + np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0)))
            squares.append(np.sum((path - xy[inside]) ** 2, axis=1))
        start += window_s
    return float(np.sqrt(np.mean(np.concatenate(squares))))


if __name__ == "__main__":
    extract()
