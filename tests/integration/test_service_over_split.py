"""The service over a split link: the pose from one link, the wheels on another, one
simulated rover behind both in this process.

* the project's CAN pose frames + two ODrive axes on one virtual bus, lock-step;
* MAVLink (ArduPilot-like 40 Hz LOCAL_POSITION_NED + ATTITUDE over UDP on 127.0.0.1) + two
  ODrive axes, real time (the MAVLink link receives on its own thread).
"""

import itertools
import math
from collections.abc import Callable
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.simulation import simulate
from rover_driver.app.stack import LockStepCanHooks, build_stack
from rover_driver.cli.simulate import setup_from_config
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.service import ExitReason, NullRecorder
from rover_driver.tracking import summarize
from rover_driver.types import DriverState
from sim_bridge.process import free_udp_port

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CAN_POSE = CONFIGS / "sim-can-pose-odrive.toml"
ODRIVE_POSE = CONFIGS / "sim-odrive-pose-can.toml"
MAVLINK_POSE = CONFIGS / "sim-mavlink-pose-odrive.toml"
_channels = itertools.count()
#: a side slope: the body turns 0.02 rad/s that the wheels never see
SIDE_SLOPE = "simulator.plant.disturbance.omega_constant_radps=0.02"


class TimedHooks(LockStepCanHooks):
    """The stack's lock-step hooks, doing ``act(node)`` once at service time ``at_s``."""

    def __init__(self, hooks: LockStepCanHooks, at_s: float, act: Callable) -> None:
        super().__init__(hooks.node, hooks.link)
        self.at_s, self.act, self.done = at_s, act, False

    def after_period(self, now_s: float, dt_s: float) -> None:
        if not self.done and now_s >= self.at_s:
            self.done = True
            self.act(self.node)
        super().after_period(now_s, dt_s)


def _lockstep(*extra: str, at_s: float = math.inf, act: Callable = print, path=CAN_POSE):
    channel = f'"split-{next(_channels)}"'
    overrides = ['service.clock="lockstep"', f"link.odrive.channel={channel}"]
    config = load_config(path, [*overrides, f"link.can.channel={channel}", *extra])
    with build_stack(config, recorder=NullRecorder()) as stack:
        stack.service.hooks = TimedHooks(stack.service.hooks, at_s, act)
        result = stack.service.run()
        health = stack.service.link.health()
        node = stack.node
    return config, result, health, node


def test_pose_frames_and_odrive_wheels_on_one_bus_track_like_the_offline_simulation() -> None:
    config, result, health, node = _lockstep()
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    offline = summarize(simulate(setup_from_config(config, vehicle_limits=True)))
    online = result.tracking.summary()
    assert online.rms_error_m == pytest.approx(offline.rms_error_m, rel=0.005)
    assert online.final_error_m == pytest.approx(offline.final_error_m, abs=0.002)
    # one bus, two protocols: each link heard only its own ids, and nothing was rejected
    assert health.kind == "can+odrive" and health.frames_rejected == 0
    assert node.pose.rejected == {} and node.wheels.rejected == {}
    assert node.pose.setpoints_ignored == 0  # no wheel setpoint on the pose node's ids


def test_odrive_encoders_as_the_pose_beside_can_wheels_track_like_the_offline_simulation():
    # the wheels' odometry from two ODrive axes that this driver never commands, the
    # setpoints to the project's CAN rover, one bus
    config, result, health, node = _lockstep(path=ODRIVE_POSE)
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    offline = summarize(simulate(setup_from_config(config, vehicle_limits=True)))
    assert result.tracking.summary().rms_error_m == pytest.approx(offline.rms_error_m, rel=0.005)
    assert health.kind == "odrive+can" and health.frames_rejected == 0
    assert node.pose.rejected == {} and dict(node.pose.received) == {}  # axes never commanded
    assert node.wheels.setpoints_received > 1900  # 100 Hz for the 20 s


