"""The driver's CAN link: any python-can bus, the project's DBC, wheel-speed setpoints.

The bus is opened through :mod:`rover_driver.links.can_bus` (python-can's usual options,
its own config filling the blanks). The base class's receive loop takes frames off it one
at a time (:meth:`CanLink._handle`): each is checked with
:class:`~rover_driver.links.can_codec.RoverCanCodec` and
:class:`~rover_driver.links.can_codec.CounterCheck`, the two pose halves are paired, and the
latest valid pose (with the vehicle's measurement time) goes to the slot; rejected frames
are counted by reason. The control loop never waits on the bus.
"""

from __future__ import annotations

import logging
import math
import threading

from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.base import Command, LinkBase, LinkSetup
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_bus import CanBus
from rover_driver.links.can_codec import (
    MEAS_TIME_WRAP_US,
    VEHICLE_FRAMES,
    CanFrame,
    CanFrameRecord,
    CounterCheck,
    CounterSource,
    FrameKind,
    Rejection,
    RoverCanCodec,
    VehicleState,
)
from rover_driver.types import DriverState, Pose2D, WheelSpeeds

log = logging.getLogger(__name__)

_STATUS_FLAGS = ("SetpointTimeout", "WheelLimit", "MotorFault", "EmergencyStop", "LocalisationLost")
#: how long a send may wait for room in the transmit queue before it counts as failed
SEND_TIMEOUT_S = 0.002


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


class CanLink(LinkBase):
    kind = "can"
    command_type = WheelSpeeds
    params_type = CanLinkParams

    def __init__(self, params: CanLinkParams | None = None, setup: LinkSetup | None = None) -> None:
        super().__init__(setup)
        self.params = params or CanLinkParams()
        self.codec = RoverCanCodec(self.params.ids)
        limit = self.codec.max_wheel_speed_radps()
        max_wheel = (setup or LinkSetup()).max_wheel_speed_radps
        if max_wheel is not None and max_wheel > limit:
            raise ConfigError(
                f"[vehicle] max_wheel_speed_radps = {max_wheel:g}: the CAN "
                f"protocol carries at most {limit:g} rad/s"
            )
        self._setpoint_range = self.codec.signal_range(FrameKind.WHEEL_SETPOINT, "Left")
        self._counters_in = CounterCheck(
            self.params.max_counter_delta, self.params.counter_resync_s
        )
        self._counters_out = CounterSource()
        self._time = _TimeUnwrapper()
        self._pending_position: tuple[int, float, float] | None = None
        self._pending_heading: tuple[int, float, float] | None = None
        self._feedback: WheelSpeeds | None = None
        self._send_lock = threading.Lock()
        self._bus: CanBus | None = None

    # --- LinkBase ---------------------------------------------------------------------

    def _open(self) -> None:
        self._bus = CanBus(self.params)
        log.info("CAN link open on %s (ids %s)", self._bus.channel_info, self.codec.frame_ids())

    def _close(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _receive(self, timeout_s: float) -> CanFrame | None:
        bus = self._bus
        return None if bus is None else bus.receive(timeout_s)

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
        self._transmit(FrameKind.WHEEL_SETPOINT, {"Left": left, "Right": right})

    def _send_status(self, state: DriverState) -> None:
        self._transmit(FrameKind.DRIVER_HEARTBEAT, {"State": int(state)})

    def _condition(self, now: float) -> str:
        with self._lock:
            status_s = self._vehicle_state_s
        if status_s is not None and now - status_s > self.params.status_timeout_s:
            return f"vehicle status lost ({now - status_s:.1f} s old)"
        return ""

    def describe(self) -> str:
        p = self.params
        interface = p.interface or "(python-can config)"
        return f"{interface} {p.channel}, base id 0x{p.ids.base_id:03X}"

    # --- extras -----------------------------------------------------------------------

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
                self.wire_tap("tx", CanFrameRecord.of(frame))
            try:
                bus.send(frame, SEND_TIMEOUT_S)
            except LinkError as exc:
                self._count_sent(ok=False)
                self._set_failure(str(exc))
                log.warning("CAN send of %s failed: %s", kind.value, exc)
                return
        self._count_sent(ok=True)

    def _handle(self, frame: CanFrame) -> None:
        self._count_received()
        if self.wire_tap is not None:
            self.wire_tap("rx", CanFrameRecord.of(frame))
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
