"""The default controller on simulated rovers whose drivetrain lags and ramps more than the
config says, through the real links in lock-step: the project's CAN rover and the ODrive
axes with their wheels behind a 0.15 s lag and a 1 m/s² rim ramp (issue 24's rover).
Before issue 24 the default's heading observer read the shortfall as a disturbance and
diverged (the issue measured RMS 2.4–17.7 m on this rover)."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.service import ExitReason, NullRecorder
from rover_driver.tracking import TrackingTrace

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
