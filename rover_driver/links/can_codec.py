"""The rover's CAN protocol: the project DBC (``rover_driver/data/rover.dbc``) as a codec.

One codec object serves both ends, the driver's CAN link and the simulator's CAN node, so
they cannot drift apart. It is pure (bytes in, values out; no bus, no clock) and works on
:class:`CanFrame`, so python-can's ``Message`` stays in the modules that own a bus.

Every frame is 8 bytes and carries, as AUTOSAR E2E profile 1 does, a 4-bit rolling
``Counter`` (+1 mod 16 per frame of that id) and a ``CRC``: CRC-8 SAE J1850 (polynomial
0x1D, init 0xFF, final xor 0xFF, check value 0x4B), computed with the ``anycrc`` library over
the frame's id (low byte, high byte: the E2E "data id") and then bytes 0–6; the CRC is
byte 7. A frame is rejected (and counted by the receiver) for an unknown id, a wrong
length, a bad checksum, a value outside the DBC's [min, max], and, by
:class:`CounterCheck`, a repeated or stale counter.

The pose is one sample split over two frames that carry the same counter value:
``RoverPosePosition`` (x, y) and ``RoverPoseHeading`` (heading, measurement time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from importlib import resources
from typing import Any, ClassVar, NamedTuple

import anycrc
import cantools
import cantools.database

from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.can import DBC_BASE_ID, CanIdParams

FRAME_LENGTH = 8
COUNTER_MODULO = 16
#: the pose's MeasTime signal is a 32-bit microsecond count: it wraps every 71.6 minutes
MEAS_TIME_WRAP_US = 1 << 32
_CRC = anycrc.Model("CRC8-SAE-J1850")  # C implementation: 0.3 µs a frame


class FrameKind(StrEnum):
    """The protocol's frames (DBC message names in the comments)."""

    POSE_POSITION = "pose_position"  # RoverPosePosition, vehicle → driver
    POSE_HEADING = "pose_heading"  # RoverPoseHeading, vehicle → driver
    WHEEL_FEEDBACK = "wheel_feedback"  # RoverWheelFeedback, vehicle → driver
    VEHICLE_STATUS = "vehicle_status"  # RoverStatus, vehicle → driver
    WHEEL_SETPOINT = "wheel_setpoint"  # DriverWheelSetpoint, driver → vehicle
    DRIVER_HEARTBEAT = "driver_heartbeat"  # DriverHeartbeat, driver → vehicle


_DBC_NAMES = {
    FrameKind.POSE_POSITION: "RoverPosePosition",
    FrameKind.POSE_HEADING: "RoverPoseHeading",
    FrameKind.WHEEL_FEEDBACK: "RoverWheelFeedback",
    FrameKind.VEHICLE_STATUS: "RoverStatus",
    FrameKind.WHEEL_SETPOINT: "DriverWheelSetpoint",
    FrameKind.DRIVER_HEARTBEAT: "DriverHeartbeat",
}


#: the frames each end sends
VEHICLE_FRAMES = frozenset(
    {
        FrameKind.POSE_POSITION,
        FrameKind.POSE_HEADING,
        FrameKind.WHEEL_FEEDBACK,
        FrameKind.VEHICLE_STATUS,
    }
)
DRIVER_FRAMES = frozenset({FrameKind.WHEEL_SETPOINT, FrameKind.DRIVER_HEARTBEAT})


class Rejection(StrEnum):
    """Why a received frame was not used; links count these by value."""

    UNKNOWN_ID = "unknown_id"
    WRONG_LENGTH = "wrong_length"
    BAD_CHECKSUM = "bad_checksum"
    OUT_OF_RANGE = "out_of_range"
    REPEATED_COUNTER = "repeated_counter"
    STALE_COUNTER = "stale_counter"
    ERROR_FRAME = "error_frame"
    REMOTE_FRAME = "remote_frame"
    UNPAIRED_POSE = "unpaired_pose"  # a pose half whose other half never came


class VehicleState(IntEnum):
    BOOT = 0
    READY = 1
    DRIVING = 2
    STOPPED = 3
    FAULT = 4


@dataclass(frozen=True, slots=True)
class CanFrame:
    """A CAN frame as the codec sees it (python-can's Message stays at the bus)."""

    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_error_frame: bool = False
    is_remote_frame: bool = False


@dataclass(frozen=True, slots=True)
class CanFrameRecord:
    """A frame as the log records it (``/can/rx``, ``/can/tx``)."""

    schema_title: ClassVar[str] = "rover_driver.CanFrame"

    id: int
    extended: bool
    error_frame: bool
    remote_frame: bool
    dlc: int
    data: str  # the payload as hex

    @classmethod
    def of(cls, frame: CanFrame) -> CanFrameRecord:
        return cls(
            frame.arbitration_id,
            frame.is_extended_id,
            frame.is_error_frame,
            frame.is_remote_frame,
            len(frame.data),
            frame.data.hex(),
        )

    def frame(self) -> CanFrame:
        return CanFrame(self.id, bytes.fromhex(self.data), self.extended)


