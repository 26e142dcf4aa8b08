"""The default controller on simulated rovers whose drivetrain lags and ramps more than the
config says, through the real links in lock-step: the project's CAN rover and the ODrive
axes with their wheels behind a 0.15 s lag and a 1 m/s² rim ramp (issue 24's rover), and
the simulated ArduPilot with a turn loop slower than the configured (recorded) one.
Before issue 24 the default's heading observer read the shortfall as a disturbance and
diverged (the issue measured RMS 2.4–17.7 m on this rover; 0.76 m on the slow autopilot's
circle)."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.simulation import SimulationSetup, simulate_over_link
from rover_driver.app.stack import build_stack
from rover_driver.control.trajectories import Circle, FigureEight, Trajectory
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.service import ExitReason, NullRecorder
from rover_driver.tracking import TrackingTrace
from sim_bridge.process import mavlink_sim

ROOT = Path(__file__).resolve().parents[2]
#: wheel rims behind 0.15 s, ramped at 10 rad/s² (1 m/s² at the 0.1 m wheel radius)
LAGGING_WHEELS = (
    "simulator.plant.wheel_time_constant_s=0.15",
    "simulator.plant.max_wheel_accel_radps2=10.0",
)
FOLLOWS_M = 0.2  # the envelope's bar: RMS for t > 10 s
_channels = itertools.count()


def _rms_after(trace: TrackingTrace, after_s: float = 10.0) -> float:
    error = trace.position_error_m[trace.t > after_s]
    return float(np.sqrt(np.mean(error**2)))


def _service_run(config_name: str, channel_key: str, *extra: str):
    channel = f'{channel_key}="lagging-{next(_channels)}"'
    config = load_config(
        ROOT / "configs" / config_name,
        ['service.clock="lockstep"', channel, *LAGGING_WHEELS, *extra],
    )
    with build_stack(config, recorder=NullRecorder(), keep_trace=True) as stack:
        return stack.service.run()


@pytest.mark.parametrize(
    ("config_name", "channel_key", "extra"),
    [
        # the CAN link reads wheel feedback far from its setpoint for 0.5 s as somebody else
        # driving the wheels (impersonation, exit 4): a ramp this slow needs a longer window
        ("sim-can.toml", "link.can.channel", ("link.can.feedback_window_s=3.0",)),
        ("sim-odrive.toml", "link.odrive.channel", ()),
    ],
    ids=["can", "odrive"],
)
def test_the_default_tracks_a_rover_whose_wheels_lag_and_ramp(
    config_name, channel_key, extra
) -> None:
    result = _service_run(config_name, channel_key, *extra)
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    assert result.trace is not None
    assert _rms_after(result.trace) < FOLLOWS_M
    assert all(math.isfinite(w) and abs(w) < 50.0 for w in result.trace.omega)


#: ArduPilot's turn-rate loop slower and later than the recorded one the config describes
#: (ωn 37 rad/s, ζ 0.2, 40 ms): ωn 10 rad/s, ζ 0.7, 80 ms; its 120 °/s² ramp stays
SLOW_TURN_LOOP = (
    "simulator.mavlink.response.turn_natural_frequency_radps=10",
    "simulator.mavlink.response.turn_damping=0.7",
    "simulator.mavlink.response.turn_delay_s=0.08",
)
#: the vehicle reports its heading and yaw rate as they are (no EKF offset or lag)
EXACT_ESTIMATE = (
    "simulator.mavlink.response.heading_offset_rad=0",
    "simulator.mavlink.response.turn_rate_lag_s=0",
)


#: the suite's circle (3 m radius at 1 m/s)
CIRCLE = Circle(center_x_m=0.0, center_y_m=3.0, radius_m=3.0, speed_mps=1.0)


def _slow_turn_loop(
    tmp_path: Path, *estimate: str, trajectory: Trajectory = CIRCLE
) -> TrackingTrace:
    # the service's configs/sim-mavlink.toml controller and limits, lock-step over MAVLink
    # on 127.0.0.1 (the issue-24 main: 0.76 m on the circle)
    config = load_config(ROOT / "configs" / "sim-mavlink.toml")
    setup = SimulationSetup(trajectory, 30.0, 50.0, config.controller, config.vehicle)
    sim_args = ["--lockstep", "0.02", "--set", "simulator.plant.max_wheel_speed_radps=300"]
    for knob in (*SLOW_TURN_LOOP, *estimate):
        sim_args += ["--set", knob]
    with mavlink_sim(tmp_path / "sim.log", *sim_args) as sim:
        params = MavlinkLinkParams(
            connect=f"udpin:127.0.0.1:{sim.port}", set_guided=True, arm=True, connect_timeout_s=10
        )
        with MavlinkLink(params) as link:
            trace = simulate_over_link(setup, link, None, timeout_s=5.0)
    assert len(trace.t) == 1501
    assert all(
        math.isfinite(w) and abs(w) <= config.vehicle.max_yaw_rate_radps for w in trace.omega
    )
    return trace


def test_the_default_tracks_an_autopilot_whose_turn_loop_is_slower_than_configured(
    tmp_path: Path,
) -> None:
    trace = _slow_turn_loop(tmp_path, *EXACT_ESTIMATE)
    assert _rms_after(trace) < 0.02  # measured 2.5 mm


def test_the_slow_turn_loop_holds_with_the_ekfs_heading_offset_too(tmp_path: Path) -> None:
    # the vehicle reports its heading 1° off and its yaw rate 40 ms late, as ArduPilot's
    # EKF does. Before the fallback kept its gain at half the measured response's critical
    # gain (2/T alone: 9.1 against a critical 9.6), 1 mrad of offset was enough to start a
    # limit cycle at 1.9 m RMS. Now: a steady offset from the heading's 1° (measured 22.5 mm,
    # its spread 1.1 mm) and no oscillation
    trace = _slow_turn_loop(tmp_path)
    error = trace.position_error_m[trace.t > 10.0]
    assert _rms_after(trace) < 0.03
    assert float(np.std(error)) < 0.005
    assert float(np.sqrt(np.mean(np.diff(trace.omega[trace.t > 10.0]) ** 2))) < 0.005


def test_the_slow_turn_loop_tracks_the_figure_eight(tmp_path: Path) -> None:
    # the figure-eight starts 45° off the rover's heading: against this turn loop it ran a
    # limit cycle, 0.77 m RMS, and still 0.41 m on 7c2a684, before the monitor's hysteresis,
    # its bounded disturbance fit and its turn ramps (Kanayama's law, offline: 16 mm). Now
    # 18 mm with the EKF's heading offset (8.5 mm without)
    trace = _slow_turn_loop(tmp_path, trajectory=FigureEight())
    assert _rms_after(trace) < 0.03
