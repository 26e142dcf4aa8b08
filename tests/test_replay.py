"""Replay equals the service by construction: the same control cycle, fed the recorded
poses, references and loop times, computes the recorded commands bit for bit."""

import itertools
import math
import time
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.replay import replay_rows
from rover_driver.app.simulation import SimulationSetup, simulate_rows
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import FigureEight
from rover_driver.recording.reader import read_log
from rover_driver.recording.recorder import McapRecorder

_channels = itertools.count()


class Tee:
    """The run's MCAP recorder, keeping a copy of every row the service handed it."""

    def __init__(self, recorder) -> None:
        self.recorder = recorder
        self.path = recorder.path
        self.rows: list[ControlRow] = []

    def record(self, row: ControlRow) -> None:
        self.rows.append(row)
        self.recorder.record(row)

    def event(self, now_s, text, level="info") -> None:
        self.recorder.event(now_s, text, level)

    def plan(self, now_s, start, points) -> None:
        self.recorder.plan(now_s, start, points)

    def vehicle(self, vehicle) -> None:
        self.recorder.vehicle(vehicle)

    def health(self, now_s, health) -> None:
        self.recorder.health(now_s, health)

    def close(self) -> None:
        self.recorder.close()


def _missing(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _same(a: ControlRow, b: ControlRow) -> bool:
    """Equal field for field, bit for bit; NaN (which the log writes as null) equals None."""
    return all(
        _missing(x) == _missing(y) and (_missing(x) or x == y) for x, y in zip(a, b, strict=True)
    )


def test_replaying_a_recorded_service_run_gives_its_commands_bit_for_bit(tmp_path: Path) -> None:
    # a 6 s lock-step run at 100 Hz with a 0.3 s pose dropout at 2 s: tracking starts,
    # fails safe, resumes (two restarts of the cycle) and finishes; noise on the poses
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=100",
            "service.pose_timeout_s=0.1",
            "trajectory.duration_s=6",
            "simulator.plant.pose_noise_xy_m=0.01",
            "simulator.plant.wheel_time_constant_s=0.05",
            "simulator.can.faults.pose_dropout_start_s=2.0",
            "simulator.can.faults.pose_dropout_s=0.3",
            f'link.can.channel="replay-{next(_channels)}"',
            f'recording.directory="{tmp_path}"',
        ],
    )
    tee = Tee(McapRecorder(tmp_path / "run.mcap", config.recording, clock=time.monotonic))
    with build_stack(config, recorder=tee) as stack:
        result = stack.service.run()
    assert stack.log_path == tee.path
    assert result.stats.failsafes == 1  # the dropout: one failsafe, then resumed
    logged = read_log(tee.path).control
    assert len(logged) == len(tee.rows) == result.stats.periods
    assert all(_same(a, b) for a, b in zip(logged, tee.rows, strict=True))  # the log is exact

    replay = replay_rows(logged, config.controller, config.vehicle, config.service.rate_hz)
    assert replay.identical and replay.max_abs_dv_mps == 0.0 and replay.max_abs_domega_radps == 0.0
    assert all(_same(a, b) for a, b in zip(replay.rows, tee.rows, strict=True))
    assert replay.tracked == sum(1 for row in tee.rows if row.tracked and row.valid) > 400


def test_replay_reproduces_a_run_with_pose_age_compensation_and_the_observer() -> None:
    params = ControllerParams(
        theta_d_dot_source="analytic",
        disturbance_observer_radps=8.0,
        pose_age_compensation=True,
        half_step_lead=True,
        stopping_bound=True,
        heading_gain_bound=0.5,
        speed_observer_s=10.0,
    )
    vehicle = VehicleParams()
    rows = simulate_rows(SimulationSetup(FigureEight(), 5.0, 50.0, params, vehicle))
    assert all(row.lead_s == pytest.approx(0.01) for row in rows if row.tracked)
    assert rows[-1].speed_scale == pytest.approx(1.0)  # the exact plant obeys exactly
    replay = replay_rows(rows, params, vehicle, 50.0)
    assert replay.tracked == len(rows) and replay.differing_periods == 0