class Decoded(NamedTuple):
    """A frame that passed every per-frame check: its kind, counter and scaled signals."""

    kind: FrameKind
    counter: int
    signals: dict[str, float]


def load_database() -> Any:
    """The project DBC, freshly parsed (each codec renumbers its own copy)."""
    text = resources.files("rover_driver").joinpath("data/rover.dbc").read_text("utf-8")
    return cantools.database.load_string(text, database_format="dbc")


class RoverCanCodec:
    """Encodes and checks the protocol's frames for one set of :class:`CanIdParams`."""

    def __init__(self, ids: CanIdParams | None = None) -> None:
        self.ids = ids or CanIdParams()
        self._db = load_database()
        self._messages: dict[FrameKind, Any] = {}
        for kind, name in _DBC_NAMES.items():
            message = self._db.get_message_by_name(name)
            message.frame_id = self._resolve_id(kind, message.frame_id)
            self._messages[kind] = message
        self._db.refresh()
        self._by_id = {m.frame_id: kind for kind, m in self._messages.items()}
        if len(self._by_id) != len(self._messages):
            raise ConfigError(f"CAN ids must be distinct, got {self.frame_ids()}")
        self._ranges = {
            kind: [(s.name, s.minimum, s.maximum) for s in m.signals if s.name != "CRC"]
            for kind, m in self._messages.items()
        }

    def _resolve_id(self, kind: FrameKind, dbc_id: int) -> int:
        explicit = int(getattr(self.ids, f"{kind.value}_id"))
        return explicit if explicit else self.ids.base_id + (dbc_id - DBC_BASE_ID)

    def frame_ids(self) -> dict[str, int]:
        """The id each frame kind uses, e.g. for a bus filter or the docs."""
        return {kind.value: m.frame_id for kind, m in self._messages.items()}

    def cycle_time_s(self, kind: FrameKind) -> float:
        """The frame's nominal period from the DBC's ``GenMsgCycleTime`` (s)."""
        return float(self._messages[kind].cycle_time) * 1e-3

    def max_wheel_speed_radps(self) -> float:
        """The fastest wheel setpoint the protocol carries, either way (the DBC's range)."""
        low, high = self.signal_range(FrameKind.WHEEL_SETPOINT, "Left")
        return min(-low, high)

    def signal_range(self, kind: FrameKind, signal: str) -> tuple[float, float]:
        for name, low, high in self._ranges[kind]:
            if name == signal:
                return float(low), float(high)
        raise KeyError(f"{kind.value} has no signal {signal!r}")

    # --- encoding ---------------------------------------------------------------------

    def encode(self, kind: FrameKind, signals: dict[str, float], counter: int) -> CanFrame:
        """A frame with its counter and CRC. Values outside the DBC range raise LinkError."""
        message = self._messages[kind]
        values = {**signals, "Counter": counter % COUNTER_MODULO, "CRC": 0}
        # our own strict check (cantools' strict mode costs more than the encoding itself)
        for name, low, high in self._ranges[kind]:
            value = values.get(name)
            if value is None or not (low <= value <= high):
                raise LinkError(
                    f"cannot encode {message.name} {signals}: {name} = {value!r} "
                    f"is outside {low:g}..{high:g}"
                )
        if len(values) != len(self._ranges[kind]) + 1:
            raise LinkError(f"cannot encode {message.name} {signals}: unexpected signals")
        try:
            payload = message.encode(values, strict=False)
        except (cantools.database.EncodeError, KeyError, ValueError, TypeError) as exc:
            raise LinkError(f"cannot encode {message.name} {signals}: {exc}") from exc
        data = payload[:7] + bytes([frame_checksum(message.frame_id, payload)])
        return CanFrame(message.frame_id, data)

    # --- decoding ---------------------------------------------------------------------

    def decode(
        self, frame: CanFrame, accept: frozenset[FrameKind] | None = None
    ) -> Decoded | Rejection:
        """Check one received frame; a :class:`Rejection` says why it is not usable.

        ``accept`` limits the kinds this receiver takes (the driver takes the vehicle's
        frames, the vehicle the driver's); others count as unknown ids. Never raises: any
        frame is either decoded or rejected.
        """
        if frame.is_error_frame:
            return Rejection.ERROR_FRAME
        if frame.is_remote_frame:
            return Rejection.REMOTE_FRAME
        kind = None if frame.is_extended_id else self._by_id.get(frame.arbitration_id)
        if kind is None or (accept is not None and kind not in accept):
            return Rejection.UNKNOWN_ID
        data = bytes(frame.data)
        if len(data) != FRAME_LENGTH:
            return Rejection.WRONG_LENGTH
        if data[7] != frame_checksum(frame.arbitration_id, data):
            return Rejection.BAD_CHECKSUM
        try:
            signals = self._messages[kind].decode(data, decode_choices=False, scaling=True)
        except (cantools.database.DecodeError, ValueError) as exc:  # pragma: no cover
            del exc  # cannot happen for 8 valid bytes of this DBC; rejected all the same
            return Rejection.WRONG_LENGTH
        for name, low, high in self._ranges[kind]:
            value = signals[name]
            if not (low <= value <= high) or not math.isfinite(value):
                return Rejection.OUT_OF_RANGE
        counter = int(signals.pop("Counter"))
        signals.pop("CRC")
        return Decoded(kind, counter, {k: float(v) for k, v in signals.items()})


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) of ``data``."""
    return int(_CRC.calc(data))


def frame_checksum(frame_id: int, payload: bytes) -> int:
    """The frame's CRC: over the data id (frame id, low byte first) and bytes 0..6."""
    return crc8_sae_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + payload[:7])


