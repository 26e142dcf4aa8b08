"""``[link.mavlink]``: the MAVLink link's parameters and its protocol checks.

Importing this module loads no pymavlink: the config is validated without it. The link
itself is :class:`rover_driver.links.mavlink_link.MavlinkLink`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from rover_driver.errors import ConfigError
from rover_driver.links.base import LinkNeeds
from rover_driver.links.signing import load_signing_key
from rover_driver.params import param

#: the pose sources: LOCAL_POSITION_NED paired with ATTITUDE, or ODOMETRY
POSE_SOURCES = ("local_position", "odometry")
#: what the link leaves the vehicle in when the run ends (if it is still GUIDED)
FINISH_POLICIES = ("disarm", "hold", "keep")
#: bytes of a MAVLink 2 SET_POSITION_TARGET_LOCAL_NED on the wire (51 payload + 12 framing)
SETPOINT_BYTES = 63
#: pymavlink's network connection forms, each followed by HOST:PORT (no baud-rate budget)
NETWORK_FORMS = ("udpin", "udpout", "udpbcast", "udp", "tcpin", "tcp")
EXPECTED_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
    "or a serial device such as /dev/ttyACM0"
)


def connection_problem(connect: str) -> str:
    """Why pymavlink could never open ``connect`` ("" when it can try): the forms of
    ``mavutil.mavlink_connection`` this link supports and a port in 1..65535. A serial device
    that does not exist is not a problem of the config: an autopilot on USB enumerates when
    it likes, so opening waits for it like a network peer (:func:`serial_device_missing`)."""
    form, sep, rest = connect.partition(":")
    if sep and form in NETWORK_FORMS:
        host, sep, port = rest.rpartition(":")
        if not sep or not host:
            return f"{connect!r}: {form}: needs HOST:PORT"
        if not port.isdigit() or not 1 <= int(port) <= 65535:
            return f"{connect!r}: port {port!r} must be a number in 1..65535"
        return ""
    if connect.startswith("/") or connect.upper().startswith("COM"):
        return ""
    return f"{connect!r} is not a connection pymavlink can open; expected {EXPECTED_FORMS}"


def serial_device_missing(connect: str) -> str | None:
    """What opening waits for when ``connect`` names a serial device that is not there
    (yet); None when it is there or ``connect`` is not a device path."""
    if not connect.startswith("/") or os.path.exists(connect):
        return None
    return (
        f"serial device {connect} does not exist (yet): is the autopilot plugged in and "
        "powered? (ls /dev/serial/by-id/ lists what is)"
    )


#: the form the other end of a network connection uses (pymavlink's ``udp:`` listens)
_PEER_FORMS = {
    "udpin": "udpout",
    "udp": "udpout",
    "udpout": "udpin",
    "tcp": "tcpin",
    "tcpin": "tcp",
}


def peer_connection(connect: str) -> str | None:
    """The connection string the other end of ``connect`` opens (``udpin:H:P`` →
    ``udpout:H:P``, ``tcp:H:P`` → ``tcpin:H:P``, ...); None for a serial device or a
    broadcast, which no simulated vehicle in this process can be the other end of."""
    form, sep, rest = connect.partition(":")
    peer = _PEER_FORMS.get(form) if sep else None
    return None if peer is None or connection_problem(connect) else f"{peer}:{rest}"


@dataclass(frozen=True, slots=True)
class MavlinkLinkParams:
    """``[link.mavlink]``: where the vehicle is, who we are, what to ask of it."""

    connect: str = param(
        "udpin:127.0.0.1:14550",
        description="pymavlink connection: udpin:HOST:PORT, udpout:..., tcp:HOST:PORT, or a "
        "serial device",
    )
    baud: int = param(115200, unit="bit/s", ge=1200, le=10_000_000, description="serial only")
    system_id: int = param(1, ge=1, le=255, description="our MAVLink system id")
    component_id: int = param(
        191, ge=1, le=255, description="our component id (191: MAV_COMP_ID_ONBOARD_COMPUTER)"
    )
    target_system: int = param(1, ge=1, le=255, description="the vehicle's system id")
    target_component: int = param(1, ge=1, le=255, description="the autopilot's component id")
    pose_source: str = param(
        POSE_SOURCES[0],
        choices=POSE_SOURCES,
        description="local_position: LOCAL_POSITION_NED + ATTITUDE; odometry: ODOMETRY",
    )
    pose_rate_hz: float = param(
        40.0,
        unit="Hz",
        ge=1.0,
        le=1000.0,
        description="pose stream rate to ask for; more than the vehicle's SCHED_LOOP_RATE / "
        "1.25 is lowered to that (ArduPilot Rover: 50 Hz loop, 40 Hz streams)",
    )
    pair_window_s: float = param(
        0.05, unit="s", gt=0.0, le=1.0, description="largest position–attitude time gap paired"
    )
    connect_timeout_s: float = param(
        10.0, unit="s", gt=0.0, le=600.0, description="wait this long for the first heartbeat"
    )
    heartbeat_rate_hz: float = param(
        10.0,
        unit="Hz",
        ge=1.0,
        le=50.0,
        description="HEARTBEAT rate to ask for (SET_MESSAGE_INTERVAL): how soon a mode change "
        "or disarm is seen; a refusal keeps the vehicle's own (1 Hz)",
    )
    heartbeat_timeout_s: float = param(
        3.0, unit="s", gt=0.0, le=60.0, description="vehicle heartbeat older than this: unhealthy"
    )
    contested_poses_per_s: int = param(
        10,
        ge=1,
        le=10_000,
        description="poses going back in time per second that make the link unhealthy (a "
        "second sender on the vehicle's ids: sign the link)",
    )
    command_timeout_s: float = param(
        1.0, unit="s", gt=0.0, le=30.0, description="wait this long for each COMMAND_ACK"
    )
    command_retries: int = param(3, ge=1, le=10, description="attempts per command")
    signing_key_file: str = param(
        "", description="MAVLink 2 signing key file (mode 600); empty: no signing"
    )
    require_signing: bool = param(
        True, description="with a key: ignore unsigned and wrongly signed messages"
    )
    signing_link_id: int = param(1, ge=0, le=255, description="our signing link id")
    set_guided: bool = param(
        False, description="switch the vehicle to GUIDED once it is up (again if it falls back)"
    )
    arm: bool = param(
        False, description="arm the vehicle as soon as it accepts (after GUIDED); first open only"
    )
    arm_retry_s: float = param(
        2.0,
        unit="s",
        gt=0.0,
        le=60.0,
        description="while the vehicle boots, ask for GUIDED / arming again this often",
    )
    on_finish: str = param(
        FINISH_POLICIES[0],
        choices=FINISH_POLICIES,
        description="when the run ends with the vehicle still in GUIDED: disarm: HOLD, then "
        "disarm once stopped; hold: HOLD, stay armed; keep: leave it in GUIDED",
    )
    finish_timeout_s: float = param(
        5.0,
        unit="s",
        gt=0.0,
        le=60.0,
        description="on_finish = disarm: wait this long for the vehicle to stop in HOLD",
    )

    @property
    def expected_pose_rate_hz(self) -> float | None:
        return self.pose_rate_hz

    @property
    def in_process_bus(self) -> bool:
        return False

    def problems(self, needs: LinkNeeds) -> list[str]:
        """The connection string; the signing key file (exists, owner-only, parseable: the
        message names the file, never its content); on a serial line, the setpoint stream
        against the baud rate."""
        problem = connection_problem(self.connect)
        if problem:
            return [f"[link.mavlink] connect = {problem}"]
        if self.signing_key_file:
            try:
                load_signing_key(self.signing_key_file)
            except ConfigError as exc:
                return [f"[link.mavlink] signing_key_file = {exc}"]
        if self.connect.partition(":")[0] in NETWORK_FORMS:
            return []
        needed_bps = needs.rate_hz * SETPOINT_BYTES * 10 + 200  # 8N1; heartbeat and commands
        if needed_bps > 0.8 * self.baud:
            return [
                f"[service] rate_hz = {needs.rate_hz:g}: setpoints need about "
                f"{needed_bps:.0f} bit/s, more than 80 % of [link.mavlink] baud = {self.baud}"
            ]
        return []
