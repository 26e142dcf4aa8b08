"""The service with two ODrive axes as the wheels and their odometry as the pose, the
simulated axes in the same process on a virtual bus, lock-step."""

import itertools
import math
from pathlib import Path

import pytest
from rover_driver.app.config import checked_trajectory_of, load_config
from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.app.stack import build_stack
from rover_driver.control.angles import wrap_to_pi
from rover_driver.service import ExitReason, NullRecorder
from rover_driver.tracking import summarize

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-odrive.toml"
_channels = itertools.count()


def _run(*extra: str):
    channel = f'link.odrive.channel="odrive-service-{next(_channels)}"'
    config = load_config(CONFIG, ['service.clock="lockstep"', channel, *extra])
    with build_stack(config, recorder=NullRecorder(), keep_trace=True) as stack:
        result = stack.service.run()
        truth = stack.node.rover.state
        odometry = stack.service.link.latest_pose().pose
    return config, result, truth, odometry


def test_the_paper_trajectory_over_odrive_axes_tracks_like_the_offline_simulation() -> None:
    config, result, truth, odometry = _run()
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    online = result.tracking.summary()
    trajectory, duration_s = checked_trajectory_of(config)
    setup = SimulationSetup(trajectory, duration_s, 100.0, config.controller, config.vehicle)
    offline = summarize(simulate(setup))
    assert online.rms_error_m == pytest.approx(offline.rms_error_m, rel=0.005)
    assert online.final_error_m == pytest.approx(offline.final_error_m, abs=0.001)
    # without slip the odometry is where the rover is (float32 turns on the wire)
    assert math.hypot(odometry.x - truth.x, odometry.y - truth.y) < 0.01


def test_odometry_drifts_by_the_turn_the_wheels_do_not_see() -> None:
    # a side slope: the body turns 0.02 rad/s the wheels never turned; over the run's
    # simulated 20.6 s (the start-up included) the odometry's heading is 0.41 rad off, and
    # the rover (tracking the odometry) is far from where it believes it is
    _, result, truth, odometry = _run("simulator.plant.disturbance.omega_constant_radps=0.02")
    assert result.reason is ExitReason.FINISHED
    assert wrap_to_pi(truth.theta - odometry.theta) == pytest.approx(0.02 * truth.t, abs=0.005)
    assert math.hypot(odometry.x - truth.x, odometry.y - truth.y) > 0.5


class _JumpAt:
    """Lock-step hooks that make the left axis's encoder jump 30 turns at ``at_s``."""

    def __init__(self, inner, at_s: float) -> None:
        self.inner, self.at_s, self.jumped_s = inner, at_s, None

    def before_period(self, now_s: float) -> None:
        if self.jumped_s is None and now_s >= self.at_s:
            self.jumped_s = now_s
            self.inner.node.jump_encoder(self.inner.node.left.node_id, 30.0)
        self.inner.before_period(now_s)

    def after_period(self, now_s: float, dt_s: float) -> None:
        self.inner.after_period(now_s, dt_s)


def test_an_encoder_jump_is_an_odometry_discontinuity_and_a_failsafe_with_the_reason() -> None:
    """Before: at most 3 poses were rejected (teleport), then the gate re-based on the
    jumped odometry and the driver tracked on it, metres off, exit 0."""
    channel = f'link.odrive.channel="odrive-service-{next(_channels)}"'
    config = load_config(
        CONFIG, ['service.clock="lockstep"', channel, "service.resume_timeout_s=2"]
    )
    with build_stack(config, recorder=NullRecorder()) as stack:
        hooks = stack.service.hooks = _JumpAt(stack.service.hooks, 5.0)
        result = stack.service.run()
    failsafe_s, why = next((t, w) for t, s, w in result.transitions if s.name == "FAILSAFE")
    assert 0.0 <= failsafe_s - hooks.jumped_s <= 0.02  # the period of the jump, or the next
    assert "ODrive left (node 0): encoder position jumped +30.0" in why, why  # (+ its motion)
    assert "the odometry is lost" in why
    # it never tracks again: the discontinuity holds until the failsafe gives up (exit 4)
    assert [s.name for _, s, _ in result.transitions].count("TRACKING") == 1
    assert result.reason is ExitReason.FAILSAFE_STOP
