"""The CAN codec: round trips of every frame and a counted reason for every bad frame."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.can_codec import (
    CanFrame,
    CanIdParams,
    CounterCheck,
    CounterSource,
    FrameKind,
    Rejection,
    RoverCanCodec,
    crc8_sae_j1850,
    frame_checksum,
)

CODEC = RoverCanCodec()

# resolution of each signal (the DBC scale): a round trip is exact to half of it
EXAMPLES = [
    (FrameKind.POSE_POSITION, {"X": -7999.999, "Y": 1234.5678}, {"X": 0.001, "Y": 0.001}),
    (FrameKind.POSE_HEADING, {"Heading": -3.14159, "MeasTime": 4294967295}, {"Heading": 1e-4}),
    (FrameKind.WHEEL_FEEDBACK, {"Left": -299.99, "Right": 12.345}, {"Left": 0.01, "Right": 0.01}),
    (
        FrameKind.VEHICLE_STATUS,
        {
            "State": 3,
            "SetpointTimeout": 1,
            "WheelLimit": 0,
            "MotorFault": 1,
            "EmergencyStop": 0,
            "LocalisationLost": 1,
        },
        {},
    ),
    (FrameKind.WHEEL_SETPOINT, {"Left": 300.0, "Right": -0.004}, {"Left": 0.01, "Right": 0.01}),
    (FrameKind.DRIVER_HEARTBEAT, {"State": 5}, {}),
]


@pytest.mark.parametrize(("kind", "signals", "resolution"), EXAMPLES, ids=str)
def test_every_frame_round_trips_to_its_resolution(kind, signals, resolution) -> None:
    frame = CODEC.encode(kind, signals, counter=9)
    assert len(frame.data) == 8 and not frame.is_extended_id
    decoded = CODEC.decode(frame)
    assert not isinstance(decoded, Rejection), decoded
    assert decoded.kind is kind and decoded.counter == 9
    for name, value in signals.items():
        assert decoded.signals[name] == pytest.approx(
            value, abs=resolution.get(name, 0) / 2 + 1e-12
        )


@given(x=st.floats(-8000, 8000), y=st.floats(-8000, 8000), counter=st.integers(0, 1000))
def test_positions_round_trip_to_half_a_millimetre(x: float, y: float, counter: int) -> None:
    decoded = CODEC.decode(CODEC.encode(FrameKind.POSE_POSITION, {"X": x, "Y": y}, counter))
    assert not isinstance(decoded, Rejection)
    assert decoded.counter == counter % 16
    assert abs(decoded.signals["X"] - x) <= 0.0005 + 1e-9
    assert abs(decoded.signals["Y"] - y) <= 0.0005 + 1e-9


def test_the_checksum_is_crc8_sae_j1850_over_the_id_and_payload() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B  # the CRC catalogue's check value
    frame = CODEC.encode(FrameKind.WHEEL_SETPOINT, {"Left": 1.0, "Right": 2.0}, 0)
    expected = crc8_sae_j1850(bytes([0x20, 0x01]) + frame.data[:7])  # id 0x120, low byte first
    assert frame.data[7] == expected


def test_the_same_payload_under_another_id_fails_the_checksum() -> None:
    frame = CODEC.encode(FrameKind.WHEEL_FEEDBACK, {"Left": 1.0, "Right": 2.0}, 0)
    moved = CanFrame(CODEC.frame_ids()["wheel_setpoint"], frame.data)
    assert CODEC.decode(moved) is Rejection.BAD_CHECKSUM


@pytest.mark.parametrize("bit", range(64))
def test_any_single_bit_flip_is_rejected(bit: int) -> None:
    frame = CODEC.encode(FrameKind.POSE_POSITION, {"X": 1.0, "Y": 2.0}, 3)
    data = bytearray(frame.data)
    data[bit // 8] ^= 1 << (bit % 8)
    assert CODEC.decode(CanFrame(frame.arbitration_id, bytes(data))) is Rejection.BAD_CHECKSUM


def _with_crc(frame_id: int, payload7: bytes) -> CanFrame:
    return CanFrame(frame_id, payload7 + bytes([frame_checksum(frame_id, payload7)]))


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (CanFrame(0x7FF, bytes(8)), Rejection.UNKNOWN_ID),
        (CanFrame(0x110, bytes(8), is_extended_id=True), Rejection.UNKNOWN_ID),
        (CanFrame(0x110, bytes(7)), Rejection.WRONG_LENGTH),
        (CanFrame(0x110, b""), Rejection.WRONG_LENGTH),
        (CanFrame(0x110, bytes(8)), Rejection.BAD_CHECKSUM),
        (CanFrame(0x110, bytes(8), is_error_frame=True), Rejection.ERROR_FRAME),
        (CanFrame(0x110, b"", is_remote_frame=True), Rejection.REMOTE_FRAME),
        # X raw = 8_100_000 → 8100 m, outside the documented ±8000 m, with a valid CRC
        (_with_crc(0x110, (8_100_000).to_bytes(3, "little") + bytes(4)), Rejection.OUT_OF_RANGE),
        # heading raw = 32000 → 3.2 rad > π
        (_with_crc(0x111, (32000).to_bytes(2, "little") + bytes(5)), Rejection.OUT_OF_RANGE),
        # vehicle state 9 is not defined (0..4)
        (_with_crc(0x113, bytes([9]) + bytes(6)), Rejection.OUT_OF_RANGE),
    ],
    ids=lambda v: str(v)[:60],
)
def test_each_bad_frame_is_rejected_with_its_reason(frame: CanFrame, reason: Rejection) -> None:
    assert CODEC.decode(frame) is reason


def test_a_receiver_only_accepts_its_own_direction() -> None:
    setpoint = CODEC.encode(FrameKind.WHEEL_SETPOINT, {"Left": 0.0, "Right": 0.0}, 0)
    vehicle_side = frozenset({FrameKind.POSE_POSITION, FrameKind.POSE_HEADING})
    assert CODEC.decode(setpoint, accept=vehicle_side) is Rejection.UNKNOWN_ID


@given(
    frame_id=st.integers(0, 0x1FFFFFFF),
    data=st.binary(max_size=64),
    extended=st.booleans(),
    error=st.booleans(),
    remote=st.booleans(),
)
def test_decoding_any_frame_never_raises(frame_id, data, extended, error, remote) -> None:
    result = CODEC.decode(CanFrame(frame_id, data, extended, error, remote))
    assert isinstance(result, Rejection) or all(math.isfinite(v) for v in result.signals.values())


@pytest.mark.parametrize("bad", [{"Left": 300.01, "Right": 0.0}, {"Left": math.nan, "Right": 0.0}])
def test_encoding_a_value_outside_the_protocol_raises_link_error(bad) -> None:
    with pytest.raises(LinkError, match="cannot encode DriverWheelSetpoint"):
        CODEC.encode(FrameKind.WHEEL_SETPOINT, bad, 0)


def test_ids_follow_the_base_id_and_can_be_set_one_by_one() -> None:
    codec = RoverCanCodec(CanIdParams(base_id=0x300, wheel_setpoint_id=0x555))
    ids = codec.frame_ids()
    assert ids["pose_position"] == 0x310 and ids["driver_heartbeat"] == 0x321
    assert ids["wheel_setpoint"] == 0x555
    frame = codec.encode(FrameKind.POSE_POSITION, {"X": 0.0, "Y": 0.0}, 0)
    assert frame.arbitration_id == 0x310
    assert not isinstance(codec.decode(frame), Rejection)
    assert CODEC.decode(frame) is Rejection.UNKNOWN_ID  # the default ids do not know it


def test_two_frames_on_one_id_are_refused() -> None:
    with pytest.raises(ConfigError, match="CAN ids must be distinct"):
        RoverCanCodec(CanIdParams(pose_position_id=0x111))  # = the default pose_heading id


def test_counter_check_accepts_steps_and_small_gaps_and_rejects_repeats() -> None:
    check = CounterCheck(max_delta=3, resync_after_s=0.5)
    kind = FrameKind.POSE_POSITION
    results = [check.check(kind, c, 0.01 * i) for i, c in enumerate([5, 6, 6, 9, 10])]
    # 5 first (accepted), 6 (+1), 6 again (repeated), 9 (+3: two lost), 10 (+1)
    assert results == [None, None, Rejection.REPEATED_COUNTER, None, None]


def test_counter_check_rejects_a_stale_frame_then_resynchronises_on_it() -> None:
    check = CounterCheck(max_delta=3)
    kind = FrameKind.WHEEL_FEEDBACK
    assert check.check(kind, 10, 0.00) is None
    assert check.check(kind, 2, 0.01) is Rejection.STALE_COUNTER  # Δ = 8
    assert check.check(kind, 3, 0.02) is None  # the next in sequence from the stale one


def test_counter_check_wraps_and_restarts_after_silence() -> None:
    check = CounterCheck(max_delta=1, resync_after_s=0.5)
    kind = FrameKind.VEHICLE_STATUS
    assert [check.check(kind, c, 0.1 * i) for i, c in enumerate([14, 15, 0, 1])] == [None] * 4
    assert check.check(kind, 9, 2.0) is None  # 1.7 s of silence: any counter starts afresh


def test_counter_source_counts_each_kind_modulo_16() -> None:
    source = CounterSource()
    values = [source.next(FrameKind.WHEEL_SETPOINT) for _ in range(18)]
    assert values[:3] == [0, 1, 2] and values[15:] == [15, 0, 1]
    assert source.next(FrameKind.DRIVER_HEARTBEAT) == 0


def test_the_dbc_states_each_frames_cycle_time_and_both_ends_keep_it() -> None:
    from rover_driver.service import ServiceParams  # noqa: PLC0415
    from sim_bridge.config import CanNodeParams  # noqa: PLC0415

    codec = RoverCanCodec()
    node = CanNodeParams()
    # GenMsgCycleTime, as CAN tools read it, against the defaults that send each frame
    assert codec.cycle_time_s(FrameKind.POSE_POSITION) == 1.0 / node.pose_rate_hz == 0.01
    assert codec.cycle_time_s(FrameKind.POSE_HEADING) == 0.01
    assert codec.cycle_time_s(FrameKind.WHEEL_FEEDBACK) == 1.0 / node.feedback_rate_hz == 0.02
    assert codec.cycle_time_s(FrameKind.VEHICLE_STATUS) == 1.0 / node.status_rate_hz == 0.1
    assert codec.cycle_time_s(FrameKind.WHEEL_SETPOINT) == 1.0 / ServiceParams().rate_hz
    assert codec.cycle_time_s(FrameKind.DRIVER_HEARTBEAT) == 0.1  # the service's status period
