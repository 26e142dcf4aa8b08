"""The simulated rover as an ArduPilot Rover MAVLink vehicle, calibrated on the real one.

By default it behaves like ArduPilot Rover 4.8 (skid-steer SITL) as recorded in
``../shared/data/ardupilot-rover-skid/``; ``ideal = true`` keeps an instant, always-ready
vehicle for tests that want one. What it does, as ArduPilot does it:

* **a vehicle loop** at SCHED_LOOP_RATE (50 Hz): each loop takes the latest setpoint, runs
  the speed and turn-rate controllers' fitted response
  (:mod:`sim_bridge.ardupilot_response`: dead time, ATC_ACCEL_MAX / ATC_STR_ACC_MAX slew
  limits, lag) and moves the plant; it reports the heading and yaw rate as ArduPilot's EKF
  does (:mod:`sim_bridge.ardupilot_estimate`); streams go out from the loop, so a 40 Hz stream comes
  20/20/20/40 ms apart; an interval under 1.25 loop periods is refused (COMMAND_ACK DENIED
  and "Requested rate for message ID 32 too fast. Increase SCHED_LOOP_RATE");
* **a boot** (:mod:`sim_bridge.ardupilot_boot`, scaled to ``boot_time_s``): silent, then
  INITIALISING, "ArduPilot Ready" (a mode asked for before falls back to INITIAL_MODE,
  "Flight mode change failed"), EKF origin (setpoints used from then on), position
  estimate (LOCAL_POSITION_NED from then on); arming refused until then with the recorded
  "Arm: ..." reasons;
* HEARTBEAT at 1 Hz (MAV_TYPE_GROUND_ROVER, ArduPilot, the Rover custom mode, armed flag);
  COMMAND_LONG with COMMAND_ACK: DO_SET_MODE (MANUAL, HOLD, GUIDED), COMPONENT_ARM_DISARM,
  SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE (AUTOPILOT_VERSION,
  HOME_POSITION, GPS_GLOBAL_ORIGIN, any streamed message); the legacy SET_MODE message;
* **what a ground station needs**: parameters (:mod:`sim_bridge.ardupilot_params`:
  PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET), default telemetry at the MAV1_*
  rates (GLOBAL_POSITION_INT with a home, LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS) and
  REQUEST_DATA_STREAM, STATUSTEXT split into 50-character chunks with ``id`` /
  ``chunk_seq`` as ArduPilot does; on ``tcpin:`` pymavlink serves one client at a time,
  like SITL's SERIAL0;
* SET_POSITION_TARGET_LOCAL_NED with Rover's type_mask rules (only in GUIDED, armed, with
  an EKF origin and the acceleration-ignore bits; "speed and turn rate", type_mask 1511):
  speed = sign(vx)·|(vx, vy)| clamped to WP_SPEED, turn rate to ATC_STR_RAT_MAX;
* the guided timeout: 3 s after the last setpoint "target not received last 3secs,
  stopping", then a stop at the deceleration limit.

Real time: a :class:`~sim_bridge.runner.RealTimeRunner` calls :meth:`advance` and
:meth:`publish_due`. Lock-step (``lockstep_dt_s``): each accepted setpoint advances the
vehicle by one step and publishes the pose, so a driver in another process runs the closed
loop as fast as the messages go; until the first setpoint the current pose is repeated
every 0.2 s.

With ``drives_plant = False`` it is only the rover's pose source (an autopilot's EKF, or any
ODOMETRY sender, while ODrive axes drive the wheels: :mod:`sim_bridge.split_node`): it
boots, heartbeats and streams as before, ignores setpoints and leaves the plant alone.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.kinematics import body_twist, twist_to_wheels
from rover_driver.errors import LinkError
from rover_driver.links.base import ReceiveLoop
from rover_driver.links.mavlink_adapter import ROVER_MODES, MavlinkConnection, mavlink
from rover_driver.links.signing import load_signing_key
from rover_driver.types import Pose2D, Twist

from sim_bridge.ardupilot_boot import BootTimeline
from sim_bridge.ardupilot_estimate import ReportedMotion
from sim_bridge.ardupilot_params import (
    ALL_STREAMS,
    STREAM_GROUPS,
    limits_of,
    vehicle_parameters,
)
from sim_bridge.ardupilot_response import GuidedResponse
from sim_bridge.config import INITIALISING_MODE, SUPPORTED_MODES, MavlinkVehicleParams
from sim_bridge.plant import SimulatedRover

log = logging.getLogger(__name__)

_SUPPORTED_MODES = {ROVER_MODES[m]: m for m in SUPPORTED_MODES}
_GUIDED = ROVER_MODES["GUIDED"]
#: what can be streamed, by message id
_STREAMABLE = {
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
}
#: messages that need a position estimate
_NEEDS_POSITION = {"LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT"}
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
_FAILED = int(mavlink.MAV_RESULT_FAILED)
#: ArduPilot's STATUSTEXT chunk size (MAVLink 2 ``text`` field)
STATUSTEXT_CHUNK = 50
#: ArduPilot's flat-earth scaling: metres per 1e-7 degree of latitude
_M_PER_E7_DEG = 0.011131884502145034
#: 4.8.0-dev as AUTOPILOT_VERSION's flight_sw_version (major, minor, patch, type 0 = dev)
_FLIGHT_SW_VERSION = (4 << 24) | (8 << 16) | (0 << 8) | 0
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)


def statustext_chunks(text: str) -> list[bytes]:
    """``text`` as ArduPilot sends it: 50-byte chunks (the last shorter, or one chunk)."""
    raw = text.encode()
    return [raw[i : i + STATUSTEXT_CHUNK] for i in range(0, max(len(raw), 1), STATUSTEXT_CHUNK)]


class MavlinkSimVehicle:
    def __init__(
        self,
        rover: SimulatedRover,
        connect: str,
        params: MavlinkVehicleParams | None = None,
        *,
        lockstep_dt_s: float | None = None,
        drives_plant: bool = True,
        plant_lock: threading.RLock | None = None,
    ) -> None:
        self.rover = rover
        self.connect = connect
        p = self.params = params or MavlinkVehicleParams()
        self.lockstep_dt_s = lockstep_dt_s
        #: False: only the rover's pose source (an autopilot's EKF while the wheels are
        #: driven elsewhere, :mod:`sim_bridge.split_node`): setpoints are ignored, the plant
        #: is left to the node that drives it
        self.drives_plant = drives_plant
        self.parameters = vehicle_parameters(p, ROVER_MODES)
        # (a lock-step vehicle's clock moves only with setpoints: it boots at once)
        instant = p.ideal or lockstep_dt_s is not None
        self.boot = BootTimeline(0.0 if instant else p.boot_time_s)
        self.response = GuidedResponse(p.response)
        response = p.response  # what the EKF makes of the motion (an ideal vehicle: exact)
        self.estimate = (
            ReportedMotion(0.0, 0.0)
            if p.ideal
            else ReportedMotion(response.heading_offset_rad, response.turn_rate_lag_s)
        )
        self.mode = ROVER_MODES[p.initial_mode]
        if not self.boot.initialised(rover.state.t):
            self.mode = INITIALISING_MODE
        self.armed = False
        self.setpoints_received = 0
        self.setpoints_refused = 0
        self.rejected = 0
        self.last_command = Twist(0.0, 0.0)  # the last setpoint used (after the clamps)
        self.reported = Twist(0.0, 0.0)  # what the controllers made of it (the motion)
        self.guided_timed_out = False
        self._mode_asked_while_booting = False
        self._intervals_s: dict[str, float] = {}  # SET_MESSAGE_INTERVAL, by message name
        self._next_due: dict[str, float] = {}
        self._last_setpoint_t: float | None = None
        self._last_heartbeat_wall = -math.inf
        self._lockstep_repeat_wall = -math.inf
        self._heartbeat_interval_s = 1.0  # ArduPilot's default; SET_MESSAGE_INTERVAL changes it
        self._loop_carry_s = 0.0
        self._boot_said_until = -math.inf
        self._statustext_id = 0
        self._operator_done: set[str] = set()
        self._last_statustext: dict[str, float] = {}
        self._lock = plant_lock or threading.RLock()  # (shared with the node driving the plant)
        self._setpoint_arrived = threading.Condition(self._lock)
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

    @property
    def loop_period_s(self) -> float:
        return 1.0 / self.parameters["SCHED_LOOP_RATE"]

    def advance(self, dt: float) -> None:
        """Let ``dt`` of simulated time pass: whole vehicle loops (calibrated), or one
        plant step of ``dt`` (ideal)."""
        if self.params.ideal:
            if self.drives_plant:
                with self._lock:
                    self.rover.advance(dt)
                    self._guided_timeout()
            self._operator()
            return
        self._loop_carry_s += dt
        while self._loop_carry_s >= self.loop_period_s - 1e-9:
            period = self.loop_period_s
            self._loop_carry_s -= period
            self.loop_once(period)

    def loop_once(self, dt: float) -> None:
        """One vehicle loop: boot events, the guided timeout, the controllers, the plant,
        then the streams that are due."""
        with self._lock:
            self._boot_events()
        if self.drives_plant:
            self._drive(dt)
        self._operator()
        if self.lockstep_dt_s is None:  # (lock-step: every setpoint publishes the pose)
            self._publish_streams_due()

    def _drive(self, dt: float) -> None:
        """The guided timeout, the controllers and the plant, for one loop of ``dt``."""
        with self._lock:
            self._guided_timeout()
            target = self.last_command if self._moving_allowed() else Twist(0.0, 0.0)
            if not self.armed:
                self.response.reset()
                self.reported = Twist(0.0, 0.0)
            else:
                self.reported = self.response.step(target, limits_of(self.parameters), dt)
            geometry = self.rover.params
            self.rover.command(
                twist_to_wheels(self.reported, geometry.wheel_radius_m, geometry.track_width_m)
            )
            state = self.rover.advance(dt)
            self.estimate.record(state.t, self._wheel_twist()[1])

    def _moving_allowed(self) -> bool:
        return self.mode == _GUIDED and self.armed and not self.guided_timed_out

    def _boot_events(self) -> None:
        if self.boot.boot_time_s == 0.0:
            return  # ready from the start: nothing to say
        t = self.rover.state.t
        for severity, text in self.boot.texts_between(self._boot_said_until, t):
            self.statustext(text, severity)
            if text == "ArduPilot Ready":
                if self._mode_asked_while_booting:
                    self.statustext("Flight mode change failed", mavlink.MAV_SEVERITY_WARNING)
                self.mode = ROVER_MODES[self.params.initial_mode]
        self._boot_said_until = t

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
            if self.mode != _GUIDED or not self.armed:
                self._stop_now()
        log.info("sim MAVLink: operator: mode %s, %s", mode, "armed" if self.armed else "disarmed")

    def _stop_now(self) -> None:
        """No more motion wanted: ideal: the wheels stop at once; calibrated: the target
        is zero and the controllers brake within their limits."""
        self.last_command = Twist(0.0, 0.0)
        if self.params.ideal and self.drives_plant:
            self.rover.stop()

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
        """Heartbeat (wall clock) and, ideal or before any loop ran, the streams due."""
        now_wall = time.monotonic()
        if now_wall - self._last_heartbeat_wall >= self._heartbeat_interval_s:
            self._last_heartbeat_wall = now_wall
            self._send_heartbeat()
        if self.lockstep_dt_s is not None:
            if (
                self._last_setpoint_t is None
                and self._intervals_s
                and now_wall - self._lockstep_repeat_wall >= _LOCKSTEP_REPEAT_S
            ):
                self._lockstep_repeat_wall = now_wall
                self.publish_pose()
            return
        if self.params.ideal:
            self._publish_streams_due()

    def publish_pose(self) -> None:
        """Send every stream that is switched on, now (lock-step and tests)."""
        self._publish(list(self._stream_intervals()))

    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool:
        with self._setpoint_arrived:
            return self._setpoint_arrived.wait_for(
                lambda: self.setpoints_received >= count, timeout_s
            )

    # --- streams ------------------------------------------------------------------------

    def _stream_intervals(self) -> dict[str, float]:
        """Every message streamed now and its interval (s): SET_MESSAGE_INTERVAL wins over
        the MAV1_* group rates (none of those on an ideal vehicle)."""
        intervals: dict[str, float] = {}
        if not self.params.ideal:
            for rate_param, names in STREAM_GROUPS.values():
                rate_hz = self.parameters[rate_param]
                for name in names:
                    if rate_hz > 0.0:
                        intervals[name] = 1.0 / rate_hz
        for name, interval in self._intervals_s.items():
            if interval > 0.0:
                intervals[name] = interval
            else:
                intervals.pop(name, None)
        return intervals

    def _publish_streams_due(self) -> None:
        t = self.rover.state.t
        due = []
        for name, interval in self._stream_intervals().items():
            next_t = self._next_due.setdefault(name, t)
            if t + 1e-9 >= next_t:
                self._next_due[name] = max(next_t + interval, t)
                due.append(name)
        if due:
            # ATTITUDE first, as ArduPilot sends it: in the real SITL traffic
            # (../shared/data/ardupilot-sitl-closed-loop) every LOCAL_POSITION_NED arrives
            # after the ATTITUDE of its own time, so a GCS pairs them without carrying a yaw
            # across a stream period (with the position first the driver paired each
            # position with the attitude 20–40 ms before it)
            due.sort(key=lambda name: name != "ATTITUDE")
            self._publish(due)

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
        t = self.rover.state.t
        if 0.0 <= stop <= t or not self.boot.heartbeating(t):
            return
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if not self.boot.initialised(t):
            status = mavlink.MAV_STATE_CALIBRATING
        else:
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
        """Send a STATUSTEXT (at most once a second for the same text), in 50-character
        chunks sharing a non-zero ``id`` when it is longer, as ArduPilot does."""
        now = time.monotonic()
        if now - self._last_statustext.get(text, -math.inf) < 1.0:
            return
        self._last_statustext[text] = now
        log.info("sim vehicle says: %s", text)
        chunks = statustext_chunks(text)
        if len(chunks) == 1:
            self._send("statustext", severity, chunks[0], 0, 0)
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        for seq, chunk in enumerate(chunks):
            self._send("statustext", severity, chunk, self._statustext_id, seq)

    def _publish(self, names: list[str]) -> None:
        start = self.params.pose_dropout_start_s
        t = self.rover.state.t
        if 0.0 <= start <= t < start + self.params.pose_dropout_s:
            return
        with self._lock:
            pose, v, omega = self.reported_motion()
            t_ms = self._time_boot_ms()
            t_us = round(t * 1e6)
            has_position = self.boot.has_position(t)
        vn, ve = v * math.cos(pose.theta), v * math.sin(pose.theta)
        half = 0.5 * pose.theta
        unknown_covariance = [math.nan] + [0.0] * 20
        for name in names:
            if name in _NEEDS_POSITION and not has_position:
                continue
            if name == "LOCAL_POSITION_NED":
                self._send("local_position_ned", t_ms, pose.x, pose.y, 0.0, vn, ve, 0.0)
            elif name == "ATTITUDE":
                self._send("attitude", t_ms, 0.0, 0.0, pose.theta, 0.0, 0.0, omega)
            elif name == "GLOBAL_POSITION_INT":
                lat, lon = self._lat_lon_e7(pose.x, pose.y)
                alt_mm = round(self.params.home_alt_m * 1000.0)
                heading_cdeg = round(math.degrees(pose.theta) * 100.0) % 36000
                vn_cm, ve_cm = round(vn * 100.0), round(ve * 100.0)
                self._send(
                    "global_position_int", t_ms, lat, lon, alt_mm, 0, vn_cm, ve_cm, 0, heading_cdeg
                )
            elif name == "SYS_STATUS":
                self._send("sys_status", 0, 0, 0, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0)
            elif name == "ODOMETRY":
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

    def reported_motion(self) -> tuple[Pose2D, float, float]:
        """The pose, forward speed and yaw rate as the streams report them now: the
        heading off and the yaw rate late as the EKF's (:mod:`sim_bridge.ardupilot_estimate`)."""
        with self._lock:
            pose = self.rover.measure()  # (noisy if configured)
            v, omega = self._wheel_twist()
        estimate = self.estimate
        reported = Pose2D(pose.t, pose.x, pose.y, wrap_to_pi(estimate.heading(pose.theta)))
        return reported, v, estimate.turn_rate(pose.t, omega)

    def _wheel_twist(self) -> tuple[float, float]:
        """(v, ω) the wheels make now (after the plant's own limits)."""
        wheels, geometry = self.rover.wheels, self.rover.params
        return body_twist(
            wheels.left, wheels.right, geometry.wheel_radius_m, geometry.track_width_m
        )

    def _lat_lon_e7(self, north_m: float, east_m: float) -> tuple[int, int]:
        """LOCAL_NED metres from home as 1e-7 degrees, with ArduPilot's flat-earth scaling."""
        p = self.params
        lat = p.home_lat_deg * 1e7 + north_m / _M_PER_E7_DEG
        lon = p.home_lon_deg * 1e7 + east_m / (
            _M_PER_E7_DEG * math.cos(math.radians(p.home_lat_deg))
        )
        return round(lat), round(lon)

    def _send_home(self, message: str) -> None:
        p = self.params
        lat, lon = self._lat_lon_e7(0.0, 0.0)
        alt_mm = round(p.home_alt_m * 1000.0)
        if message == "GPS_GLOBAL_ORIGIN":
            self._send("gps_global_origin", lat, lon, alt_mm)
        else:
            self._send("home_position", lat, lon, alt_mm, 0.0, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0)

    def _send_autopilot_version(self) -> None:
        self._send(
            "autopilot_version",
            _CAPABILITIES,
            _FLIGHT_SW_VERSION,
            0,
            0,
            0,
            list(b"531699d6"),
            [0] * 8,
            [0] * 8,
            0,
            0,
            0,
        )

    def _send_param(self, name: str) -> None:
        names = list(self.parameters)
        self._send(
            "param_value",
            name.encode(),
            float(self.parameters[name]),
            mavlink.MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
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
            return
        handler = self._HANDLERS.get(kind)
        if handler is not None and self._addressed_to_us(msg):
            getattr(self, handler)(msg)

    def _addressed_to_us(self, msg: Any) -> bool:
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        return target_system in (0, self.params.system_id) and target_component in (
            0,
            self.params.component_id,
        )

    def _ack(self, command: int, result: int) -> None:
        self._send("command_ack", command, result)

    def _on_command(self, msg: Any) -> None:
        command = int(msg.command)
        accepted = int(mavlink.MAV_RESULT_ACCEPTED)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = bool(int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            self._ack(command, self._set_mode(int(msg.param2)) if custom else _FAILED)
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(command, self._arm(msg.param1 >= 0.5))
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(command, self._set_interval(int(msg.param1), float(msg.param2)))
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            message_id = int(msg.param1)
            name = _STREAMABLE.get(message_id, "")
            interval = self._stream_intervals().get(name)
            interval_us = -1 if interval is None else round(interval * 1e6)
            self._send("message_interval", message_id, interval_us)
            self._ack(command, accepted)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._ack(command, self._request_message(int(msg.param1)))
        else:
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED)

    def _on_set_mode(self, msg: Any) -> None:
        """The legacy SET_MODE message; ArduPilot acknowledges it with COMMAND_ACK."""
        custom = bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        result = self._set_mode(int(msg.custom_mode)) if custom else _FAILED
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _set_mode(self, mode: int) -> int:
        if mode not in _SUPPORTED_MODES:
            self.statustext(f"Mode change to {mode} refused: not supported")
            return int(mavlink.MAV_RESULT_DENIED)
        with self._lock:
            if not self.boot.initialised(self.rover.state.t):
                self._mode_asked_while_booting = True
            self.mode = mode
            if mode != _GUIDED:
                self._stop_now()
            self._last_setpoint_t = None
        self._send_heartbeat()
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _arm(self, arm: bool) -> int:
        if arm:
            refusals = list(self.boot.arming_refusals(self.rover.state.t))
            if not refusals and self.params.arming_refused_reason:
                refusals = [f"PreArm: {self.params.arming_refused_reason}"]
            if refusals:
                for text in refusals:
                    self.statustext(text, mavlink.MAV_SEVERITY_CRITICAL)
                return int(mavlink.MAV_RESULT_FAILED)
        with self._lock:
            self.armed = arm
            if not arm:
                self._stop_now()
        self._send_heartbeat()
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _request_message(self, message_id: int) -> int:
        name = _STREAMABLE.get(message_id)
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version()
        elif message_id in (
            mavlink.MAVLINK_MSG_ID_HOME_POSITION,
            mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        ):
            if not self.boot.has_origin(self.rover.state.t):
                return int(mavlink.MAV_RESULT_FAILED)
            self._send_home(mavlink.mavlink_map[message_id].msgname)
        elif name is not None:
            self._publish([name])
        else:
            return int(mavlink.MAV_RESULT_DENIED)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _set_interval(self, message_id: int, interval_us: float) -> int:
        if message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._heartbeat_interval_s = 1.0 if interval_us <= 0 else max(interval_us * 1e-6, 0.02)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        name = _STREAMABLE.get(message_id)
        if name is None:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if interval_us < 0:
            self._intervals_s[name] = -1.0
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if interval_us == 0:  # back to the default rate
            self._intervals_s.pop(name, None)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        interval_s = interval_us * 1e-6
        if not self.params.ideal and interval_s < 1.25 * self.loop_period_s - 1e-9:
            self.statustext(
                f"Requested rate for message ID {message_id} too fast. Increase SCHED_LOOP_RATE",
                mavlink.MAV_SEVERITY_INFO,
            )
            return int(mavlink.MAV_RESULT_DENIED)
        with self._lock:
            self._intervals_s[name] = interval_s
            self._next_due[name] = self.rover.state.t
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _on_request_data_stream(self, msg: Any) -> None:
        """The legacy stream request: a group's rate (MAV1_*), or every group's. As on real
        ArduPilot, it also sets the group's messages back to that rate, whatever interval
        SET_MESSAGE_INTERVAL gave them (measured: MAVProxy's re-request at 4 Hz every 15 s
        took a driver's 40 Hz pose stream to 4 Hz)."""
        rate_hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for stream_id, (rate_param, names) in STREAM_GROUPS.items():
            if msg.req_stream_id in (ALL_STREAMS, stream_id):
                self.parameters[rate_param] = rate_hz
                for name in names:
                    self._intervals_s.pop(name, None)

    def _on_param_request_list(self, msg: Any) -> None:
        del msg
        for name in list(self.parameters):
            self._send_param(name)

    def _on_param_request_read(self, msg: Any) -> None:
        name = str(msg.param_id).rstrip("\x00")
        names = list(self.parameters)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(names[msg.param_index])
        elif name in self.parameters:
            self._send_param(name)

    def _on_param_set(self, msg: Any) -> None:
        name = str(msg.param_id).rstrip("\x00")
        value = float(msg.param_value)
        if name not in self.parameters or not math.isfinite(value):
            return  # ArduPilot ignores unknown names (the GCS times out)
        if name == "SCHED_LOOP_RATE" and not 10.0 <= value <= 400.0:
            return
        with self._lock:
            self.parameters[name] = value
        self._send_param(name)

    def _on_setpoint(self, msg: Any) -> None:
        refusal = self._refusal(msg)
        if refusal is not None:
            self.setpoints_refused += 1
            if refusal:
                self.statustext(refusal)
            return
        limits = limits_of(self.parameters)
        speed = math.copysign(math.hypot(msg.vx, msg.vy), msg.vx)
        speed = min(max(speed, -limits.max_speed_mps), limits.max_speed_mps)
        turn_rate = min(
            max(float(msg.yaw_rate), -limits.max_turn_rate_radps), limits.max_turn_rate_radps
        )
        self.apply_setpoint(Twist(speed, turn_rate))
        if self.lockstep_dt_s is None:
            return
        if self.params.ideal:  # one plant step per setpoint
            self.advance(self.lockstep_dt_s)
        else:  # one vehicle loop per setpoint
            self.loop_once(self.lockstep_dt_s)
        self.publish_pose()

    def apply_setpoint(self, command: Twist) -> None:
        """A setpoint that passed the checks (and clamps): the target from now on."""
        with self._lock:
            if self.params.ideal:
                geometry = self.rover.params
                self.rover.command(
                    twist_to_wheels(command, geometry.wheel_radius_m, geometry.track_width_m)
                )
            self.last_command = command
            self._last_setpoint_t = self.rover.state.t
            self.guided_timed_out = False
            self.setpoints_received += 1
            self._setpoint_arrived.notify_all()

    def _refusal(self, msg: Any) -> str | None:
        """None when a SET_POSITION_TARGET_LOCAL_NED is used; otherwise why not ("": a
        silent refusal, as ArduPilot ignores setpoints outside GUIDED; a pose source ignores
        them all)."""
        if self.mode != _GUIDED or not self.armed or not self.drives_plant:
            return ""
        if not self.boot.has_origin(self.rover.state.t):
            return ""
        if msg.coordinate_frame not in _BODY_FRAMES:
            return f"setpoint ignored: frame {msg.coordinate_frame} not supported"
        mask = int(msg.type_mask)
        if not mask & ACC_IGNORE:
            return "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask"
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
        return None

    def _guided_timeout(self) -> None:
        last = self._last_setpoint_t
        if last is None or self.guided_timed_out or self.mode != _GUIDED:
            return
        if self.rover.state.t - last > self.params.guided_timeout_s:
            self.guided_timed_out = True
            self._stop_now()
            timeout_s = self.params.guided_timeout_s
            self.statustext(f"target not received last {timeout_s:g}secs, stopping")

    #: message type → the method that handles it (looked up on the instance)
    _HANDLERS: ClassVar[dict[str, str]] = {
        "COMMAND_LONG": "_on_command",
        "SET_MODE": "_on_set_mode",
        "SET_POSITION_TARGET_LOCAL_NED": "_on_setpoint",
        "REQUEST_DATA_STREAM": "_on_request_data_stream",
        "PARAM_REQUEST_LIST": "_on_param_request_list",
        "PARAM_REQUEST_READ": "_on_param_request_read",
        "PARAM_SET": "_on_param_set",
    }
