"""The driver's CAN link: any python-can bus, the project's DBC, wheel-speed setpoints.

The bus is opened through :mod:`rover_driver.links.can_bus` (python-can's usual options,
its own config filling the blanks). The base class's receive loop takes frames off it one
at a time (:meth:`CanLink._handle`): each is checked with
:class:`~rover_driver.links.can_codec.RoverCanCodec` and
:class:`~rover_driver.links.can_codec.CounterCheck`, the two pose halves are paired, and the
latest valid pose (with the vehicle's measurement time) goes to the slot; rejected frames
are counted by reason. The control loop never waits on the bus.

As a half of a split link it hears only the protocol's own ids (the other half may share the
bus: ODrive axes, say). As the pose source (``role = "pose"``) it sends nothing, and its
wheel feedback is not checked against setpoints (it sends none).
"""

from __future__ import annotations

import logging
import math

from rover_driver.errors import ConfigError
from rover_driver.links.base import Command, LinkSetup
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_bus_link import IMPERSONATION_HOLD_S, CanBusLink
from rover_driver.links.can_codec import (
    DRIVER_FRAMES,
    MEAS_TIME_WRAP_US,
    CanFrame,
    CanFrameRecord,
    CounterCheck,
    CounterSource,
    FrameKind,
    Rejection,
    RoverCanCodec,
    VehicleState,
)
from rover_driver.links.contest import ContestWatch
from rover_driver.types import DriverState, Pose2D, WheelSpeeds

log = logging.getLogger(__name__)

_STATUS_FLAGS = ("SetpointTimeout", "WheelLimit", "MotorFault", "EmergencyStop", "LocalisationLost")


class _TimeUnwrapper:
    """Extends the 32-bit microsecond measurement time across its 71.6-minute wrap.

    A raw time is unwrapped to the candidate (raw + k·2³²) nearest to the time predicted
    from the last *accepted* pose and the local time since; only poses the pose gate
    accepted move that reference, so no number of forged frames can shift later poses by
    a wrap.
    """

    def __init__(self) -> None:
        self._reference: tuple[float, float] | None = None  # (unwrapped s, local s)

    def seconds(self, raw_us: int, local_s: float) -> float:
        if self._reference is None:
            return raw_us * 1e-6
        reference_s, reference_local_s = self._reference
        predicted_us = (reference_s + (local_s - reference_local_s)) * 1e6
        wraps = round((predicted_us - raw_us) / MEAS_TIME_WRAP_US)
        return (raw_us + wraps * MEAS_TIME_WRAP_US) * 1e-6

    def accepted(self, t_s: float, local_s: float) -> None:
        self._reference = (t_s, local_s)


#: the vehicle's reports that mean it is not obeying (status flags, then states)
_DISOBEYING_FLAGS = ("EmergencyStop", "MotorFault", "LocalisationLost")
#: the feedback tolerance's part proportional to the setpoint
FEEDBACK_TOLERANCE_FRACTION = 0.3


