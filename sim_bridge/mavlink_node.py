"""The simulated rover as an ArduPilot-Rover-like MAVLink vehicle.

What it does, as ArduPilot Rover does it:

* HEARTBEAT at 1 Hz: MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_ARDUPILOTMEGA, the Rover custom
  mode (MANUAL 0, HOLD 4 and GUIDED 15 are supported; others are refused), the armed flag;
* COMMAND_LONG with COMMAND_ACK: MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM (refused
  with a "PreArm:" STATUSTEXT when ``arming_refused_reason`` is set),
  MAV_CMD_SET_MESSAGE_INTERVAL (refused above ``max_stream_rate_hz``) and
  MAV_CMD_GET_MESSAGE_INTERVAL (answered with MESSAGE_INTERVAL);
* LOCAL_POSITION_NED, ATTITUDE and ODOMETRY streamed at the requested intervals, with one
  ``time_boot_ms`` clock (simulation time since boot);
* SET_POSITION_TARGET_LOCAL_NED decoded with Rover's type_mask rules (position bits 0–1,
  velocity 3–4, acceleration 6–7, yaw 10, yaw rate 11): only in GUIDED and armed, only with
  the acceleration-ignore bits set, and here only the "speed and turn rate" combination
  (type_mask 1511); speed = sign(vx)·|(vx, vy)| clamped to ``max_speed_mps``, turn rate
  clamped to ``max_turn_rate_radps``. Anything refused gets a STATUSTEXT saying why
  (at most one a second per reason);
* a guided timeout: without a new setpoint for ``guided_timeout_s`` (3 s) it stops.

Real time: a :class:`~sim_bridge.runner.RealTimeRunner` calls :meth:`advance` and
:meth:`publish_due`. Lock-step (``lockstep_dt_s``): each accepted setpoint advances the
plant by one step and publishes the pose, so a driver in another process runs the closed
loop as fast as the messages go; until the first setpoint the current pose is repeated
every 0.2 s.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from rover_driver.control.kinematics import body_twist, twist_to_wheels
from rover_driver.errors import LinkError
from rover_driver.links.base import ReceiveLoop
from rover_driver.links.mavlink_adapter import ROVER_MODES, MavlinkConnection, mavlink
from rover_driver.links.signing import load_signing_key
from rover_driver.types import Twist

from sim_bridge.config import SUPPORTED_MODES, MavlinkVehicleParams
from sim_bridge.plant import SimulatedRover

log = logging.getLogger(__name__)

_SUPPORTED_MODES = {ROVER_MODES[m]: m for m in SUPPORTED_MODES}
_STREAMABLE = {
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
}
_BODY_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)
POS_IGNORE = (1 << 0) | (1 << 1)
VEL_IGNORE = (1 << 3) | (1 << 4)
ACC_IGNORE = (1 << 6) | (1 << 7)
YAW_IGNORE = 1 << 10
YAW_RATE_IGNORE = 1 << 11
_LOCKSTEP_REPEAT_S = 0.2


class MavlinkSimVehicle:
    def __init__(
        self,
        rover: SimulatedRover,
        connect: str,
        params: MavlinkVehicleParams | None = None,
        *,
        lockstep_dt_s: float | None = None,
    ) -> None:
        self.rover = rover
        self.connect = connect
        self.params = params or MavlinkVehicleParams()
        self.lockstep_dt_s = lockstep_dt_s
        self.mode = ROVER_MODES[self.params.initial_mode]
        self.armed = False
        self.setpoints_received = 0
        self.setpoints_refused = 0
        self.rejected = 0
        self.last_command = Twist(0.0, 0.0)
        self.guided_timed_out = False
        self._intervals_s: dict[int, float] = {}
        self._next_due: dict[int, float] = {}
        self._last_setpoint_t: float | None = None
        self._last_heartbeat_wall = -math.inf
        self._heartbeat_interval_s = 1.0  # ArduPilot's default; SET_MESSAGE_INTERVAL changes it
        self._operator_done: set[str] = set()
        self._last_statustext: dict[str, float] = {}
        self._lock = threading.Condition()
        self._receiver: ReceiveLoop[Any] = ReceiveLoop(
            self._receive, self._on_message, self._on_error, name="sim mavlink rx"
        )
        self._conn: MavlinkConnection | None = None

    # --- lifecycle --------------------------------------------------------------------

    def open(self) -> None:
        p = self.params
        self._conn = MavlinkConnection(self.connect, 115200, p.system_id, p.component_id)
        if p.signing_key_file:
            self._conn.setup_signing(
                load_signing_key(p.signing_key_file), require=p.require_signing, link_id=0
            )
        self._receiver.start()

    def close(self) -> None:
        self._receiver.stop()
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> MavlinkSimVehicle:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- time steps ---------------------------------------------------------------------

    def advance(self, dt: float) -> None:
        with self._lock:
            self.rover.advance(dt)
            self._guided_timeout()
        self._operator()

    def operator_switch(self, mode: str | None = None, *, armed: bool | None = None) -> None:
        """What an operator's RC switch or ground station does: change the mode (the
        rover stops unless it is GUIDED) and/or disarm. The driver learns of it from the next
        scheduled HEARTBEAT (1 Hz, or the rate it asked for)."""
        with self._lock:
            if mode is not None:
                self.mode = ROVER_MODES[mode]
                self._last_setpoint_t = None
            if armed is not None:
                self.armed = armed
            if self.mode != ROVER_MODES["GUIDED"] or not self.armed:
                self.rover.stop()
                self.last_command = Twist(0.0, 0.0)
        log.info("sim MAVLink: operator: mode %s, %s", mode, "armed" if self.armed else "disarmed")

    def _operator(self) -> None:
        """The scripted operator of ``[simulator.mavlink]`` (``operator_*`` keys)."""
        p, t = self.params, self.rover.state.t
        steps: tuple[tuple[str, float, Callable[[], None]], ...] = (
            ("mode", p.operator_mode_at_s, lambda: self.operator_switch(p.operator_mode)),
            ("guided", p.operator_guided_at_s, lambda: self.operator_switch("GUIDED")),
            ("disarm", p.operator_disarm_at_s, lambda: self.operator_switch(armed=False)),
        )
        for name, at_s, act in steps:
            if 0.0 <= at_s <= t and name not in self._operator_done:
                self._operator_done.add(name)
                act()

    def publish_due(self) -> None:
        """Heartbeat (1 Hz wall clock) and the streams that are due at simulation time."""
        now_wall = time.monotonic()
        if now_wall - self._last_heartbeat_wall >= self._heartbeat_interval_s:
            self._last_heartbeat_wall = now_wall
            self._send_heartbeat()
        if self.lockstep_dt_s is not None:
            if (
                self._last_setpoint_t is None
                and self._intervals_s
                and (now_wall - self._next_due.get(-1, -math.inf) >= _LOCKSTEP_REPEAT_S)
            ):
                self._next_due[-1] = now_wall
                self.publish_pose()
            return
        t = self.rover.state.t
        due = [m for m, next_t in self._next_due.items() if m >= 0 and t + 1e-9 >= next_t]
        for message_id in due:
            self._next_due[message_id] = max(
                self._next_due[message_id] + self._intervals_s[message_id], t
            )
        if due:
            self._publish(due)

    def publish_pose(self) -> None:
        """Send every stream that is switched on, now (lock-step and tests)."""
        self._publish(list(self._intervals_s))

    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool:
        with self._lock:
            return self._lock.wait_for(lambda: self.setpoints_received >= count, timeout_s)

    # --- outgoing -----------------------------------------------------------------------

    def _send(self, message: str, *fields: Any) -> None:
        """``conn.mav.<message>_send(*fields)``, if the connection is open."""
        conn = self._conn
        if conn is None:
            return
        try:
            getattr(conn.mav, f"{message}_send")(*fields)
        except OSError as exc:
            log.warning("sim MAVLink: send failed: %s", exc)

    def _time_boot_ms(self) -> int:
        return round(self.rover.state.t * 1000.0) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        stop = self.params.heartbeat_stop_s
        if 0.0 <= stop <= self.rover.state.t:
            return
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._send(
            "heartbeat",
            mavlink.MAV_TYPE_GROUND_ROVER,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode,
            self.mode,
            status,
        )

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Send a STATUSTEXT, at most once a second for the same text."""
        now = time.monotonic()
        if now - self._last_statustext.get(text, -math.inf) < 1.0:
            return
        self._last_statustext[text] = now
        log.info("sim vehicle says: %s", text)
        self._send("statustext", severity, text.encode()[:50])

    def _publish(self, message_ids: list[int]) -> None:
        start = self.params.pose_dropout_start_s
        if 0.0 <= start <= self.rover.state.t < start + self.params.pose_dropout_s:
            return
        with self._lock:
            pose = self.rover.measure()
            wheels = self.rover.wheels
            t_ms = self._time_boot_ms()
            t_us = round(self.rover.state.t * 1e6)
        geometry = self.rover.params
        v, omega = body_twist(
            wheels.left, wheels.right, geometry.wheel_radius_m, geometry.track_width_m
        )
        vn, ve = v * math.cos(pose.theta), v * math.sin(pose.theta)
        half = 0.5 * pose.theta
        unknown_covariance = [math.nan] + [0.0] * 20
        for message_id in message_ids:
            if message_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self._send("local_position_ned", t_ms, pose.x, pose.y, 0.0, vn, ve, 0.0)
            elif message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                self._send("attitude", t_ms, 0.0, 0.0, pose.theta, 0.0, 0.0, omega)
            elif message_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:
                self._send(
                    "odometry",
                    t_us,
                    mavlink.MAV_FRAME_LOCAL_NED,
                    mavlink.MAV_FRAME_BODY_FRD,
                    pose.x,
                    pose.y,
                    0.0,
                    [math.cos(half), 0.0, 0.0, math.sin(half)],
                    v,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    omega,
                    unknown_covariance,
                    unknown_covariance,
                    0,
                    mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
                    100,
                )

    # --- incoming -----------------------------------------------------------------------

    def _on_error(self, exc: LinkError) -> None:
        log.warning("sim MAVLink: %s", exc)

    def _receive(self, timeout_s: float) -> Any:
        conn = self._conn
        msg = None if conn is None else conn.receive(timeout_s)
        if self.lockstep_dt_s is not None:
            self.publish_due()  # heartbeats and the start-up pose repeat
        return msg

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.rejected += 1  # garbage, or unsigned / wrongly signed when signing is on
        elif kind == "COMMAND_LONG":
            self._on_command(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg)

    def _addressed_to_us(self, msg: Any) -> bool:
        return msg.target_system in (0, self.params.system_id) and msg.target_component in (
            0,
            self.params.component_id,
        )

    def _ack(self, command: int, result: int) -> None:
        self._send("command_ack", command, result)

    def _on_command(self, msg: Any) -> None:
        if not self._addressed_to_us(msg):
            return
        command = int(msg.command)
        accepted, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            mode = int(msg.param2)
            if (
                not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                or mode not in _SUPPORTED_MODES
            ):
                self.statustext(f"Mode change to {mode} refused: not supported")
                self._ack(command, denied)
                return
            with self._lock:
                self.mode = mode
                if mode != ROVER_MODES["GUIDED"]:
                    self.rover.stop()
                self._last_setpoint_t = None
            self._ack(command, accepted)
            self._send_heartbeat()
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = msg.param1 >= 0.5
            if arm and self.params.arming_refused_reason:
                self.statustext(
                    f"PreArm: {self.params.arming_refused_reason}", mavlink.MAV_SEVERITY_CRITICAL
                )
                self._ack(command, mavlink.MAV_RESULT_FAILED)
                return
            with self._lock:
                self.armed = arm
                if not arm:
                    self.rover.stop()
            self._ack(command, accepted)
            self._send_heartbeat()
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(command, self._set_interval(int(msg.param1), float(msg.param2)))
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            message_id = int(msg.param1)
            interval = self._intervals_s.get(message_id)
            interval_us = -1 if interval is None else round(interval * 1e6)
            self._send("message_interval", message_id, interval_us)
            self._ack(command, accepted)
        else:
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED)

    def _set_interval(self, message_id: int, interval_us: float) -> int:
        if message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._heartbeat_interval_s = 1.0 if interval_us <= 0 else max(interval_us * 1e-6, 0.02)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if message_id not in _STREAMABLE:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if interval_us < 0:
            self._intervals_s.pop(message_id, None)
            self._next_due.pop(message_id, None)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        interval_s = 0.25 if interval_us == 0 else interval_us * 1e-6  # 0: the default, 4 Hz
        limit_hz = self.params.max_stream_rate_hz
        if 1.0 / interval_s > limit_hz + 1e-9:
            self.statustext(f"{_STREAMABLE[message_id]} faster than {limit_hz:g} Hz refused")
            return int(mavlink.MAV_RESULT_DENIED)
        self._intervals_s[message_id] = interval_s
        self._next_due[message_id] = self.rover.state.t
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _on_setpoint(self, msg: Any) -> None:
        if not self._addressed_to_us(msg):
            return
        refusal = self._refusal(msg)
        if refusal:
            self.setpoints_refused += 1
            self.statustext(refusal)
            return
        p = self.params
        speed = math.copysign(math.hypot(msg.vx, msg.vy), msg.vx)
        speed = min(max(speed, -p.max_speed_mps), p.max_speed_mps)
        turn_rate = min(max(float(msg.yaw_rate), -p.max_turn_rate_radps), p.max_turn_rate_radps)
        command = Twist(speed, turn_rate)
        geometry = self.rover.params
        wheels = twist_to_wheels(command, geometry.wheel_radius_m, geometry.track_width_m)
        with self._lock:
            self.rover.command(wheels)
            self.last_command = command
            self._last_setpoint_t = self.rover.state.t
            self.guided_timed_out = False
            self.setpoints_received += 1
            self._lock.notify_all()
        if self.lockstep_dt_s is not None:
            self.advance(self.lockstep_dt_s)
            self.publish_pose()

    def _refusal(self, msg: Any) -> str:
        """Why a SET_POSITION_TARGET_LOCAL_NED is not used ("" when it is)."""
        if self.mode != ROVER_MODES["GUIDED"]:
            return "setpoint ignored: not in GUIDED"
        if not self.armed:
            return "setpoint ignored: not armed"
        if msg.coordinate_frame not in _BODY_FRAMES:
            return f"setpoint ignored: frame {msg.coordinate_frame} not supported"
        mask = int(msg.type_mask)
        if not mask & ACC_IGNORE:
            return "setpoint ignored: acceleration targets not supported"
        wanted = (
            mask & POS_IGNORE
            and not mask & VEL_IGNORE
            and mask & YAW_IGNORE
            and not mask & YAW_RATE_IGNORE
        )
        if not wanted:
            return f"setpoint ignored: type_mask {mask} not supported (use 1511)"
        if not all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.yaw_rate)):
            return "setpoint ignored: not a finite number"
        return ""

    def _guided_timeout(self) -> None:
        last = self._last_setpoint_t
        if last is None or self.guided_timed_out or self.mode != ROVER_MODES["GUIDED"]:
            return
        if self.rover.state.t - last > self.params.guided_timeout_s:
            self.guided_timed_out = True
            self.rover.stop()
            self.last_command = Twist(0.0, 0.0)
            self.statustext("Guided: no setpoint, stopping")
