"""The simulated ArduPilot Rover: its controllers against the recording of the real one,
its loop, streams, boot, guided timeout and parameters (no network: the vehicle's
outgoing messages are captured)."""

import itertools
from pathlib import Path

import pytest
from rover_driver.links.mavlink_adapter import ROVER_MODES, mavlink
from rover_driver.types import Pose2D, Twist
from sim_bridge.ardupilot_boot import BootTimeline
from sim_bridge.ardupilot_response import ChannelResponse, slew
from sim_bridge.calibration import compare, exercised, load_sequence, replay
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle, statustext_chunks
from sim_bridge.plant import SimulatedRover

DATA = Path(__file__).resolve().parent.parent / "data" / "ardupilot-rover-skid"
SEQUENCES = sorted(DATA.glob("seq_*.csv"))


class _Captured:
    """Stands in for the connection: every ``mav.<message>_send(...)`` is kept."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, tuple]] = []
        self.mav = self

    def __getattr__(self, name: str):
        message = name.removesuffix("_send")
        return lambda *fields: self.sent.append((message, fields))

    def of(self, message: str) -> list[tuple]:
        return [fields for name, fields in self.sent if name == message]


def _vehicle(**overrides) -> tuple[MavlinkSimVehicle, _Captured]:
    params = MavlinkVehicleParams(**{"boot_time_s": 0.0, **overrides})
    vehicle = MavlinkSimVehicle(SimulatedRover(start=Pose2D(0.0, 0.0, 0.0, 0.0)), "", params)
    captured = _Captured()
    vehicle._conn = captured  # type: ignore[assignment]
    return vehicle, captured


class _Command:
    """A COMMAND_LONG as pymavlink decodes it."""

    def __init__(self, command: int, *params: float) -> None:
        self.command, self.target_system, self.target_component = command, 1, 1
        values = [*params, *([0.0] * (7 - len(params)))]
        for k, value in enumerate(values, start=1):
            setattr(self, f"param{k}", value)

    def get_type(self) -> str:
        return "COMMAND_LONG"


def _acks(captured: _Captured, command: int) -> list[int]:
    return [result for cmd, result in captured.of("command_ack") if cmd == command]


@pytest.mark.parametrize("path", SEQUENCES, ids=lambda p: p.stem)
def test_the_calibrated_vehicle_answers_like_the_recorded_autopilot(path: Path) -> None:
    # every signal the sequence commands is within 3 % of its recorded range (RMS)
    sequence = load_sequence(path)
    result = compare(sequence, replay(sequence))
    speed_used, turn_used = exercised(sequence)
    assert speed_used or turn_used
    if speed_used:
        assert result.speed_share < 0.03, result
    if turn_used:
        assert result.turn_share < 0.03, result


def test_the_ideal_vehicle_is_the_one_the_calibration_replaces() -> None:
    # the instant vehicle misses the recorded speed steps by a fifth of their range
    sequence = load_sequence(DATA / "seq_a_speed_steps.csv")
    ideal = compare(sequence, replay(sequence, MavlinkVehicleParams(ideal=True)))
    assert ideal.speed_share > 0.15


def test_slew_limits_the_growth_and_the_shrinking_separately() -> None:
    assert slew(0.0, 1.0, accel=1.0, decel=3.0, dt=0.1) == pytest.approx(0.1)
    assert slew(1.0, 0.0, accel=1.0, decel=3.0, dt=0.1) == pytest.approx(0.7)
    assert slew(0.1, -1.0, accel=1.0, decel=3.0, dt=0.1) == pytest.approx(0.0)  # sign change
    assert slew(0.2, 0.25, accel=1.0, decel=3.0, dt=0.1) == 0.25
    assert slew(0.0, 5.0, accel=0.0, decel=0.0, dt=0.1) == 5.0  # no limit


def test_a_speed_step_waits_the_dead_time_then_ramps_at_the_acceleration_limit() -> None:
    channel = ChannelResponse(delay_s=0.04, gain=1.0)
    values = [channel.step(1.0, 0.02, accel=1.0, decel=1.0) for _ in range(10)]
    # 2 steps of dead time, then +0.02 m/s per 20 ms
    assert values[:2] == [0.0, 0.0]
    assert values[2] == pytest.approx(0.02)
    assert values[9] == pytest.approx(0.16)
    held = ChannelResponse(delay_s=0.0, gain=2.0, time_constant_s=0.1)
    # first order, exact over the step: 2·(1 − e^(−0.02/0.1)) = 0.3625 with no slew limit
    assert held.step(1.0, 0.02, accel=0.0, decel=0.0) == pytest.approx(0.36254, abs=1e-5)


def test_the_boot_is_the_recorded_one_scaled() -> None:
    boot = BootTimeline(boot_time_s=21.0)  # half the recorded 42 s
    assert not boot.heartbeating(0.4) and boot.heartbeating(0.5)
    assert boot.arming_refusals(0.5) == ("Arm: System not initialised",)
    assert boot.arming_refusals(12.0) == ("Arm: Need Position Estimate",)
    assert not boot.has_origin(9.8) and boot.has_origin(9.9)
    assert boot.arming_refusals(21.0) == ()
    assert (6, "ArduPilot Ready") in boot.texts_between(1.0, 1.2)


def test_arming_is_refused_with_the_vehicles_reasons_until_the_position_estimate() -> None:
    vehicle, captured = _vehicle(boot_time_s=2.0)
    vehicle._on_command(_Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert _acks(captured, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_FAILED]
    assert [text for _, text, *_ in captured.of("statustext")] == [b"Arm: System not initialised"]
    vehicle.advance(2.0)
    vehicle._on_command(_Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert _acks(captured, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)[-1] == mavlink.MAV_RESULT_ACCEPTED
    assert vehicle.armed


def test_guided_asked_for_while_booting_falls_back_to_the_initial_mode() -> None:
    vehicle, captured = _vehicle(boot_time_s=4.2)  # ArduPilot Ready at 0.227 s
    assert vehicle.mode == 16  # INITIALISING
    vehicle._on_command(_Command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, ROVER_MODES["GUIDED"]))
    assert vehicle.mode == ROVER_MODES["GUIDED"]
    vehicle.advance(0.3)
    assert vehicle.mode == ROVER_MODES["MANUAL"]
    texts = [text for _, text, *_ in captured.of("statustext")]
    assert b"ArduPilot Ready" in texts and b"Flight mode change failed" in texts


def test_a_40_hz_stream_comes_from_the_50_hz_loop_20_20_20_40_ms_apart() -> None:
    vehicle, captured = _vehicle(stream_rate_hz=0.0)
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    vehicle._on_command(_Command(interval, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000))
    vehicle._on_command(_Command(interval, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25000))
    assert _acks(captured, interval) == [mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_ACCEPTED]
    chunks = captured.of("statustext")
    assert len(chunks) == 2 and chunks[0][2] == chunks[1][2] != 0  # one id, two chunks
    assert [c[3] for c in chunks] == [0, 1]
    assert (chunks[0][1] + chunks[1][1]).decode() == (
        "Requested rate for message ID 32 too fast. Increase SCHED_LOOP_RATE"
    )
    for _ in range(50):
        vehicle.advance(0.02)
    times = [fields[0] for fields in captured.of("local_position_ned")]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert sorted(set(gaps)) == [20, 40] and "40, 40" not in str(gaps)
    steady = gaps[5:]  # after the first 100 ms: 3 of every 4 gaps are 20 ms (mean 25 ms)
    assert sum(steady) / len(steady) == pytest.approx(25.0, abs=0.7)


def test_each_position_comes_after_the_attitude_of_its_own_time_as_ardupilot_sends_them() -> None:
    # real ArduPilot (../shared/data/ardupilot-sitl-closed-loop/fig8_1.mcap): at every
    # LOCAL_POSITION_NED's arrival the latest ATTITUDE has its time_boot_ms (705 of 705), so
    # the driver pairs them as they are; sent the other way round it paired each position
    # with the attitude 20–40 ms older, carried forward by a yaw rate that lags 40 ms
    vehicle, captured = _vehicle(stream_rate_hz=0.0)
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    vehicle._on_command(_Command(interval, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25000))
    vehicle._on_command(_Command(interval, mavlink.MAVLINK_MSG_ID_ATTITUDE, 25000))
    for _ in range(50):
        vehicle.advance(0.02)
    latest_attitude_ms, paired = None, []
    for name, fields in captured.sent:
        if name == "attitude":
            latest_attitude_ms = fields[0]
        elif name == "local_position_ned":
            paired.append(fields[0] == latest_attitude_ms)
    assert len(paired) == 41 and all(paired)  # 1 s at 40 Hz, from the first loop on


def test_default_telemetry_flows_without_any_request() -> None:
    vehicle, captured = _vehicle()  # MAV1_POSITION = MAV1_EXTRA1 = MAV1_EXT_STAT = 1 Hz
    vehicle.advance(2.05)
    assert len(captured.of("global_position_int")) == 3  # from the first loop on, 1 s apart
    assert len(captured.of("attitude")) == 3 and len(captured.of("sys_status")) == 3
    lat, lon = captured.of("global_position_int")[0][1:3]
    assert (lat, lon) == (-353632621, 1491652374)  # the home


def test_the_guided_timeout_keeps_the_last_setpoint_3_s_then_brakes_at_the_limit() -> None:
    vehicle, captured = _vehicle(stream_rate_hz=0.0)
    vehicle.mode, vehicle.armed = ROVER_MODES["GUIDED"], True
    for _ in range(150):  # 3 s at 1 m/s
        vehicle.apply_setpoint(Twist(1.0, 0.0))
        vehicle.advance(0.02)
    x_last = vehicle.rover.state.x
    for _ in range(400):  # 8 s without setpoints
        vehicle.advance(0.02)
    texts = [text for _, text, *_ in captured.of("statustext")]
    assert texts == [b"target not received last 3secs, stopping"]
    # recorded: 3.76 m after the last setpoint (3 s at ~1.02 m/s, then 1 m/s² to a stop)
    assert vehicle.rover.state.x - x_last == pytest.approx(3.76, abs=0.15)
    assert vehicle.reported == Twist(0.0, 0.0) or abs(vehicle.reported.v) < 1e-3


def test_a_parameter_set_takes_effect_and_is_echoed() -> None:
    vehicle, captured = _vehicle(stream_rate_hz=0.0)

    class _ParamSet:
        param_id, param_value, target_system, target_component = "ATC_ACCEL_MAX", 0.5, 1, 1

        def get_type(self) -> str:
            return "PARAM_SET"

    vehicle._on_message(_ParamSet())
    name, value, *_ = captured.of("param_value")[-1]
    assert (name, value) == (b"ATC_ACCEL_MAX", 0.5)
    vehicle.mode, vehicle.armed = ROVER_MODES["GUIDED"], True
    for _ in range(50):  # 1 s of 1 m/s setpoints at 0.5 m/s²: about 0.5 m/s minus the lag
        vehicle.apply_setpoint(Twist(1.0, 0.0))
        vehicle.advance(0.02)
    assert 0.3 < vehicle.reported.v < 0.5


def test_statustext_is_chunked_as_ardupilot_does() -> None:
    assert statustext_chunks("short") == [b"short"]
    long = "x" * 50 + "yz"
    assert statustext_chunks(long) == [b"x" * 50, b"yz"]
    assert statustext_chunks("a" * 100) == [b"a" * 50, b"a" * 50]
