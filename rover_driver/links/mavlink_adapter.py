"""The pymavlink edge: the one class that touches pymavlink's internals.

:class:`MavlinkConnection` opens a pymavlink connection (``mavutil.mavlink_connection``)
and makes it speak MAVLink 2 with the ``ardupilotmega`` dialect *explicitly*, on this
connection only: pymavlink picks its wire protocol from the ``MAVLINK20`` environment
variable at import time, so instead of setting that variable (a process-wide side effect)
the connection's ``mav`` packer/parser is replaced with the MAVLink 2 dialect's. Other
internals it handles: the order of pymavlink's signature check
(:class:`VerifyFirstMAVLink`), pinning a ``udpin`` connection to the vehicle's address (pymavlink's
receive path adds every sender to ``clients`` while our thread sends to them all), and
signing set-up.

A lost vehicle stays quiet: pymavlink prints on its own (a TCP connection that the
vehicle closed prints "EOF on TCP socket" on every read, in a busy loop; a refused connect
prints "Connection refused sleeping" and sleeps a second per retry). Here its module-level
prints go to the ``pymavlink`` logger, identical lines throttled; a TCP connection is
opened with one attempt (no sleeping retries: the caller retries, off the control loop);
and an end of file or a reset ends the connection once (:class:`LinkError`), after which
it reports nothing instead of spinning.

Everything else uses the documented surface: ``connection.mav.<message>_send(...)`` and
the received message objects (``get_type()``, fields), and :data:`mavlink` for constants.
The driver's link (:mod:`rover_driver.links.mavlink_link`), the simulated vehicle
(:mod:`sim_bridge.mavlink_node`) and the bus player use it.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from rover_driver.errors import LinkError
from rover_driver.links.mavlink import serial_device_missing
from rover_driver.throttle import ThrottledLog

__all__ = [
    "ROVER_MODES",
    "MavlinkConnection",
    "MavlinkRecord",
    "VerifyFirstMAVLink",
    "mavlink",
    "rover_mode_name",
]

#: the signature's part of a signed MAVLink 2 packet: link id, 6-byte timestamp, 6 bytes
SIGNATURE_BYTES = 13

#: ArduPilot Rover's custom modes by name (mavutil.mode_mapping_rover, reversed)
ROVER_MODES: dict[str, int] = {name: number for number, name in mavutil.mode_mapping_rover.items()}


_pymavlink_log = ThrottledLog(logging.getLogger("pymavlink"), interval_s=10.0)


def _print_to_log(*args: object, **kwargs: object) -> None:
    """pymavlink's ``print`` (its module's global name), as a throttled log line."""
    del kwargs
    _pymavlink_log.log(logging.INFO, " ".join(str(a) for a in args))


mavutil.print = _print_to_log  # shadows the builtin in that module only


class PeerClosedError(ConnectionError):
    """The vehicle closed (or reset) the TCP connection."""


def rover_mode_name(number: int) -> str:
    return str(mavutil.mode_mapping_rover.get(number, f"mode {number}"))


@dataclass(frozen=True, slots=True)
class MavlinkRecord:
    """A MAVLink message as the log records it (``/mavlink/rx``, ``/mavlink/tx``)."""

    schema_title: ClassVar[str] = "rover_driver.MavlinkMessage"

    msgid: int
    type: str
    sysid: int
    compid: int
    bytes: str  # the packet as hex

    @classmethod
    def of(cls, msg: Any) -> MavlinkRecord:
        try:
            raw = bytes(msg.get_msgbuf())
        except (TypeError, ValueError):  # BAD_DATA and the like
            raw = b""
        return cls(
            int(msg.get_msgId()),
            str(msg.get_type()),
            int(msg.get_srcSystem()),
            int(msg.get_srcComponent()),
            raw.hex(),
        )


class _UdpClients(set[Any]):
    """The peer addresses of a ``udpin`` connection, safe to change while it is iterated,
    and pinned to one address once asked: nothing sent then goes to anybody else."""

    def __init__(self) -> None:
        super().__init__()
        self._guard = threading.Lock()
        self.pinned: Any = None
        self.last: Any = None  # the sender of the datagram being parsed now

    def add(self, address: Any) -> None:
        self.last = address
        with self._guard:
            if self.pinned is None or address == self.pinned:
                super().add(address)

    def pin(self) -> None:
        with self._guard:
            if self.last is not None:
                self.pinned = self.last
                self.clear()
                super().add(self.pinned)

    def __iter__(self) -> Any:
        with self._guard:
            return iter(list(super().__iter__()))


class VerifyFirstMAVLink(mavlink.MAVLink):  # type: ignore[misc]  # pymavlink is untyped
    """pymavlink's packer/parser with the signature checked *before* the stream timestamp.

    pymavlink's generated ``check_signature`` (2.4.50; since the fix of ArduPilot/pymavlink
    #961 it stores the timestamp on every packet) stores the packet's timestamp for its
    (link id, system, component) stream and only then compares the signature. So one
    packet with a valid CRC, the vehicle's ids and a garbage signature, stamped "now" or
    later, makes every genuine packet after it look like a replay: a denial of service
    by anybody on the link, with no key. ArduPilot's C library verifies first. This
    override does the same: a packet whose signature is wrong is refused before anything
    is stored, then pymavlink's own check (timestamp order, new streams) runs unchanged.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        secret = self.signing.secret_key
        if secret is None or len(msgbuf) < SIGNATURE_BYTES:
            return False
        digest = hashlib.sha256(bytes(secret) + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        return bool(super().check_signature(msgbuf, srcSystem, srcComponent))


def refuse_a_held_udp_port(connect: str) -> None:
    """LinkError when ``connect`` listens on UDP (``udpin:`` / ``udp:``) at a port another
    socket holds. pymavlink binds with SO_REUSEADDR, so a second driver on the same port
    (a systemd service and a manual run) would bind without an error and take half of the
    vehicle's datagrams; a probe bound without it fails where the port is taken."""
    scheme, _, address = connect.partition(":")
    if scheme not in ("udpin", "udp"):
        return
    host, _, port_text = address.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        return  # pymavlink reports the malformed address itself
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", port))  # udpin without a host: every address
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(
                f"cannot open MAVLink connection {connect!r}: UDP port {port} is already in "
                "use by another process (another rover-driver, or its service?); two "
                "drivers on one port would each get half of the vehicle's messages"
            ) from exc
    finally:
        probe.close()


#: what to do when a serial device is there but this user may not open it
_SERIAL_PERMISSION_HINT = (
    " — this user may not open the device: add it to the device's group (`ls -l` shows it, "
    "usually dialout: `sudo usermod -aG dialout $USER`, then log in again; the systemd unit "
    "runs with Group=dialout)"
)


class MavlinkConnection:
    """A MAVLink 2 connection (any pymavlink connection string); errors are LinkError."""

    def __init__(self, connect: str, baud: int, system_id: int, component_id: int) -> None:
        missing = serial_device_missing(connect)
        if missing is not None:  # waited for like a network peer (the service retries)
            raise LinkError(missing)
        refuse_a_held_udp_port(connect)
        try:
            conn = mavutil.mavlink_connection(
                connect,
                baud=baud,
                source_system=system_id,
                source_component=component_id,
                retries=0,  # one connect attempt; pymavlink's retries sleep and print
            )
        except (OSError, ValueError, OverflowError) as exc:
            hint = _SERIAL_PERMISSION_HINT if getattr(exc, "errno", None) == errno.EACCES else ""
            raise LinkError(f"cannot open MAVLink connection {connect!r}: {exc}{hint}") from exc
        self._peer_closed = False
        if isinstance(conn, mavutil.mavtcp):
            # pymavlink's EOF / reset hooks print and (without autoreconnect) return, so
            # every later read hits EOF again: end the connection instead, once
            conn.handle_eof = conn.handle_disconnect = self._on_peer_closed
        # MAVLink 2 on this connection, whatever the environment says (see the module doc)
        conn.mav = VerifyFirstMAVLink(conn, srcSystem=system_id, srcComponent=component_id)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
        self._udp_clients: _UdpClients | None = None
        if isinstance(conn, mavutil.mavudp) and conn.udp_server:
            self._udp_clients = conn.clients = _UdpClients()
        self._conn = conn

    @property
    def mav(self) -> Any:
        """pymavlink's ``MAVLink`` object: ``mav.<message>_send(...)``."""
        return self._conn.mav

    def on_sent(self, callback: Callable[[Any], None]) -> None:
        """Call ``callback(message)`` for every message sent."""
        self._conn.mav.set_send_callback(callback)

    def setup_signing(self, key: bytes, *, require: bool, link_id: int) -> None:
        """Sign what we send; with ``require`` accept only correctly signed messages
        (pymavlink also rejects a signed packet whose timestamp is not newer than the last
        of its stream, i.e. a replay)."""

        def allow_unsigned(mav: Any, message_id: int) -> bool:
            del mav, message_id
            return not require

        self._conn.setup_signing(
            key, sign_outgoing=True, allow_unsigned_callback=allow_unsigned, link_id=link_id
        )

    def _on_peer_closed(self) -> None:
        self._peer_closed = True
        raise PeerClosedError("the vehicle closed the connection")

    @property
    def peer_closed(self) -> bool:
        return self._peer_closed

    def receive(self, timeout_s: float) -> Any:
        """The next message (waiting up to ``timeout_s``; 0: only what is there), or None.
        Once the vehicle closed a TCP connection: LinkError once, then always None after
        waiting ``timeout_s`` (the connection must be reopened)."""
        if self._peer_closed:
            time.sleep(timeout_s)
            return None
        try:
            if timeout_s > 0.0:
                return self._conn.recv_match(blocking=True, timeout=timeout_s)
            return self._conn.recv_match(blocking=False)
        except (OSError, ValueError) as exc:
            raise LinkError(f"receive failed: {exc}") from exc

    def pin_to_last_sender(self) -> None:
        """On a ``udpin`` connection: from now on answer only who sent the last datagram."""
        if self._udp_clients is not None:
            self._udp_clients.pin()

    def write(self, packet: bytes) -> None:
        try:
            self._conn.write(packet)
        except OSError as exc:
            raise LinkError(f"MAVLink write failed: {exc}") from exc

    def close(self) -> None:
        self._conn.close()
