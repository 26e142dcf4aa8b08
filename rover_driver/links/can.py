"""The driver's CAN link: any python-can bus, the project's DBC, wheel-speed setpoints.

Opens ``can.Bus`` with python-can's usual options (``interface``, ``channel``,
``bitrate``, ``config_context``); anything left empty comes from python-can's own config
files (``~/.canrc``, ``/etc/can.conf``) and ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE`` environment variables, so ``virtual``, ``socketcan`` (``vcan0``, ``can0``),
``slcan``, ``pcan``, ... all work. Reception runs on a ``can.Notifier`` thread: it checks
every frame with :class:`~rover_driver.links.can_codec.RoverCanCodec` and
:class:`~rover_driver.links.can_codec.CounterCheck`, pairs the two pose halves, and leaves
the latest valid pose (with the vehicle's measurement time) in the slot; rejected frames
are counted by reason. The control loop never waits on the bus.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.base import Command, LinkBase
from rover_driver.links.can_codec import (
    MEAS_TIME_WRAP_US,
    CanFrame,
    CanIds,
    CounterCheck,
    CounterSource,
    FrameKind,
    Rejection,
    RoverCanCodec,
    VehicleState,
)
from rover_driver.params import param
from rover_driver.types import DriverState, Pose2D, WheelSpeeds

log = logging.getLogger(__name__)

VEHICLE_FRAMES = frozenset(
    {
        FrameKind.POSE_POSITION,
        FrameKind.POSE_HEADING,
        FrameKind.WHEEL_FEEDBACK,
        FrameKind.VEHICLE_STATUS,
    }
)
DRIVER_FRAMES = frozenset({FrameKind.WHEEL_SETPOINT, FrameKind.DRIVER_HEARTBEAT})
_STATUS_FLAGS = ("SetpointTimeout", "WheelLimit", "MotorFault", "EmergencyStop", "LocalisationLost")
#: how long the receive thread waits in one recv(); bounds how long close() takes
NOTIFIER_POLL_S = 0.05
#: how long a send may wait for room in the transmit queue before it counts as failed
_SEND_TIMEOUT_S = 0.002


@dataclass(frozen=True, slots=True)
class CanLinkParams:
    """``[link.can]``: which bus, which ids, how strict the counter check is."""

    interface: str = param(
        "virtual",
        description="python-can interface (virtual, socketcan, slcan, pcan, ...); "
        "empty: python-can's config / CAN_INTERFACE",
    )
    channel: str = param(
        "rover", description="bus channel (vcan0, can0, ...); empty: python-can's config"
    )
    bitrate: int = param(
        0, unit="bit/s", ge=0, le=8_000_000, description="0: the interface's or config's own"
    )
    config_context: str = param("", description="section of python-can's config file to use")
    max_counter_delta: int = param(
        3, ge=1, le=15, description="frames that may be lost between two accepted ones, + 1"
    )
    counter_resync_s: float = param(
        0.5, unit="s", gt=0.0, le=60.0, description="after this silence any counter is accepted"
    )
    status_timeout_s: float = param(
        1.0,
        unit="s",
        gt=0.0,
        le=60.0,
        description="vehicle status older than this (once seen): the link is unhealthy",
    )
    ids: CanIds = param(default_factory=CanIds, description="CAN ids of the frames")


class _TimeUnwrapper:
    """Extends the 32-bit microsecond measurement time across its 71.6-minute wrap.

    Only a step from the last minute before the wrap into the first minute after it counts
    as a wrap, so one bogus timestamp cannot shift every later pose by 71.6 minutes.
    """

    WINDOW_US = 60_000_000

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._offset = 0

    def seconds(self, raw_us: int) -> float:
        last = self._last_raw
        if (
            last is not None
            and last > MEAS_TIME_WRAP_US - self.WINDOW_US
            and raw_us < self.WINDOW_US
        ):
            self._offset += MEAS_TIME_WRAP_US
        self._last_raw = raw_us
        return (raw_us + self._offset) * 1e-6


class CallbackListener(can.Listener):
    """A ``can.Listener`` that hands frames and receive errors to two callbacks."""

    def __init__(
        self, on_message: Callable[[can.Message], None], on_error: Callable[[Exception], None]
    ) -> None:
        self._on_message = on_message
        self._on_error = on_error

    def on_message_received(self, msg: can.Message) -> None:
        self._on_message(msg)

    def on_error(self, exc: Exception) -> None:
        self._on_error(exc)
        time.sleep(NOTIFIER_POLL_S)  # a dead bus raises at once on every recv: do not spin

    def stop(self) -> None:
        pass


def start_notifier(
    bus: Any, on_message: Callable[[can.Message], None], on_error: Callable[[Exception], None]
) -> can.Notifier:
    """A ``can.Notifier`` thread delivering ``bus``'s frames to the callbacks."""
    return can.Notifier(bus, [CallbackListener(on_message, on_error)], timeout=NOTIFIER_POLL_S)


