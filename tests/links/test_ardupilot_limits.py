"""ArduPilot Rover's ATC_* parameters as the bounds on a setpoint, with their documented
meanings (0: no limit; ATC_DECEL_MAX 0 and ATC_STR_DEC_MAX 0: the acceleration's), and the
config's [vehicle] tightened to them."""

import math
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.control.kinematics import VehicleParams, within_limits
from rover_driver.links.ardupilot_limits import limits_from_parameters
from rover_driver.types import VehicleLimit

ROOT = Path(__file__).resolve().parents[2]
#: the recorded real vehicle (../shared/data/ardupilot-rover-skid/params.csv): Rover defaults
REAL_ROVER = {
    "ATC_STR_RAT_MAX": 120.0,
    "ATC_STR_ACC_MAX": 120.0,
    "ATC_STR_DEC_MAX": 0.0,
    "ATC_ACCEL_MAX": 1.0,
    "ATC_DECEL_MAX": 0.0,
}


def test_the_real_rovers_parameters_bound_turn_rate_turn_acceleration_and_both_speeds() -> None:
    limits = {x.key: x for x in limits_from_parameters(REAL_ROVER)}
    assert limits["max_yaw_rate_radps"].value == pytest.approx(2.0943951)  # 120 °/s
    assert limits["max_yaw_accel_radps2"].value == pytest.approx(2.0943951)  # 120 °/s²
    assert limits["max_accel_mps2"].value == 1.0
    assert limits["max_decel_mps2"] == VehicleLimit(
        "max_decel_mps2", 1.0, "ATC_DECEL_MAX = 0 (ATC_ACCEL_MAX = 1 m/s²)"
    )
    assert limits["max_yaw_accel_radps2"].source == "ATC_STR_ACC_MAX = 120 deg/s²"


def test_zero_missing_and_nonsense_bound_nothing() -> None:
    none = {"ATC_STR_RAT_MAX": 0.0, "ATC_STR_ACC_MAX": None, "ATC_ACCEL_MAX": math.nan}
    assert limits_from_parameters(none) == ()
    # without an acceleration limit, ATC_DECEL_MAX = 0 bounds nothing either
    assert limits_from_parameters({"ATC_ACCEL_MAX": 0.0, "ATC_DECEL_MAX": 0.0}) == ()


def test_a_turn_deceleration_limit_tighter_than_the_acceleration_one_wins() -> None:
    limits = limits_from_parameters({"ATC_STR_ACC_MAX": 120.0, "ATC_STR_DEC_MAX": 60.0})
    vehicle, lines = within_limits(VehicleParams(max_yaw_accel_radps2=6.0), limits)
    assert vehicle.max_yaw_accel_radps2 == pytest.approx(math.pi / 3.0)  # 60 °/s²
    assert lines == [
        "yaw acceleration limited to 2.09 rad/s² by ATC_STR_ACC_MAX = 120 deg/s² "
        "([vehicle] max_yaw_accel_radps2 = 6)",
        "yaw acceleration limited to 1.05 rad/s² by ATC_STR_DEC_MAX = 60 deg/s² "
        "([vehicle] max_yaw_accel_radps2 = 6)",
    ]


def test_the_config_keeps_every_limit_within_the_vehicles_and_nothing_else_changes() -> None:
    """The shipped ArduPilot config once asked 3 rad/s² of this vehicle (issue 28)."""
    configured = VehicleParams(
        max_speed_mps=1.0,
        max_yaw_rate_radps=1.5,  # within 2.09: kept
        max_accel_mps2=0.5,  # within 1: kept
        max_decel_mps2=2.0,  # the vehicle brakes at 1 m/s²
        max_yaw_accel_radps2=3.0,  # beyond 2.09 rad/s²
    )
    vehicle, lines = within_limits(configured, limits_from_parameters(REAL_ROVER))
    assert vehicle == VehicleParams(
        max_speed_mps=1.0,
        max_yaw_rate_radps=1.5,
        max_accel_mps2=0.5,
        max_decel_mps2=1.0,
        max_yaw_accel_radps2=math.radians(120.0),
    )
    assert [line.split(" by ")[0] for line in lines] == [
        "yaw acceleration limited to 2.09 rad/s²",
        "deceleration limited to 1 m/s²",
    ]
    assert within_limits(vehicle, limits_from_parameters(REAL_ROVER)) == (vehicle, [])


def test_the_shipped_ardupilot_config_is_within_the_recorded_real_vehicle() -> None:
    config = load_config(ROOT / "configs" / "ardupilot-sitl.toml")
    vehicle, lines = within_limits(config.vehicle, limits_from_parameters(REAL_ROVER))
    assert lines == [] and vehicle == config.vehicle