class CanLink(CanBusLink):
    kind = "can"
    command_type = WheelSpeeds
    params_type = CanLinkParams

    def __init__(self, params: CanLinkParams | None = None, setup: LinkSetup | None = None) -> None:
        self.params = params or CanLinkParams()
        super().__init__(self.params, setup)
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
        self._commanded = WheelSpeeds(0.0, 0.0)
        self._contradicted_since_s: float | None = None
        self._contradiction = ""
        self._impersonated_s = -math.inf
        #: repeated or stale counters on the pose ids: another node sends on them
        self._contest = ContestWatch(self.params.contested_counters_per_s)
        self._vehicle_flags: tuple[int, tuple[str, ...]] | None = None  # (state, flags)
        self._own_ids = frozenset(self.codec.frame_ids().values())

    # --- LinkBase ---------------------------------------------------------------------

    def _open(self) -> None:
        bus = self._open_bus()
        log.info("CAN link open on %s (ids %s)", bus.channel_info, self.codec.frame_ids())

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
        self._commanded = WheelSpeeds(left, right)
        self._transmit(FrameKind.WHEEL_SETPOINT, {"Left": left, "Right": right})

    def _send_status(self, state: DriverState) -> None:
        self._transmit(FrameKind.DRIVER_HEARTBEAT, {"State": int(state)})

    def _condition(self, now: float) -> str:
        with self._lock:
            status_s = self._vehicle_state_s
            flooded = self._contest.contested(now)
        if status_s is not None and now - status_s > self.params.status_timeout_s:
            return f"vehicle status lost ({now - status_s:.1f} s old)"
        if flooded:
            return (
                f"pose counters contested: {self._contest.counted('repeated or stale')} "
                "(another node sends on the pose ids?)"
            )
        return ""

    def _disobedience(self, now: float) -> str:
        with self._lock:
            status = self._vehicle_flags
            impersonated_s = self._impersonated_s
            contradiction = self._contradiction
        if status is not None:
            state, flags = status
            reported = [f for f in _DISOBEYING_FLAGS if f in flags]
            if reported:
                return f"vehicle reports {', '.join(reported)}"
            if state == VehicleState.FAULT:
                return "vehicle in FAULT"
        if now - impersonated_s < IMPERSONATION_HOLD_S:
            return "impersonation: another node sends frames on the driver's ids"
        return contradiction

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
        self._send_frame(
            kind.value, lambda: self.codec.encode(kind, signals, self._counters_out.next(kind))
        )

    def _handle(self, frame: CanFrame) -> None:
        if self.role != "full" and not self._is_own(frame):
            return  # a split link's other half may share the bus: its frames are not ours
        self._count_received()
        if self.wire_tap is not None:
            self.wire_tap("rx", CanFrameRecord.of(frame))
        decoded = self.codec.decode(frame)
        if isinstance(decoded, Rejection):
            self._reject(decoded.value)
            return
        now = self._clock()
        if decoded.kind in DRIVER_FRAMES:  # we never hear our own frames: somebody else's
            self._reject("impersonation")
            with self._lock:
                self._impersonated_s = now
            return
        rejection = self._counters_in.check(decoded.kind, decoded.counter, now)
        if rejection is not None:
            self._reject(rejection.value)
            if decoded.kind in (FrameKind.POSE_POSITION, FrameKind.POSE_HEADING):
                with self._lock:
                    self._contest.note(now)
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
                    self._time.seconds(int(signals["MeasTime"]), now),
                )
            )
        elif decoded.kind is FrameKind.WHEEL_FEEDBACK:
            self._take_feedback(WheelSpeeds(signals["Left"], signals["Right"]), now)
        elif decoded.kind is FrameKind.VEHICLE_STATUS:
            self._take_status(signals)

    def _is_own(self, frame: CanFrame) -> bool:
        """A frame on one of the protocol's ids (or an error frame: the bus's own)."""
        return frame.is_error_frame or (
            not frame.is_extended_id and frame.arbitration_id in self._own_ids
        )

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
        sample = self._deliver_pose(Pose2D(t=head[2], x=pos[1], y=pos[2], theta=head[1]))
        if sample is not None:
            self._time.accepted(sample.pose.t, sample.received_s)

    def _take_status(self, signals: dict[str, float]) -> None:
        number = int(signals["State"])  # 0..4: the codec refused any other value
        state = VehicleState(number).name
        flags = tuple(name for name in _STATUS_FLAGS if signals.get(name))
        with self._lock:
            self._vehicle_flags = (number, flags)
        self._set_vehicle_state(state + (" " + ",".join(flags) if flags else ""))

    def _take_feedback(self, wheels: WheelSpeeds, now: float) -> None:
        """Wheel feedback against the setpoint: a contradiction that lasts
        ``feedback_window_s`` means somebody else drives the wheels (a pose source sends no
        setpoint: its wheels are another link's business)."""
        if self.role == "pose":
            with self._lock:
                self._feedback = wheels
            return
        commanded = self._commanded
        tolerance = self.params.feedback_tolerance_radps
        contradicts = any(
            abs(measured - wanted) > tolerance + FEEDBACK_TOLERANCE_FRACTION * abs(wanted)
            for measured, wanted in ((wheels.left, commanded.left), (wheels.right, commanded.right))
        )
        with self._lock:
            self._feedback = wheels
            if not contradicts:
                self._contradicted_since_s, self._contradiction = None, ""
                return
            if self._contradicted_since_s is None:
                self._contradicted_since_s = now
            lasted_s = now - self._contradicted_since_s
            if lasted_s >= self.params.feedback_window_s and not self._contradiction:
                self._rejected["impersonation"] += 1
                self._contradiction = (
                    f"impersonation: wheels at ({wheels.left:.1f}, {wheels.right:.1f}) rad/s "
                    f"while commanded ({commanded.left:.1f}, {commanded.right:.1f}) for "
                    f"{lasted_s:.1f} s"
                )
                log.warning("CAN link: %s", self._contradiction)
