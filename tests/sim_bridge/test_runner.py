"""The clocks that drive the simulated vehicle."""

import pytest
from sim_bridge.runner import LockStepClock, RealTimeRunner


class _CountingNode:
    def __init__(self) -> None:
        self.advanced_s = 0.0
        self.publishes = 0

    def advance(self, dt: float) -> None:
        self.advanced_s += dt

    def publish_due(self) -> None:
        self.publishes += 1


def test_lock_step_clock_jumps_to_the_deadline_and_never_back() -> None:
    clock = LockStepClock(start_s=1.0)
    clock.sleep_until(1.25)
    assert clock.now() == 1.25
    clock.sleep_until(1.0)
    assert clock.now() == 1.25


def test_real_time_runner_advances_the_node_in_fixed_steps_and_stops() -> None:
    node = _CountingNode()
    runner = RealTimeRunner(node, step_s=0.005)
    runner.run_for(0.2)
    assert runner.steps == node.publishes > 0
    assert node.advanced_s == pytest.approx(runner.steps * 0.005)
    assert runner.steps <= 0.2 / 0.005 + 1  # absolute deadlines: never ahead of real time


def test_real_time_runner_on_its_thread_stops_when_asked() -> None:
    node = _CountingNode()
    with RealTimeRunner(node, step_s=0.002) as runner:
        while runner.steps < 5:
            pass
    steps = runner.steps
    assert steps >= 5 and node.publishes == steps


def test_a_non_positive_step_is_refused() -> None:
    with pytest.raises(ValueError, match="step_s"):
        RealTimeRunner(_CountingNode(), step_s=0.0)