class CounterCheck:
    """The receiver's side of the rolling counter, per frame kind (E2E profile 1 style).

    Let Δ = (counter − last accepted) mod 16. Δ = 0 is a repeated frame; Δ in
    1..``max_delta`` is accepted (Δ − 1 frames were lost); anything else is stale (old or
    out of order). After a stale frame, or when the last accepted frame of that kind is
    older than ``resync_after_s``, the next frame is taken as the new reference, so the
    check resynchronises after an outage.
    """

    def __init__(self, max_delta: int = 3, resync_after_s: float = 0.5) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be in 1..15, got {max_delta}")
        self.max_delta = max_delta
        self.resync_after_s = resync_after_s
        self._last: dict[FrameKind, tuple[int, float]] = {}

    def check(self, kind: FrameKind, counter: int, now_s: float) -> Rejection | None:
        last = self._last.get(kind)
        self._last[kind] = (counter, now_s)
        if last is None or now_s - last[1] > self.resync_after_s:
            return None
        delta = (counter - last[0]) % COUNTER_MODULO
        if delta == 0:
            self._last[kind] = last  # a repeat does not move the reference
            return Rejection.REPEATED_COUNTER
        if delta > self.max_delta:
            return Rejection.STALE_COUNTER  # the reference moves: resynchronise on it
        return None


class CounterSource:
    """The sender's side: the next counter value for each frame kind."""

    def __init__(self) -> None:
        self._next = dict.fromkeys(FrameKind, 0)

    def next(self, kind: FrameKind) -> int:
        value = self._next[kind]
        self._next[kind] = (value + 1) % COUNTER_MODULO
        return value


_DIRECTION = {
    FrameKind.POSE_POSITION: "vehicle → driver",
    FrameKind.POSE_HEADING: "vehicle → driver",
    FrameKind.WHEEL_FEEDBACK: "vehicle → driver",
    FrameKind.VEHICLE_STATUS: "vehicle → driver",
    FrameKind.WHEEL_SETPOINT: "driver → vehicle",
    FrameKind.DRIVER_HEARTBEAT: "driver → vehicle",
}


def protocol_markdown() -> str:
    """Every frame and signal of the DBC as Markdown tables (``python -m
    rover_driver.links.can_codec`` prints it; docs/can.md keeps a checked copy)."""
    codec = RoverCanCodec()
    lines = [
        "| frame | id (base 0x100) | direction | cycle (GenMsgCycleTime) | config key |",
        "| --- | --- | --- | --- | --- |",
    ]
    for kind, message in codec._messages.items():
        offset = message.frame_id - DBC_BASE_ID
        lines.append(
            f"| `{message.name}` | 0x{message.frame_id:03X} (base + 0x{offset:02X}) "
            f"| {_DIRECTION[kind]} | {message.cycle_time} ms | `{kind.value}_id` |"
        )
    lines += [
        "",
        "| frame | signal | bits (start, length) | type | scale | offset | unit | range |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for message in codec._messages.values():
        for s in message.signals:
            signedness = "signed" if s.is_signed else "unsigned"
            values = ""
            if s.choices:
                values = " (" + ", ".join(f"{k} {v}" for k, v in s.choices.items()) + ")"
            lines.append(
                f"| `{message.name}` | `{s.name}` | {s.start}, {s.length} | {signedness} "
                f"| {s.scale:g} | {s.offset:g} | {s.unit or '-'} "
                f"| {s.minimum:.10g} … {s.maximum:.10g}{values} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(protocol_markdown(), end="")
