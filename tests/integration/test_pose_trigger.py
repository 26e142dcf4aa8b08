"""``[service] trigger = "pose"``: the loop runs on every new pose instead of on a timer."""

import itertools

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.errors import ConfigError
from rover_driver.service import ExitReason, NullRecorder

_channels = itertools.count()


class PoseTimes(NullRecorder):
    def __init__(self) -> None:
        self.pose_times: list[float] = []

    def record(self, row: ControlRow) -> None:
        if row.pose_t is not None:
            self.pose_times.append(row.pose_t)


def test_a_pose_triggered_run_steps_once_per_pose_and_finishes() -> None:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.trigger=pose",
            "service.rate_hz=50",
            "trajectory.duration_s=2",
            "simulator.can.pose_rate_hz=100",
            "service.pose_timeout_s=0.5",
            f'link.can.channel="trigger-{next(_channels)}"',
        ],
    )
    probe = PoseTimes()
    with build_stack(config, recorder=probe) as stack:
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED
    distinct = len(set(probe.pose_times))
    # poses come at 100 Hz, twice the 50 Hz rate: the loop follows the poses, not the timer
    assert result.tracking.samples > 150 and distinct > 150
    assert len(probe.pose_times) < 1.2 * distinct  # hardly a period without a new pose


def test_pose_trigger_needs_a_real_time_clock() -> None:
    with pytest.raises(ConfigError, match="trigger = 'pose' needs clock = 'realtime'"):
        load_config(
            None, ["simulator.in_process=true", "service.clock=lockstep", "service.trigger=pose"]
        )
