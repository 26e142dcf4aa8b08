"""The driver's MAVLink link: a companion computer driving ArduPilot Rover in GUIDED mode.

Any pymavlink connection string works (``udpin:127.0.0.1:14550``, ``udpout:...``,
``tcp:127.0.0.1:5760``, ``/dev/ttyACM0`` with ``baud``); MAVLink 2 is used. On
:meth:`open` the link

1. waits for a HEARTBEAT from the configured ``target_system`` / ``target_component``
   and from then on ignores (and counts) every other sender;
2. sends its own HEARTBEAT at 1 Hz as ``MAV_TYPE_ONBOARD_CONTROLLER`` with its own ids;
3. asks for the pose messages with MAV_CMD_SET_MESSAGE_INTERVAL at ``pose_rate_hz``, but
   no faster than the vehicle's loop allows (ArduPilot refuses an interval under 1.25
   periods of SCHED_LOOP_RATE, read with PARAM_REQUEST_READ when it answers); a refusal
   steps down to the next lower common rate (40, 25, 20, 10, ... Hz), not to half, and
   the granted rates are kept (:meth:`stream_rates`);
4. returns: the vehicle is there. Getting it ready is :meth:`readiness`'s business: on the
   link's first open, with ``set_guided`` / ``arm``, a preparation thread asks for GUIDED
   (again whenever the heartbeat shows another mode: ArduPilot drops back to its
   INITIAL_MODE when its boot ends) and for arming every ``arm_retry_s`` until the
   heartbeat shows GUIDED and armed; meanwhile :meth:`readiness` is the vehicle's own
   reason (the STATUSTEXT after a refused arming, e.g. "Arm: Need Position Estimate").
   A reopened link (after a reconnect) never changes the mode or arms: whether the vehicle
   still obeys is the obedience monitor's call.

As the pose source beside another link (``role = "pose"``: an autopilot's EKF, or any
ODOMETRY sender, while the wheels are driven elsewhere) it only listens: no GUIDED, no
arming, no setpoints, no ``on_finish``, and the vehicle's mode is not an obedience
question; a lost heartbeat is still a failsafe.

At the end of a run :meth:`finish` applies ``on_finish`` (only while the vehicle is still
in GUIDED: an operator who took it over keeps it): HOLD, then disarm once stopped.

STATUSTEXT chunks (MAVLink 2 ``id`` / ``chunk_seq``) are joined into whole messages. A
vehicle that goes away is quiet: pymavlink's own prints go to the ``pymavlink`` logger
(throttled), a closed TCP connection ends the connection once (see
:mod:`~rover_driver.links.mavlink_adapter`), and repeated identical warnings are
throttled with a count.

Poses come from LOCAL_POSITION_NED paired with ATTITUDE (the attitude closest in time
within ``pair_window_s``, its yaw carried to the position's time with its yaw rate), or
from ODOMETRY; their time is the vehicle's (``time_boot_ms`` / ``time_usec``). LOCAL_NED
maps onto the driver's frame as x = north, y = east, θ = yaw: no sign flip. Setpoints go
out as SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED with type_mask 1511 (vx and
yaw_rate used; ArduPilot Rover turns that into "desired turn rate and speed", negative vx
meaning reverse). The service sends one every control period (≥ 10 Hz), far inside
ArduPilot's 3 s guided timeout. pymavlink itself stays behind
:class:`~rover_driver.links.mavlink_adapter.MavlinkConnection`; its message objects never
leave the MAVLink modules. The link always receives on its own thread (it must hear the
vehicle while :meth:`open` waits for it).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar

from rover_driver.control.angles import wrap_to_pi
from rover_driver.errors import LinkError
from rover_driver.links.ardupilot_limits import LIMIT_PARAMETERS, limits_from_parameters
from rover_driver.links.base import Command, LinkBase, LinkSetup
from rover_driver.links.contest import ContestWatch
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_adapter import (
    ROVER_MODES,
    MavlinkConnection,
    MavlinkRecord,
    mavlink,
    rover_mode_name,
)
from rover_driver.links.signing import load_signing_key
from rover_driver.links.statustext import StatustextJoiner
from rover_driver.links.stream_watch import CHECK_S as STREAM_CHECK_S
from rover_driver.links.stream_watch import StreamWatch
from rover_driver.throttle import ThrottledLog
from rover_driver.types import DriverState, Pose2D, Twist, VehicleLimit

log = logging.getLogger(__name__)
#: the wait for the first heartbeat checks for a stop request this often (s)
_OPEN_POLL_S = 0.1

#: SET_POSITION_TARGET_LOCAL_NED: ignore position, vz, acceleration and yaw; use vx, vy, yaw_rate
TYPE_MASK_SPEED_AND_TURN_RATE = 1511
_POSE_MESSAGES = {
    "local_position": (
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
    ),
    "odometry": (mavlink.MAVLINK_MSG_ID_ODOMETRY,),
}
#: the rates tried, highest first, after a refusal (ArduPilot's loop rates divided by
#: whole numbers of periods: what a 50, 100, 200 or 400 Hz loop can send)
STREAM_RATE_STEPS_HZ = (400.0, 200.0, 100.0, 80.0, 50.0, 40.0, 25.0, 20.0, 10.0, 5.0, 2.0, 1.0)
#: ArduPilot refuses a message interval shorter than this many loop periods
_LOOP_PERIODS_PER_MESSAGE = 1.25
_STATUSTEXT_KEPT = 20
#: after a refused command, wait this long for the STATUSTEXT that says why
_REASON_WAIT_S = 0.5
#: the STATUSTEXT prefixes that explain a refused arming
_ARMING_REASONS = ("Arm:", "PreArm:")
#: "stopped" for on_finish = disarm
_STOPPED_MPS = 0.05
_DRIVER_TO_MAV_STATE = {
    DriverState.IDLE: mavlink.MAV_STATE_STANDBY,
    DriverState.WAITING_FOR_LINK: mavlink.MAV_STATE_STANDBY,
    DriverState.WAITING_FOR_POSE: mavlink.MAV_STATE_STANDBY,
    DriverState.TRACKING: mavlink.MAV_STATE_ACTIVE,
    DriverState.FINISHED: mavlink.MAV_STATE_STANDBY,
    DriverState.FAILSAFE: mavlink.MAV_STATE_CRITICAL,
}


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    """Yaw (rotation about down) of a NED attitude quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class MavlinkLink(LinkBase):
    kind = "mavlink"
    command_type = Twist
    params_type = MavlinkLinkParams

    @classmethod
    def check_setup(cls, setup: LinkSetup) -> None:
        if setup.receive != "thread":
            raise LinkError("the MAVLink link receives on its own thread (receive = 'thread')")

    def __init__(
        self, params: MavlinkLinkParams | None = None, setup: LinkSetup | None = None
    ) -> None:
        super().__init__(setup)
        self.params = params or MavlinkLinkParams()
        self._conn: MavlinkConnection | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._events = threading.Condition()
        self._acks: dict[int, int] = {}
        self._heartbeat: tuple[float, int, bool] | None = None  # (received_s, mode, armed)
        #: poses going back in time: a second sender on the vehicle's ids
        self._contest = ContestWatch(self.params.contested_poses_per_s)
        self._driver_state = DriverState.IDLE
        self._position: tuple[float, float, float] | None = None  # (t, x, y)
        self._attitude: tuple[float, float, float] | None = None  # (t, yaw, yaw rate)
        self._statustext: deque[tuple[int, str]] = deque(maxlen=_STATUSTEXT_KEPT)  # (n, text)
        self._statustexts_seen = 0
        self._joiner = StatustextJoiner()
        self._parameters: dict[str, float] = {}
        self._granted_hz: dict[str, float] = {}
        self._started_s = time.monotonic()
        self._readiness = ""
        self._prepared_once = False
        self._banner_bytes = 0
        self._heard_mavlink = False
        self._streams = StreamWatch()  # the granted pose streams against their measured rates
        self._limits: tuple[VehicleLimit, ...] = ()  # the vehicle's bounds, read on connect
        self._speed_mps: float | None = None  # |LOCAL_POSITION_NED velocity|
        self._throttled = ThrottledLog(log)
        self._open_interrupted = False

    # --- LinkBase ---------------------------------------------------------------------

    def _open(self) -> None:
        p = self.params
        self._conn = MavlinkConnection(p.connect, p.baud, p.system_id, p.component_id)
        self._conn.on_sent(self._on_sent)
        self._banner_bytes = 0  # what came before this connection's first MAVLink message
        self._heard_mavlink = False
        self._streams = StreamWatch()
        if p.signing_key_file:
            self._conn.setup_signing(
                load_signing_key(p.signing_key_file),
                require=p.require_signing,
                link_id=p.signing_link_id,
            )
        self._stop.clear()
        self._started_s = time.monotonic()
        with self._events:
            self._heartbeat = None  # a reopened link waits for a fresh one
        self._position = self._attitude = None
        self._start_thread(self._heartbeat_loop, "mavlink heartbeat")
        self._receiver.start()  # the vehicle's answers are needed before open() returns
        try:
            self._wait_for_vehicle()
            self._request_heartbeat_rate()
            self._request_pose_streams()
            if self.role != "pose":  # the bounds of a vehicle this link commands
                self._limits = self._read_limits()
        except BaseException:
            self._receiver.stop()
            self._close()
            raise
        if self.role != "pose" and not self._prepared_once and (p.set_guided or p.arm):
            self._readiness = "waiting for the vehicle's heartbeat to show GUIDED and armed"
            self._start_thread(self._prepare_loop, "mavlink prepare")
        self._prepared_once = True

    def _start_thread(self, target: Callable[[], None], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _close(self) -> None:
        self._stop.set()
        with self._events:
            self._events.notify_all()  # a preparation waiting for an ACK gives up now
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _send_command(self, command: Command) -> None:
        assert isinstance(command, Twist)
        v, omega = command.v, command.omega
        if not _finite(v, omega):
            log.error("refusing non-finite setpoint %s: sending zero", command)
            self._count_sent(ok=False)
            v = omega = 0.0
        p = self.params
        self._send(
            lambda mav: mav.set_position_target_local_ned_send(
                self._time_boot_ms(),
                p.target_system,
                p.target_component,
                mavlink.MAV_FRAME_BODY_NED,
                TYPE_MASK_SPEED_AND_TURN_RATE,
                0.0,
                0.0,
                0.0,  # position: ignored
                v,
                0.0,
                0.0,  # vx forward (negative: reverse), vy = 0, vz ignored
                0.0,
                0.0,
                0.0,  # acceleration: ignored
                0.0,  # yaw: ignored
                omega,  # yaw rate, rad/s, positive turning right (= +θ)
            )
        )

    def _send_status(self, state: DriverState) -> None:
        self._driver_state = state  # the heartbeat thread reports it within a second

    def _condition(self, now: float) -> str:
        with self._events:
            heartbeat = self._heartbeat
            contested = self._contest.contested(now)
        if heartbeat is None:
            return "no vehicle heartbeat yet"
        stream_problem = self._streams.problem()
        if stream_problem:
            return stream_problem
        age = now - heartbeat[0]
        if age > self.params.heartbeat_timeout_s:
            return f"vehicle heartbeat lost ({age:.1f} s old)"
        if contested:
            return (
                f"pose stream contested: {self._contest.counted('poses went back in time')} "
                "(a second sender on the vehicle's ids? sign the link: [link.mavlink] "
                "signing_key_file and require_signing)"
            )
        return ""

    def _pose_rejected(self, reason: str, now: float) -> None:
        if reason == "time_backwards":
            with self._events:
                self._contest.note(now)

    def _disobedience(self, now: float) -> str:
        """ArduPilot Rover follows SET_POSITION_TARGET_LOCAL_NED only in GUIDED and armed:
        an operator's mode switch (HOLD, MANUAL, RTL, ...) or a disarm, seen in its
        HEARTBEAT, means it no longer obeys. A pose source (``role = "pose"``) is not
        driven: its mode and arming are not the driver's business."""
        del now
        if self.role == "pose":
            return ""
        with self._events:
            heartbeat = self._heartbeat
        if heartbeat is None:
            return ""
        _, mode, armed = heartbeat
        if mode != ROVER_MODES["GUIDED"]:
            return f"vehicle in {rover_mode_name(mode)}, not GUIDED"
        if not armed:
            return "vehicle disarmed"
        return ""

    def _readiness_now(self) -> str:
        return self._readiness

    def describe(self) -> str:
        p = self.params
        return (
            f"{p.connect} as {p.system_id}/{p.component_id}, vehicle "
            f"{p.target_system}/{p.target_component}"
        )

    def report(self) -> list[str]:
        mode = self.vehicle_mode()
        heartbeat = f"{mode[0]} {'armed' if mode[1] else 'disarmed'}" if mode else "none"
        return [f"vehicle heartbeat: {heartbeat}", f"stream rates granted: {self.stream_rates()}"]

    # --- vehicle control (blocking; before the control loop starts) --------------------

    def command_long(self, command: int, *params: float) -> int:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; the MAV_RESULT, or LinkError
        when no ACK comes after ``command_retries`` attempts."""
        p = self.params
        values = [*params, *([0.0] * (7 - len(params)))]
        for attempt in range(p.command_retries):
            with self._events:
                self._acks.pop(command, None)

            def send(mav: Any, confirmation: int = attempt) -> None:
                mav.command_long_send(
                    p.target_system, p.target_component, command, confirmation, *values
                )

            self._send(send)
            with self._events:
                if self._events.wait_for(lambda: command in self._acks, p.command_timeout_s):
                    return self._acks.pop(command)
        raise LinkError(
            f"MAVLink: no COMMAND_ACK for command {command} after {p.command_retries} attempts"
        )

    def set_mode(self, mode: str) -> None:
        """Switch to an ArduPilot Rover mode by name and wait until the heartbeat shows it."""
        number = ROVER_MODES.get(mode)
        if number is None:
            raise LinkError(f"unknown Rover mode {mode!r}; known: {', '.join(ROVER_MODES)}")
        result = self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number
        )
        self._require_accepted(result, f"mode change to {mode}")
        self._wait_for_heartbeat(lambda mode_now, armed: mode_now == number, f"mode {mode}")

    def set_armed(self, armed: bool) -> None:
        """Arm or disarm and wait until the heartbeat shows it."""
        seen = self._statustexts_seen
        result = self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)
        what = "arming" if armed else "disarming"
        self._require_accepted(result, what, seen)
        self._wait_for_heartbeat(lambda mode, now_armed: now_armed == armed, what)

    def stream_rates(self) -> dict[str, float]:
        """The pose message rates the vehicle granted (Hz), by message name."""
        return dict(self._granted_hz)

    def statustexts(self) -> list[str]:
        """The vehicle's last STATUSTEXT messages (chunks joined), oldest first."""
        with self._events:
            return [text for _, text in self._statustext]

    def _texts_since(self, seen: int) -> list[str]:
        with self._events:
            return [text for n, text in self._statustext if n > seen]

    def vehicle_mode(self) -> tuple[str, bool] | None:
        """(mode name, armed) from the last heartbeat, if any."""
        with self._events:
            heartbeat = self._heartbeat
        if heartbeat is None:
            return None
        return rover_mode_name(heartbeat[1]), heartbeat[2]

    def _require_accepted(self, result: int, what: str, seen: int | None = None) -> None:
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        raise LinkError(self._refusal(result, what, seen))

    def _refusal(self, result: int, what: str, seen: int | None = None) -> str:
        """ "the vehicle refused arming: MAV_RESULT_FAILED (Arm: Need Position Estimate)":
        the vehicle's reason is what it said after the command was sent (``seen``: the
        STATUSTEXT count then), waiting briefly for it; arming and pre-arm reasons first,
        else the last such reason it gave (it does not repeat one every attempt)."""
        names = mavlink.enums["MAV_RESULT"]
        name = names[result].name if result in names else str(result)
        if seen is None:
            texts = self.statustexts()[-3:]
        else:
            with self._events:
                self._events.wait_for(lambda: self._statustexts_seen > seen, _REASON_WAIT_S)
            texts = self._texts_since(seen)
        reasons = [t for t in texts if t.startswith(_ARMING_REASONS)]
        if not reasons:  # ArduPilot repeats a pre-arm reason only now and then: the last one
            earlier = [t for t in self.statustexts() if t.startswith(_ARMING_REASONS)]
            reasons = earlier[-1:] or texts[-3:]
        said = "; ".join(dict.fromkeys(reasons))  # each reason once, in order
        return f"the vehicle refused {what}: {name}" + (f" ({said})" if said else "")

    def interrupt_open(self) -> None:
        """Stop waiting for the vehicle's first heartbeat (a stop request while it waits).
        No lock: a signal handler may run it on the thread that holds ``_events``."""
        self._open_interrupted = True

    def _wait_for_vehicle(self) -> None:
        self._open_interrupted = False
        deadline = time.monotonic() + self.params.connect_timeout_s
        with self._events:
            while self._heartbeat is None and not self._open_interrupted:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    break
                self._events.wait(min(left, _OPEN_POLL_S))  # bounded: sees an interrupt
            if self._heartbeat is None:
                if self._open_interrupted:
                    raise LinkError("stopped while waiting for the vehicle's heartbeat")
                p = self.params
                raise LinkError(
                    f"no HEARTBEAT from system {p.target_system} component "
                    f"{p.target_component} on {p.connect} within {p.connect_timeout_s:g} s"
                )

    def _wait_for_heartbeat(self, test: Callable[[int, bool], bool], what: str) -> None:
        timeout_s = self.params.command_timeout_s * self.params.command_retries + 1.0
        if not self._heartbeat_shows(test, timeout_s):
            raise LinkError(f"the vehicle acknowledged {what} but its heartbeat never showed it")

    def _heartbeat_shows(self, test: Callable[[int, bool], bool], timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` (less if the link closes) for a heartbeat whose (mode,
        armed) pass ``test``; whether the last one does."""

        def shown() -> bool:
            heartbeat = self._heartbeat
            return heartbeat is not None and test(heartbeat[1], heartbeat[2])

        with self._events:
            self._events.wait_for(lambda: self._stop.is_set() or shown(), timeout_s)
            return shown()

    def _request_heartbeat_rate(self) -> None:
        """Ask for HEARTBEAT at ``heartbeat_rate_hz``: the obedience monitor sees a mode
        switch or a disarm only in the next heartbeat (1 Hz by default). Best effort: a
        refusal or no answer keeps the vehicle's rate, with a warning."""
        try:
            granted = self._ask_interval(
                mavlink.MAVLINK_MSG_ID_HEARTBEAT, self.params.heartbeat_rate_hz
            )
        except LinkError as exc:
            granted = False
            log.warning("HEARTBEAT rate request unanswered (%s)", exc)
        if not granted:
            log.warning(
                "the vehicle keeps its own HEARTBEAT rate: a mode change may take up to its "
                "period to be seen"
            )

    def _ask_interval(self, message_id: int, rate_hz: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL for ``message_id`` at ``rate_hz``; True (and the rate
        kept in :meth:`stream_rates`) when the vehicle accepts it."""
        result = self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return False
        self._granted_hz[mavlink.mavlink_map[message_id].msgname] = rate_hz
        return True

    def _request_pose_streams(self) -> None:
        """Each pose message at the highest rate the vehicle grants, up to ``pose_rate_hz``:
        first capped by SCHED_LOOP_RATE / 1.25 when the vehicle tells its loop rate, then
        down :data:`STREAM_RATE_STEPS_HZ` while it refuses."""
        wanted = self.params.pose_rate_hz
        loop_hz = self.read_parameter("SCHED_LOOP_RATE")
        if loop_hz is not None and loop_hz > 0.0 and wanted > loop_hz / _LOOP_PERIODS_PER_MESSAGE:
            capped = loop_hz / _LOOP_PERIODS_PER_MESSAGE
            log.info(
                "asking for %g Hz, not %g Hz: the vehicle's loop runs at SCHED_LOOP_RATE = %g Hz",
                capped,
                wanted,
                loop_hz,
            )
            wanted = capped
        rates = [wanted, *(r for r in STREAM_RATE_STEPS_HZ if r < wanted)]
        for message_id in _POSE_MESSAGES[self.params.pose_source]:
            name = mavlink.mavlink_map[message_id].msgname
            for rate in rates:
                if self._ask_interval(message_id, rate):
                    self._streams.granted(name, rate, time.monotonic())
                    break
                log.warning("vehicle refused %s at %g Hz", name, rate)
            else:
                raise LinkError(f"the vehicle refused to stream {name} even at {rates[-1]:g} Hz")
            log.info("streaming %s at %g Hz", name, rate)

    def _read_limits(self) -> tuple[VehicleLimit, ...]:
        """What the vehicle's ATC_* parameters bound (one read each; one it does not answer
        bounds nothing, and a vehicle that answers none is not asked five times)."""
        first, *others = LIMIT_PARAMETERS
        values = {first: self.read_parameter(first)}
        if values[first] is None:
            log.info("the vehicle does not answer %s: planning with the config's limits", first)
            return ()
        values.update((name, self.read_parameter(name)) for name in others)
        limits = limits_from_parameters(values)
        for limit in limits:
            log.info("the vehicle's %s bounds %s", limit.source, limit.key)
        return limits

    def vehicle_limits(self) -> tuple[VehicleLimit, ...]:
        return self._limits

    def read_parameter(self, name: str) -> float | None:
        """A vehicle parameter (PARAM_REQUEST_READ, one attempt of ``command_timeout_s``),
        or None when the vehicle does not answer."""
        p = self.params
        with self._events:
            self._parameters.pop(name, None)
        self._send(
            lambda mav: mav.param_request_read_send(
                p.target_system, p.target_component, name.encode(), -1
            )
        )
        with self._events:
            self._events.wait_for(lambda: name in self._parameters, p.command_timeout_s)
            return self._parameters.get(name)

    # --- getting the vehicle ready (first open only, its own thread) --------------------

    def _prepare_loop(self) -> None:
        """Ask for GUIDED and arming until the heartbeat shows both; :meth:`readiness`
        says what is missing. Ends when ready or when the link closes."""
        p = self.params
        while not self._stop.is_set():
            mode = self.vehicle_mode()
            if mode is None:
                self._readiness = "no vehicle heartbeat"
                self._stop.wait(0.2)
                continue
            name, armed = mode
            try:
                if p.set_guided and name != "GUIDED":
                    self._readiness = f"vehicle in {name}: asking for GUIDED"
                    if self._ask_quietly(self._try_guided):
                        continue
                elif p.arm and not armed:
                    if self._ask_quietly(self._try_arming):
                        continue
                else:
                    self._readiness = ""
                    log.info("vehicle ready: %s %s", name, "armed" if armed else "disarmed")
                    return
            except LinkError as exc:  # no ACK: the vehicle is busy or gone; ask again later
                self._readiness = str(exc)
            self._stop.wait(p.arm_retry_s)

    def _ask_quietly(self, attempt: Callable[[], str]) -> bool:
        """Run one attempt; True when it worked (go on at once), else keep its reason."""
        refusal = attempt()
        if refusal:
            if refusal != self._readiness:
                log.info("vehicle not ready: %s", refusal)
            self._readiness = refusal
            return False
        return True

    def _try_guided(self) -> str:
        seen = self._statustexts_seen
        result = self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ROVER_MODES["GUIDED"],
        )
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return self._refusal(result, "GUIDED", seen)
        self._heartbeat_shows(
            lambda mode, armed: mode == ROVER_MODES["GUIDED"], self.params.command_timeout_s * 2
        )
        return ""

    def _try_arming(self) -> str:
        seen = self._statustexts_seen
        result = self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return self._refusal(result, "arming", seen)
        self._heartbeat_shows(lambda mode, armed: armed, self.params.command_timeout_s * 2)
        return ""

    # --- the end of a run ---------------------------------------------------------------

    def finish(self) -> None:
        """``on_finish``: HOLD (and, for "disarm", disarm once stopped) — only while the
        vehicle is in GUIDED, i.e. still ours. Best effort: a failure is logged."""
        policy = self.params.on_finish
        mode = self.vehicle_mode()
        if policy == "keep" or self.role == "pose" or not self._is_open or mode is None:
            return
        if mode[0] != "GUIDED":
            log.info("on_finish = %s: vehicle in %s, left as it is", policy, mode[0])
            return
        gone = self._failure or self._condition(self._clock())
        if gone:
            self._throttled.warning(f"on_finish = {policy} not applied: {gone}")
            return
        try:
            self.set_mode("HOLD")
            if policy == "disarm" and mode[1]:
                self._wait_until_stopped(self.params.finish_timeout_s)
                self.set_armed(False)
            now = self.vehicle_mode()
            state = f"{now[0]} {'armed' if now[1] else 'disarmed'}" if now else "unknown"
            log.info("on_finish = %s: vehicle now %s", policy, state)
        except LinkError as exc:
            self._throttled.warning(f"on_finish = {policy} not completed: {exc}")

    def _wait_until_stopped(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            speed = self._speed_mps
            if speed is not None and speed < _STOPPED_MPS:
                return
            time.sleep(0.05)
        log.warning("on_finish: the vehicle did not report a stop within %g s", timeout_s)

    # --- threads ------------------------------------------------------------------------

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._started_s) * 1000.0) & 0xFFFFFFFF

    def _send(self, send: Callable[[Any], None]) -> None:
        conn = self._conn
        if conn is None:
            raise LinkError("MAVLink link is not open")
        try:
            with self._send_lock:
                send(conn.mav)
        except (OSError, ValueError, TypeError, RuntimeError) as exc:
            self._count_sent(ok=False)
            self._set_failure(f"send failed: {exc}")
            self._throttled.warning(f"MAVLink send failed: {exc}")
            return
        self._count_sent(ok=True)

    def _on_sent(self, msg: Any) -> None:
        if self.wire_tap is not None:
            self.wire_tap("tx", MavlinkRecord.of(msg))

    def _heartbeat_loop(self) -> None:
        """Our HEARTBEAT once a second; the stream watch asked every ``STREAM_CHECK_S``."""
        last_heartbeat_s = -math.inf
        while not self._stop.is_set():
            now_s = time.monotonic()
            if now_s - last_heartbeat_s >= 1.0:
                last_heartbeat_s = now_s
                state = _DRIVER_TO_MAV_STATE[self._driver_state]

                def send(mav: Any, status: int = state) -> None:
                    mav.heartbeat_send(
                        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                        mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        status,
                    )

                self._send(send)
            self._keep_streams()
            self._stop.wait(STREAM_CHECK_S)

    def _keep_streams(self) -> None:
        """Ask again for a pose stream that fell below half its granted rate (a ground
        station set stream rates); fire and forget: the heartbeat thread never waits."""
        p = self.params
        for verdict in self._streams.check(time.monotonic()):
            if verdict.give_up:
                log.error("%s", self._streams.problem())
                continue
            self._throttled.warning(verdict.text())
            message_id = getattr(mavlink, f"MAVLINK_MSG_ID_{verdict.name}")
            interval_us = 1e6 / verdict.granted_hz

            def ask(mav: Any, message: int = message_id, us: float = interval_us) -> None:
                mav.command_long_send(
                    p.target_system,
                    p.target_component,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    message,
                    us,
                    0,
                    0,
                    0,
                    0,
                    0,
                )

            self._send(ask)

    def _on_receive_error(self, exc: LinkError) -> None:
        self._set_failure(str(exc))
        self._throttled.warning(f"mavlink link: {exc}")

    def _receive(self, timeout_s: float) -> Any:
        conn = self._conn
        return None if conn is None else conn.receive(timeout_s)

    def _handle(self, msg: Any) -> None:
        self._count_received()
        kind = msg.get_type()
        if self.wire_tap is not None:
            self.wire_tap("rx", MavlinkRecord.of(msg))
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            if kind.startswith("UNKNOWN"):
                self._reject("unknown_message")
            elif "signature" in str(getattr(msg, "reason", "")):
                self._reject("bad_signature")  # unsigned, wrong key, or replayed
            elif not self._heard_mavlink:  # a text banner (SITL's first port), not an error
                self._banner_bytes += len(getattr(msg, "data", b"") or b"")
            else:
                self._reject("bad_data")
            return
        if not self._heard_mavlink:
            self._heard_mavlink = True
            if self._banner_bytes:
                log.info(
                    "ignored %d bytes before the vehicle's first MAVLink message (a text "
                    "banner, as SITL prints on its first port)",
                    self._banner_bytes,
                )
        p = self.params
        if msg.get_srcSystem() != p.target_system or msg.get_srcComponent() != p.target_component:
            self._reject("foreign_sender")
            return
        if self._failure:
            self._set_failure("")
        self._streams.arrived(kind, time.monotonic())
        handler = self._HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg)

    def _on_heartbeat(self, msg: Any) -> None:
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        now = self._clock()
        if self._heartbeat is None and self._conn is not None:
            self._conn.pin_to_last_sender()  # from now on we answer the vehicle only
        with self._events:
            self._heartbeat = (now, int(msg.custom_mode), armed)
            self._events.notify_all()
        name = rover_mode_name(int(msg.custom_mode))
        self._set_vehicle_state(f"{name} {'armed' if armed else 'disarmed'}")

    def _on_command_ack(self, msg: Any) -> None:
        with self._events:
            self._acks[int(msg.command)] = int(msg.result)
            self._events.notify_all()

    def _on_statustext(self, msg: Any) -> None:
        chunk = str(msg.text)
        for text in self._joiner.feed(chunk, int(msg.id), int(msg.chunk_seq)):
            log.info("vehicle says: %s", text)
            with self._events:
                self._statustexts_seen += 1
                self._statustext.append((self._statustexts_seen, text))
                self._events.notify_all()

    def _on_param_value(self, msg: Any) -> None:
        name = str(msg.param_id).split("\x00", 1)[0]
        with self._events:
            self._parameters[name] = float(msg.param_value)
            self._events.notify_all()

    def _on_local_position(self, msg: Any) -> None:
        if not _finite(msg.x, msg.y):
            self._reject("non_finite")
            return
        self._position = (msg.time_boot_ms * 1e-3, float(msg.x), float(msg.y))
        if _finite(msg.vx, msg.vy):
            self._speed_mps = math.hypot(msg.vx, msg.vy)
        self._pair()

    def _on_attitude(self, msg: Any) -> None:
        if not _finite(msg.yaw, msg.yawspeed):
            self._reject("non_finite")
            return
        self._attitude = (msg.time_boot_ms * 1e-3, float(msg.yaw), float(msg.yawspeed))
        self._pair()

    def _pair(self) -> None:
        position, attitude = self._position, self._attitude
        if position is None or attitude is None or self.params.pose_source != "local_position":
            return  # (with ODOMETRY as the pose, the default telemetry's pair makes none)
        gap_s = position[0] - attitude[0]
        if abs(gap_s) > self.params.pair_window_s:
            return
        self._position = None  # each position sample makes one pose
        yaw = attitude[1] + attitude[2] * gap_s
        self._deliver_pose(Pose2D(position[0], position[1], position[2], wrap_to_pi(yaw)))

    def _on_odometry(self, msg: Any) -> None:
        if self.params.pose_source != "odometry":
            return  # another estimator's, or one nobody asked for: not the pose source
        if msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD):
            self._reject("unsupported_frame")
            return
        q = msg.q
        if not _finite(msg.x, msg.y, *q):
            self._reject("non_finite")
            return
        yaw = yaw_from_quaternion(q[0], q[1], q[2], q[3])
        self._deliver_pose(Pose2D(msg.time_usec * 1e-6, float(msg.x), float(msg.y), yaw))

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkLink, Any], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_ACK": _on_command_ack,
        "STATUSTEXT": _on_statustext,
        "PARAM_VALUE": _on_param_value,
        "LOCAL_POSITION_NED": _on_local_position,
        "ATTITUDE": _on_attitude,
        "ODOMETRY": _on_odometry,
    }
