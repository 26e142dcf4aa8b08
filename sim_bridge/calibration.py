"""Replay a recorded GUIDED setpoint sequence of real ArduPilot Rover into the simulated
vehicle and compare the responses.

The recording (``../shared/data/ardupilot-rover-skid/``; its sequence files are kept in
``tests/data/ardupilot-rover-skid/``) has, per sequence, the commands as sent (``cmd``
rows: a zero-order hold, re-sent every 20 ms while ``sending`` = 1) and the vehicle's
reported response (``pose`` rows: LOCAL_POSITION_NED and ATTITUDE at their vehicle time
``t_vehicle_s``). :func:`replay` runs a :class:`~sim_bridge.mavlink_node.MavlinkSimVehicle`
(no connection: the same loop, controllers, limits and guided timeout) from the recorded
first pose, feeding it the same setpoints on a 50 Hz grid, and samples its reported speed,
turn rate and position at the recorded pose times. :func:`compare` gives the RMS
differences, each also as a share of the recorded signal's range.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rover_driver.links.mavlink_adapter import ROVER_MODES
from rover_driver.types import Pose2D, Twist

from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover

__all__ = [
    "Comparison",
    "RecordedSequence",
    "compare",
    "exercised",
    "guided_vehicle",
    "load_sequence",
    "replay",
]

#: the recording client's setpoint period
SETPOINT_PERIOD_S = 0.02


@dataclass(frozen=True)
class RecordedSequence:
    name: str
    command_t: np.ndarray  # s, client send time of each command change
    command_v: np.ndarray  # m/s
    command_omega: np.ndarray  # rad/s
    command_sending: np.ndarray  # 1 while setpoints are streamed
    t: np.ndarray  # s, vehicle time of each pose sample
    x: np.ndarray  # m north
    y: np.ndarray  # m east
    yaw: np.ndarray  # rad
    speed: np.ndarray  # m/s forward, as reported
    turn_rate: np.ndarray  # rad/s, as reported

    def command_at(self, t: float) -> tuple[Twist, bool]:
        """The command held at ``t`` and whether setpoints were being sent."""
        k = int(np.searchsorted(self.command_t, t, side="right")) - 1
        if k < 0:
            return Twist(0.0, 0.0), False
        return Twist(float(self.command_v[k]), float(self.command_omega[k])), bool(
            self.command_sending[k]
        )


def load_sequence(path: Path) -> RecordedSequence:
    commands: list[tuple[float, float, float, int]] = []
    poses: list[tuple[float, ...]] = []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            if row["row_type"] == "cmd":
                v = float(row["cmd_vx_mps"] or 0.0)
                omega = float(row["cmd_yaw_rate_radps"] or 0.0)
                commands.append((float(row["t_s"]), v, omega, int(row["sending"])))
            elif row["v_body_mps"] and row["yawspeed_radps"]:
                poses.append(
                    tuple(
                        float(row[key])
                        for key in (
                            "t_vehicle_s",
                            "x_m",
                            "y_m",
                            "yaw_rad",
                            "v_body_mps",
                            "yawspeed_radps",
                        )
                    )
                )
    c = np.array(commands)
    p = np.array(poses)
    name = path.stem.removeprefix("seq_")
    return RecordedSequence(name, c[:, 0], c[:, 1], c[:, 2], c[:, 3], *p.T)


@dataclass(frozen=True)
class Response:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    turn_rate: np.ndarray


def guided_vehicle(start: Pose2D, params: MavlinkVehicleParams | None = None) -> MavlinkSimVehicle:
    """The simulated vehicle with no connection, booted, GUIDED and armed (as during a
    recording), at ``start``: the plant limited by the autopilot's limits only."""
    base = params or MavlinkVehicleParams()
    plant = PlantParams(max_wheel_speed_radps=1000.0)
    vehicle = MavlinkSimVehicle(
        SimulatedRover(plant, start), "", dataclasses.replace(base, boot_time_s=0.0)
    )
    vehicle.mode, vehicle.armed = ROVER_MODES["GUIDED"], True
    return vehicle


def replay(
    sequence: RecordedSequence,
    params: MavlinkVehicleParams | None = None,
    *,
    loop_phase_s: float = 0.01,
) -> Response:
    """The simulated vehicle's reported response to the recorded setpoints. Its loop runs
    ``loop_phase_s`` after each setpoint of the 50 Hz grid (the real one reads MAVLink once
    per 20 ms loop, at an unknown phase; 10 ms is the mean)."""
    start = Pose2D(0.0, float(sequence.x[0]), float(sequence.y[0]), float(sequence.yaw[0]))
    vehicle = guided_vehicle(start, params)
    t0 = float(sequence.command_t[0])
    t_end = float(sequence.t[-1]) + SETPOINT_PERIOD_S
    steps = math.ceil((t_end - t0) / SETPOINT_PERIOD_S)
    rows = np.empty((steps, 5))
    for k in range(steps):
        command, sending = sequence.command_at(t0 + k * SETPOINT_PERIOD_S + 1e-9)
        if sending:
            vehicle.apply_setpoint(command)
        vehicle.advance(SETPOINT_PERIOD_S)  # one vehicle loop (or one ideal plant step)
        pose, v, omega = vehicle.reported_motion()
        rows[k] = (t0 + loop_phase_s + pose.t, pose.x, pose.y, v, omega)
    return Response(*rows.T)


@dataclass(frozen=True)
class Comparison:
    sequence: str
    speed_rms_mps: float
    speed_range_mps: float
    turn_rms_radps: float
    turn_range_radps: float
    position_rms_m: float

    @property
    def speed_share(self) -> float:
        return self.speed_rms_mps / self.speed_range_mps if self.speed_range_mps else 0.0

    @property
    def turn_share(self) -> float:
        return self.turn_rms_radps / self.turn_range_radps if self.turn_range_radps else 0.0


def compare(sequence: RecordedSequence, response: Response) -> Comparison:
    """RMS differences at the recorded pose times (the simulated response interpolated)."""
    t = sequence.t
    inside = (t >= response.t[0]) & (t <= response.t[-1])

    def rms(simulated: np.ndarray, recorded: np.ndarray) -> float:
        at = np.interp(t[inside], response.t, simulated)
        return float(np.sqrt(np.mean((at - recorded[inside]) ** 2)))

    dx = np.interp(t[inside], response.t, response.x) - sequence.x[inside]
    dy = np.interp(t[inside], response.t, response.y) - sequence.y[inside]
    return Comparison(
        sequence.name,
        rms(response.speed, sequence.speed),
        float(np.ptp(sequence.speed)),
        rms(response.turn_rate, sequence.turn_rate),
        float(np.ptp(sequence.turn_rate)),
        float(np.sqrt(np.mean(dx**2 + dy**2))),
    )


def exercised(sequence: RecordedSequence) -> tuple[bool, bool]:
    """Whether the sequence commands (speed, turn rate) at all: a signal it holds at zero
    is only the estimate's noise, whose "range" is no scale for an error."""
    return bool(np.ptp(sequence.command_v) > 0.0), bool(np.ptp(sequence.command_omega) > 0.0)