def frame_from_message(msg: can.Message) -> CanFrame:
    return CanFrame(
        arbitration_id=int(msg.arbitration_id),
        data=bytes(msg.data),
        is_extended_id=bool(msg.is_extended_id),
        is_error_frame=bool(msg.is_error_frame),
        is_remote_frame=bool(msg.is_remote_frame),
    )


def frame_record(frame: CanFrame) -> dict[str, Any]:
    """A frame as the recorder logs it."""
    return {
        "id": frame.arbitration_id,
        "extended": frame.is_extended_id,
        "error_frame": frame.is_error_frame,
        "remote_frame": frame.is_remote_frame,
        "dlc": len(frame.data),
        "data": frame.data.hex(),
    }


def message_from_frame(frame: CanFrame) -> can.Message:
    return can.Message(
        arbitration_id=frame.arbitration_id,
        data=frame.data,
        is_extended_id=frame.is_extended_id,
    )


def open_bus(params: CanLinkParams) -> Any:
    """``can.Bus`` from the link parameters, python-can's config filling the blanks."""
    kwargs: dict[str, Any] = {}
    if params.interface:
        kwargs["interface"] = params.interface
    if params.channel:
        kwargs["channel"] = params.channel
    if params.bitrate:
        kwargs["bitrate"] = params.bitrate
    if params.config_context:
        kwargs["config_context"] = params.config_context
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise LinkError(f"cannot open CAN bus {kwargs}: {exc}") from exc


