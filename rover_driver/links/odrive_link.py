"""The driver's ODrive link: two ODrive axes on CAN (CANSimple), wheel odometry as the pose.

Setpoints are wheel speeds (rad/s), sent as each axis's ``Set_Input_Vel`` in motor turns/s
(× ``gear_ratio`` / 2π, the sign of the axis's ``direction``). The pose is the wheels'
odometry (:class:`~rover_driver.control.odometry.WheelOdometry`) from the axes' cyclic
``Get_Encoder_Estimates``: a pose each time both axes have reported, stamped with its
arrival time less ``odometry_latency_s`` (the axes' messages carry no time).

Start-up (:meth:`OdriveLink.readiness`, asked every period while the service waits, never
blocking): each axis goes clear errors → velocity control with the velocity ramp → closed
loop, each step confirmed by the axis's heartbeat and repeated after
``startup_timeout_s`` when it was not. Then, as the obedience monitor, an axis that reports
an error (ODrive's own names: ``WATCHDOG_TIMER_EXPIRED``, ``DRV_FAULT``, ...) or leaves
closed-loop control makes the vehicle "not obeying" (the service stops the run), as does
a command to the axes that the link did not send (another node driving them: impersonation,
for ``IMPERSONATION_HOLD_S`` after the last one); a heartbeat older than
``heartbeat_timeout_s`` makes the link unhealthy (failsafe). At the end
(:meth:`OdriveLink.finish`) both axes get zero velocity, and IDLE once their encoders say
the wheels stopped (or after ``finish_timeout_s``).

As the pose link beside another that takes the setpoints (``role = "pose"``: the axes'
encoders as the pose while another controller drives them) it only listens: no start-up,
no setpoint, no IDLE at the end; an axis error or a lost heartbeat is a problem (its
encoder estimates are the pose), commands from other nodes are not its business.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from rover_driver.control.odometry import WheelOdometry
from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.base import Command, LinkSetup
from rover_driver.links.can_bus_link import IMPERSONATION_HOLD_S, CanBusLink
from rover_driver.links.can_codec import CanFrame, CanFrameRecord
from rover_driver.links.odrive import (
    OdriveLinkParams,
    direction_sign,
    motor_turns,
    wheel_rad,
)
from rover_driver.links.odrive_codec import (
    AXIS_STATE_CLOSED_LOOP_CONTROL,
    AXIS_STATE_IDLE,
    CONTROL_MODE_VELOCITY,
    FROM_ODRIVE,
    INPUT_MODE_VEL_RAMP,
    OdriveCodec,
    OdriveMessage,
)
from rover_driver.links.odrive_codec import Command as Cmd
from rover_driver.types import DriverState, WheelSpeeds

log = logging.getLogger(__name__)
#: a wheel slower than this (motor turns/s) has stopped, for the end-of-run IDLE
_STOPPED_TURNS_PER_S = 0.05


#: an encoder estimate may move this much (motor turns) more than its velocity explains:
#: quantisation and the estimator's own filtering
JUMP_SLACK_TURNS = 0.25
#: ... and for this much longer than the local time between two estimates (s): CAN frames
#: that queue and arrive together
JUMP_TIME_SLACK_S = 0.1


class _Step:
    """Start-up steps of one axis."""

    CLEAR_ERRORS = "clear errors"
    CONTROLLER_MODE = "velocity control"
    CLOSED_LOOP = "closed loop"
    READY = "ready"


@dataclass
class _Axis:
    """What the link knows of one ODrive axis."""

    name: str  # "left" / "right"
    node_id: int
    sign: float  # +1: positive motor turns drive the rover forward
    heartbeat_s: float | None = None  # local time of the last heartbeat
    error: int = 0
    state: int = 0
    position_turns: float | None = None
    velocity_turns_per_s: float = 0.0
    fresh_estimate: bool = False  # an encoder estimate since the last odometry update
    estimate_s: float | None = None  # local time of the last encoder estimate
    step: str = _Step.CLEAR_ERRORS
    step_sent_s: float | None = None  # when the current step's request went out
    ready_once: bool = False

    def label(self) -> str:
        return f"ODrive {self.name} (node {self.node_id})"


class OdriveLink(CanBusLink):
    kind = "odrive"
    label = "ODrive"
    command_type = WheelSpeeds
    params_type = OdriveLinkParams

    def __init__(
        self, params: OdriveLinkParams | None = None, setup: LinkSetup | None = None
    ) -> None:
        self.params = p = params or OdriveLinkParams()
        setup = setup or LinkSetup()
        super().__init__(p, setup)
        if setup.max_wheel_speed_radps is not None and (
            setup.max_wheel_speed_radps > p.wheel_limit_radps()
        ):
            raise ConfigError(
                f"[vehicle] max_wheel_speed_radps = {setup.max_wheel_speed_radps:g}: the "
                f"ODrive axes turn the wheels at most {p.wheel_limit_radps():g} rad/s"
            )
        if p.left_node_id == p.right_node_id:
            raise ConfigError("[link.odrive] the two axes need their own node ids")
        self.codec = OdriveCodec(p.dbc_version)
        self._axes = {
            p.left_node_id: _Axis("left", p.left_node_id, direction_sign(p.left_direction)),
            p.right_node_id: _Axis("right", p.right_node_id, direction_sign(p.right_direction)),
        }
        self._left, self._right = self._axes[p.left_node_id], self._axes[p.right_node_id]
        self._odometry: WheelOdometry | None = None
        if setup.wheel_radius_m is not None and setup.track_width_m is not None:
            self._odometry = WheelOdometry(setup.wheel_radius_m, setup.track_width_m)
        self._polled = setup.receive == "poll"  # (no receive thread: finish() drains the bus)
        #: (local time, what) of the last command to our axes that we did not send
        self._impersonated: tuple[float, str] | None = None
        #: an encoder position jump its velocity cannot explain: the odometry is lost for
        #: the rest of the run (sticky, also across a reopen); watched while the odometry
        #: is this link's pose (a wheels-only link's poses are not used)
        self._discontinuity = ""
        self._watch_jumps = self.role != "wheels"

    # --- LinkBase ---------------------------------------------------------------------

    def _open(self) -> None:
        if self._odometry is None:
            raise LinkError(
                "ODrive link: no wheel geometry for the odometry (LinkSetup wheel_radius_m, "
                "track_width_m)"
            )
        bus = self._open_bus()
        log.info(
            "ODrive link open on %s (left node %d, right node %d, DBC %s)",
            bus.channel_info,
            self.params.left_node_id,
            self.params.right_node_id,
            self.codec.dbc_version,
        )

    def _send_command(self, command: Command) -> None:
        assert isinstance(command, WheelSpeeds)
        limit = self.params.wheel_limit_radps()
        left, right = command.left, command.right
        if not all(math.isfinite(v) and abs(v) <= limit for v in (left, right)):
            log.error("refusing wheel setpoint %s beyond ±%g rad/s: sending zero", command, limit)
            self._count_sent(ok=False)
            left = right = 0.0
        for axis, wheel_radps in ((self._left, left), (self._right, right)):
            self._transmit(
                axis.node_id,
                Cmd.SET_INPUT_VEL,
                {"Input_Vel": motor_turns(wheel_radps, axis.sign, self.params.gear_ratio)},
            )

    def _send_status(self, state: DriverState) -> None:
        del state  # ODrive has no host heartbeat: its watchdog is fed by the setpoints

    def _readiness_now(self) -> str:
        now = self._clock()
        if self.role == "pose":  # another controller drives the axes: no start-up of ours
            return "; ".join(
                f"{axis.label()}: no heartbeat yet"
                for axis in self._axes.values()
                if axis.heartbeat_s is None
            )
        waiting = [reason for axis in self._axes.values() if (reason := self._start_up(axis, now))]
        return "; ".join(waiting)

    def _condition(self, now: float) -> str:
        lost = []
        for axis in self._axes.values():
            with self._lock:
                heartbeat_s = axis.heartbeat_s
            if heartbeat_s is None:
                continue  # not yet heard: readiness says so
            age_s = now - heartbeat_s
            if age_s > self.params.heartbeat_timeout_s:
                lost.append(f"{axis.label()}: heartbeat lost ({age_s:.1f} s old)")
        if self.role == "pose":  # an axis in error may not report its encoder truly
            lost += self._axis_errors()
        with self._lock:
            if self._discontinuity:
                lost.append(self._discontinuity)
        return "; ".join(lost)

    def _axis_errors(self) -> list[str]:
        """Each axis's active errors by ODrive's names."""
        reasons = []
        for axis in self._axes.values():
            with self._lock:
                error = axis.error
            if error:
                reasons.append(f"{axis.label()}: {', '.join(self.codec.error_names(error))}")
        return reasons

    def _disobedience(self, now: float) -> str:
        if self.role == "pose":
            return ""  # the axes are not driven by this link: their state is not its call
        reasons = []
        with self._lock:
            impersonated = self._impersonated
        if impersonated is not None and now - impersonated[0] < IMPERSONATION_HOLD_S:
            reasons.append(f"impersonation: another node sent {impersonated[1]}")
        reasons += self._axis_errors()
        for axis in self._axes.values():
            with self._lock:
                error, state, ready_once = axis.error, axis.state, axis.ready_once
            if not error and ready_once and state != AXIS_STATE_CLOSED_LOOP_CONTROL:
                reasons.append(f"{axis.label()}: left closed loop ({self.codec.state_name(state)})")
        return "; ".join(reasons)

    def finish(self) -> None:
        """Zero velocity, then IDLE once the wheels stopped (bounded; never raises); a pose
        link leaves the axes to whoever drives them."""
        if self._bus is None or self.role == "pose":
            return
        try:
            for axis in self._axes.values():
                self._transmit(axis.node_id, Cmd.SET_INPUT_VEL, {"Input_Vel": 0.0})
            deadline = time.monotonic() + self.params.finish_timeout_s
            while time.monotonic() < deadline and not self._wheels_stopped():
                if self._polled:
                    self.poll()
                time.sleep(0.01)
            if not self._wheels_stopped():
                log.warning(
                    "ODrive link: wheels still turning after %g s; setting IDLE anyway",
                    self.params.finish_timeout_s,
                )
            for axis in self._axes.values():
                self._transmit(
                    axis.node_id, Cmd.SET_AXIS_STATE, {"Axis_Requested_State": AXIS_STATE_IDLE}
                )
        except Exception as exc:  # finishing: best effort
            log.warning("ODrive link: finish failed: %s", exc)

    def describe(self) -> str:
        p = self.params
        interface = p.interface or "(python-can config)"
        return (
            f"{interface} {p.channel}, ODrive nodes {p.left_node_id} (left) and "
            f"{p.right_node_id} (right), DBC {p.dbc_version}"
        )

    def report(self) -> list[str]:
        lines = []
        for axis in self._axes.values():
            with self._lock:
                state, error = axis.state, axis.error
            errors = ", ".join(self.codec.error_names(error)) or "no error"
            lines.append(f"{axis.label()}: {self.codec.state_name(state)}, {errors}")
        return lines

    # --- extras -----------------------------------------------------------------------

    def wheel_speeds(self) -> WheelSpeeds:
        """The wheels' speeds the encoders report (rad/s)."""
        with self._lock:
            return WheelSpeeds(
                self._wheel(self._left, self._left.velocity_turns_per_s),
                self._wheel(self._right, self._right.velocity_turns_per_s),
            )

    # --- start-up ---------------------------------------------------------------------

    def _start_up(self, axis: _Axis, now: float) -> str:
        """Advance ``axis``'s start-up by what its heartbeat confirms and send the current
        step's request when it is due; why the axis is not ready ("" when it is)."""
        with self._lock:
            if axis.heartbeat_s is None:
                return f"{axis.label()}: no heartbeat yet"
            if axis.step == _Step.READY:
                return ""  # from here on the obedience monitor watches it
            error, state = axis.error, axis.state
            if error and axis.step != _Step.CLEAR_ERRORS:
                axis.step, axis.step_sent_s = _Step.CLEAR_ERRORS, None
            if axis.step == _Step.CLEAR_ERRORS and not error:
                axis.step, axis.step_sent_s = _Step.CONTROLLER_MODE, None
            if axis.step == _Step.CLOSED_LOOP and state == AXIS_STATE_CLOSED_LOOP_CONTROL:
                axis.step, axis.ready_once = _Step.READY, True
                return ""
            step = axis.step
            due = axis.step_sent_s is None or now - axis.step_sent_s >= (
                self.params.startup_timeout_s
            )
            if due:
                axis.step_sent_s = now
                if step == _Step.CONTROLLER_MODE:  # no heartbeat field confirms the mode:
                    axis.step = _Step.CLOSED_LOOP  # closed loop follows it at once
        if due:
            self._request(axis, step)
            if step == _Step.CONTROLLER_MODE:
                self._request(axis, _Step.CLOSED_LOOP)
        errors = ", ".join(self.codec.error_names(error))
        detail = self.codec.state_name(state) + (f", {errors}" if errors else "")
        return f"{axis.label()}: waiting for {axis.step} ({detail})"

    def _request(self, axis: _Axis, step: str) -> None:
        if step == _Step.CLEAR_ERRORS:
            self._transmit(axis.node_id, Cmd.CLEAR_ERRORS, {})
        elif step == _Step.CONTROLLER_MODE:
            self._transmit(
                axis.node_id,
                Cmd.SET_CONTROLLER_MODE,
                {"Control_Mode": CONTROL_MODE_VELOCITY, "Input_Mode": INPUT_MODE_VEL_RAMP},
            )
        elif step == _Step.CLOSED_LOOP:
            self._transmit(
                axis.node_id,
                Cmd.SET_AXIS_STATE,
                {"Axis_Requested_State": AXIS_STATE_CLOSED_LOOP_CONTROL},
            )

    # --- bus side ---------------------------------------------------------------------

    def _transmit(self, node_id: int, command: Cmd, signals: dict[str, float]) -> None:
        self._send_frame(command.value, lambda: self.codec.encode(node_id, command, signals))

    def _handle(self, frame: CanFrame) -> None:
        node = self.codec.node_of(frame)
        if node is not None and node not in self._axes:
            return  # another node's frame (a shared bus): not the link's to count or record
        self._count_received()
        if self.wire_tap is not None:
            self.wire_tap("rx", CanFrameRecord.of(frame))
        decoded = self.codec.decode(frame)
        if isinstance(decoded, str):
            self._reject(decoded)
            return
        axis = self._axes[decoded.node_id]
        if decoded.command not in FROM_ODRIVE:  # a command to our axes that we did not send
            if self.role == "pose":
                return  # (the controller that drives them)
            self._reject("impersonation")
            with self._lock:
                self._impersonated = (self._clock(), f"{decoded.command.value} to {axis.label()}")
            return
        if self._failure:
            self._set_failure("")
        if decoded.command is Cmd.HEARTBEAT:
            self._take_heartbeat(axis, decoded)
        else:
            self._take_estimate(axis, decoded)

    def _take_heartbeat(self, axis: _Axis, message: OdriveMessage) -> None:
        now = self._clock()
        error, state = int(message.signals["Axis_Error"]), int(message.signals["Axis_State"])
        with self._lock:
            changed = (error, state) != (axis.error, axis.state)
            axis.heartbeat_s, axis.error, axis.state = now, error, state
            summary = self._state_summary() if changed else ""
        if changed:
            errors = ", ".join(self.codec.error_names(error)) or "no error"
            log.info("%s: %s, %s", axis.label(), self.codec.state_name(state), errors)
            self._set_vehicle_state(summary)

    def _state_summary(self) -> str:
        """Both axes' states and errors in one line (the health's vehicle state); called
        with the lock held."""
        parts = []
        for axis in (self._left, self._right):
            errors = "+".join(self.codec.error_names(axis.error))
            parts.append(
                f"{axis.name} {self.codec.state_name(axis.state)}{' ' + errors if errors else ''}"
            )
        return ", ".join(parts)

    def _take_estimate(self, axis: _Axis, message: OdriveMessage) -> None:
        now = self._clock()
        position, velocity = message.signals["Pos_Estimate"], message.signals["Vel_Estimate"]
        with self._lock:
            if (
                self._watch_jumps
                and not self._discontinuity
                and (jump := self._jump(axis, now, position, velocity))
            ):
                self._discontinuity = jump
                log.error("%s", jump)
            axis.position_turns, axis.velocity_turns_per_s = position, velocity
            axis.estimate_s = now
            axis.fresh_estimate = True
            left, right = self._left, self._right
            if not (left.fresh_estimate and right.fresh_estimate):
                return
            left.fresh_estimate = right.fresh_estimate = False
            assert left.position_turns is not None and right.position_turns is not None
            left_rad = self._wheel(left, left.position_turns)
            right_rad = self._wheel(right, right.position_turns)
        odometry = self._odometry
        assert odometry is not None
        pose = odometry.update(now - self.params.odometry_latency_s, left_rad, right_rad)
        if pose is not None:
            self._deliver_pose(pose)

    def _jump(self, axis: _Axis, now: float, position: float, velocity: float) -> str:
        """Why this estimate is an odometry discontinuity (the position moved further than
        the axis's reported velocity explains since the last one), or ""; lock held."""
        last, last_s = axis.position_turns, axis.estimate_s
        if last is None or last_s is None:
            return ""
        speed = max(abs(velocity), abs(axis.velocity_turns_per_s))
        explained = speed * (max(now - last_s, 0.0) + JUMP_TIME_SLACK_S) + JUMP_SLACK_TURNS
        moved = abs(position - last)
        if moved <= explained:
            return ""
        return (
            f"{axis.label()}: encoder position jumped {position - last:+.3f} turns in "
            f"{now - last_s:.3f} s at {speed:.2f} turns/s (an axis reboot or index search?): "
            "the odometry is lost"
        )

    # --- units ------------------------------------------------------------------------

    def _wheel(self, axis: _Axis, turns: float) -> float:
        """An axis's motor turns (turns/s) at its wheel, in rad (rad/s)."""
        return wheel_rad(turns, axis.sign, self.params.gear_ratio)

    def _wheels_stopped(self) -> bool:
        with self._lock:
            return all(
                abs(axis.velocity_turns_per_s) < _STOPPED_TURNS_PER_S
                or axis.state != AXIS_STATE_CLOSED_LOOP_CONTROL
                for axis in self._axes.values()
            )