def test_an_external_pose_keeps_the_rover_on_track_where_odometry_drifts() -> None:
    # the side slope fools the wheels' odometry (issue 16's drift figure: the rover ends
    # far from where it believes it is) but not the pose node, which sees the body: the
    # controller corrects the turn and the rover itself ends on the reference
    config, result, _, _ = _lockstep(SIDE_SLOPE)
    assert result.reason is ExitReason.FINISHED
    summary = result.tracking.summary()  # (of the pose frames: the plant's true pose)
    assert summary.final_error_m < 0.01
    # as without the slope (the offline simulation of the same config has none)
    offline = summarize(simulate(setup_from_config(config, vehicle_limits=True)))
    assert summary.rms_error_m == pytest.approx(offline.rms_error_m, abs=0.005)


def test_the_pose_nodes_localisation_lost_stops_the_run_and_the_axes_hold_zero() -> None:
    def lose_localisation(node) -> None:
        node.pose.reported_flags.add("LocalisationLost")

    _, result, _, node = _lockstep(at_s=5.0, act=lose_localisation)
    assert result.reason is ExitReason.FAILSAFE_STOP
    when_s, state, reason = result.transitions[-1]
    assert 5.0 <= when_s < 5.2 and state is DriverState.FINISHED
    assert reason.startswith(
        "vehicle not obeying: pose link (can): vehicle reports LocalisationLost"
    )
    assert [axis.input_vel for axis in (node.wheels.left, node.wheels.right)] == [0.0, 0.0]


def test_an_odrive_axis_error_stops_the_run_with_its_own_name() -> None:
    def fault(node) -> None:
        node.wheels.set_error(1, 0x2000)  # MOTOR_OVER_TEMP on the right axis

    _, result, _, node = _lockstep(at_s=5.0, act=fault)
    assert result.reason is ExitReason.FAILSAFE_STOP
    reason = result.transitions[-1][2]
    assert reason.startswith(
        "vehicle not obeying: wheel link (odrive): ODrive right (node 1): MOTOR_OVER_TEMP"
    )
    assert node.wheels.left.input_vel == 0.0  # the other axis was sent zero


def _realtime(*extra: str):
    port = free_udp_port()
    overrides = [
        f'link.odrive.channel="split-rt-{next(_channels)}"',
        f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
        "service.pose_timeout_s=0.5",  # this VM stalls up to ~0.15 s (measured)
        *extra,
    ]
    config = load_config(MAVLINK_POSE, overrides)
    assert isinstance(config.link.pose_params, MavlinkLinkParams)
    with build_stack(config, recorder=NullRecorder()) as stack:
        result = stack.service.run()
        node = stack.node
    return config, result, node


def test_the_paper_trajectory_with_the_pose_over_mavlink_and_the_wheels_on_odrive() -> None:
    # the first 4 s of the paper's trajectory in real time: the 40 Hz pose of the
    # ArduPilot-like estimator over UDP (20/20/20/40 ms apart), setpoints at 100 Hz to the
    # axes' velocity ramps; against the offline simulation (exact poses every period; over
    # 6 s it gave 0.673 m, this run 0.69 m)
    config, result, node = _realtime("trajectory.duration_s=4")
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    offline = summarize(simulate(setup_from_config(config, vehicle_limits=True)))
    online = result.tracking.summary()
    assert online.rms_error_m == pytest.approx(offline.rms_error_m, rel=0.1)
    assert online.final_error_m < 0.1
    assert node.setpoints_received > 600  # both axes, 100 Hz
    assert node.pose.setpoints_received == 0  # the autopilot was never driven


def test_a_lost_mavlink_heartbeat_is_a_failsafe_naming_the_pose_link() -> None:
    _, result, node = _realtime(
        "trajectory.duration_s=4",
        "simulator.mavlink.heartbeat_stop_s=2.0",  # (its first heartbeat comes at 1 s)
        "link.mavlink.heartbeat_timeout_s=0.5",
        "service.resume_timeout_s=0.5",
    )
    assert result.reason is ExitReason.FAILSAFE_STOP
    reason = next(t[2] for t in result.transitions if t[1] is DriverState.FAILSAFE)
    assert reason.startswith("link unhealthy: pose link (mavlink): vehicle heartbeat lost")
    assert [axis.input_vel for axis in (node.wheels.left, node.wheels.right)] == [0.0, 0.0]