class CanLink(LinkBase):
    kind = "can"
    command_type = WheelSpeeds

    def __init__(
        self,
        params: CanLinkParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        *,
        max_wheel_speed_radps: float | None = None,
        receive: str = "thread",
    ) -> None:
        super().__init__(clock)
        if receive not in ("thread", "poll"):
            raise ValueError(f"receive must be 'thread' or 'poll', got {receive!r}")
        #: "thread": a can.Notifier receives; "poll": the caller drains the bus with poll()
        #: (lock-step runs: one thread, no hand-offs, deterministic)
        self.receive = receive
        self.params = params or CanLinkParams()
        self.codec = RoverCanCodec(self.params.ids)
        low, high = self.codec.signal_range(FrameKind.WHEEL_SETPOINT, "Left")
        if max_wheel_speed_radps is not None and max_wheel_speed_radps > high:
            raise ConfigError(
                f"[vehicle] max_wheel_speed_radps = {max_wheel_speed_radps:g}: the CAN "
                f"protocol carries at most {high:g} rad/s"
            )
        self._setpoint_range = (low, high)
        self._counters_in = CounterCheck(
            self.params.max_counter_delta, self.params.counter_resync_s
        )
        self._counters_out = CounterSource()
        self._time = _TimeUnwrapper()
        self._pending_position: tuple[int, float, float] | None = None
        self._pending_heading: tuple[int, float, float] | None = None
        self._feedback: WheelSpeeds | None = None
        self._send_lock = threading.Lock()
        self._bus: Any = None
        self._notifier: can.Notifier | None = None

    # --- LinkBase ---------------------------------------------------------------------

    def _open(self) -> None:
        self._bus = open_bus(self.params)
        if self.receive == "thread":
            self._notifier = start_notifier(self._bus, self._on_message, self._on_error)
        log.info("CAN link open on %s (ids %s)", self._bus.channel_info, self.codec.frame_ids())

    def _close(self) -> None:
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _send_command(self, command: Command) -> None:
        assert isinstance(command, WheelSpeeds)
        low, high = self._setpoint_range
        left, right = command.left, command.right
        if not all(math.isfinite(v) and low <= v <= high for v in (left, right)):
            log.error(
                "refusing wheel setpoint %s outside %g..%g rad/s: sending zero", command, low, high
            )
            self._count_sent(ok=False)
            left = right = 0.0
        signals = {"Left": left, "Right": right}
        self._transmit(FrameKind.WHEEL_SETPOINT, signals)

    def _send_status(self, state: DriverState) -> None:
        self._transmit(FrameKind.DRIVER_HEARTBEAT, {"State": int(state)})

    def _condition(self, now: float) -> str:
        with self._lock:
            status_s = self._vehicle_state_s
        if status_s is not None and now - status_s > self.params.status_timeout_s:
            return f"vehicle status lost ({now - status_s:.1f} s old)"
        return ""

    # --- extras -----------------------------------------------------------------------

    def poll(self) -> int:
        """Receive every frame waiting on the bus now (``receive = "poll"``); how many."""
        bus, count = self._bus, 0
        while bus is not None:
            try:
                msg = bus.recv(timeout=0.0)
            except (can.CanError, OSError) as exc:
                self._on_error(exc)
                break
            if msg is None:
                break
            self._on_message(msg)
            count += 1
        return count

    def latest_wheel_feedback(self) -> WheelSpeeds | None:
        with self._lock:
            return self._feedback

    # --- bus side ---------------------------------------------------------------------

    def _transmit(self, kind: FrameKind, signals: dict[str, float]) -> None:
        bus = self._bus
        if bus is None:
            raise LinkError("CAN link is not open")
        with self._send_lock:
            frame = self.codec.encode(kind, signals, self._counters_out.next(kind))
            if self.wire_tap is not None:
                self.wire_tap("tx", frame_record(frame))
            try:
                bus.send(message_from_frame(frame), timeout=_SEND_TIMEOUT_S)
            except (can.CanError, OSError) as exc:
                self._count_sent(ok=False)
                self._set_failure(f"send failed: {exc}")
                log.warning("CAN send of %s failed: %s", kind.value, exc)
                return
        self._count_sent(ok=True)

    def _on_error(self, exc: Exception) -> None:
        self._set_failure(f"bus error: {exc}")
        log.warning("CAN bus error: %s", exc)

    def _on_message(self, msg: can.Message) -> None:
        self._count_received()
        frame = frame_from_message(msg)
        if self.wire_tap is not None:
            self.wire_tap("rx", frame_record(frame))
        decoded = self.codec.decode(frame, accept=VEHICLE_FRAMES)
        if isinstance(decoded, Rejection):
            self._reject(decoded.value)
            return
        rejection = self._counters_in.check(decoded.kind, decoded.counter, self._clock())
        if rejection is not None:
            self._reject(rejection.value)
            return
        if self._failure:
            self._set_failure("")  # a valid frame: the bus works again
        signals = decoded.signals
        if decoded.kind is FrameKind.POSE_POSITION:
            self._take_pose_half(position=(decoded.counter, signals["X"], signals["Y"]))
        elif decoded.kind is FrameKind.POSE_HEADING:
            self._take_pose_half(
                heading=(
                    decoded.counter,
                    signals["Heading"],
                    self._time.seconds(int(signals["MeasTime"])),
                )
            )
        elif decoded.kind is FrameKind.WHEEL_FEEDBACK:
            with self._lock:
                self._feedback = WheelSpeeds(signals["Left"], signals["Right"])
        elif decoded.kind is FrameKind.VEHICLE_STATUS:
            self._take_status(signals)

    def _take_pose_half(
        self,
        position: tuple[int, float, float] | None = None,
        heading: tuple[int, float, float] | None = None,
    ) -> None:
        if position is not None:
            if self._pending_position is not None:
                self._reject(Rejection.UNPAIRED_POSE.value)  # its heading half never came
            self._pending_position = position
        if heading is not None:
            if self._pending_heading is not None:
                self._reject(Rejection.UNPAIRED_POSE.value)
            self._pending_heading = heading
        pos, head = self._pending_position, self._pending_heading
        if pos is None or head is None or pos[0] != head[0]:
            return
        self._pending_position = self._pending_heading = None
        self._deliver_pose(Pose2D(t=head[2], x=pos[1], y=pos[2], theta=head[1]))

    def _take_status(self, signals: dict[str, float]) -> None:
        try:
            state = VehicleState(int(signals["State"])).name
        except ValueError:
            state = f"state {int(signals['State'])}"
        flags = [name for name in _STATUS_FLAGS if signals.get(name)]
        self._set_vehicle_state(state + (" " + ",".join(flags) if flags else ""))
