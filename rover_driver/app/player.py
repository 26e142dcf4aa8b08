"""Playing a log's received wire traffic back onto a bus or a MAVLink connection.

Like python-can's ``can.player``: every frame the driver received (``/can/rx`` and
``/odrive/rx``, each onto the bus it came from; or ``/mavlink/rx`` packets) is sent again
with its original spacing (``speed`` > 1 plays faster), so a service listening on that
bus is driven from the recording exactly as the vehicle drove the original run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from rover_driver.app.can_traffic import recorded_buses
from rover_driver.app.pacing import play_timed
from rover_driver.errors import LinkError, RecordingError
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_bus import CanBus
from rover_driver.links.can_codec import CanFrame
from rover_driver.links.mavlink_adapter import MavlinkConnection
from rover_driver.recording import topics
from rover_driver.recording.reader import LogContents

T = TypeVar("T")


def play_can(
    contents: LogContents,
    *,
    interface: str | None = None,
    channel: str | None = None,
    speed: float = 1.0,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[float], None] | None = None,
) -> tuple[int, list[str]]:
    """Send the log's received CAN frames (``/can/rx``, ``/odrive/rx``) each on the bus it
    was received on (:func:`~rover_driver.app.can_traffic.recorded_buses`), or on
    ``interface`` / ``channel`` where given; how many, and the buses played onto."""
    targets: dict[tuple[str, str], None] = {}  # (interface, channel), in order, once each
    frames: list[tuple[int, tuple[tuple[str, str], CanFrame]]] = []
    for bus in recorded_buses(contents):
        key = (interface or bus.interface, channel or bus.channel)
        targets[key] = None
        frames += [(ns, (key, frame)) for ns, frame in bus.received]
    if not frames:
        raise RecordingError(f"{contents.path}: the log's CAN traffic has no received frames")
    frames.sort(key=lambda item: item[0])
    opened: dict[tuple[str, str], CanBus] = {}
    try:
        for key in targets:
            opened[key] = CanBus(CanLinkParams(interface=key[0], channel=key[1]))

        def send(item: tuple[tuple[str, str], CanFrame]) -> None:
            key, frame = item
            opened[key].send(frame, timeout_s=0.01)

        sent = _play(frames, send, speed, should_stop, progress)
    finally:
        for can_bus in opened.values():
            can_bus.shutdown()
    return sent, [f"{key[0]} {key[1]}" for key in targets]


def play_mavlink(
    contents: LogContents,
    connect: str,
    *,
    speed: float = 1.0,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[float], None] | None = None,
) -> int:
    """Send the log's received MAVLink packets to ``connect``; returns how many."""
    packets = [
        (ns, r) for ns, topic, r in contents.wire if topic == topics.MAVLINK_RX and r["bytes"]
    ]
    if not packets:
        raise LinkError(f"{contents.path}: no {topics.MAVLINK_RX} messages to play")
    conn = MavlinkConnection(connect, 115200, 1, 1)
    try:
        return _play(
            packets, lambda r: conn.write(bytes.fromhex(r["bytes"])), speed, should_stop, progress
        )
    finally:
        conn.close()


def _play(
    items: list[tuple[int, T]],
    send: Callable[[T], None],
    speed: float,
    should_stop: Callable[[], bool],
    progress: Callable[[float], None] | None,
) -> int:
    return play_timed(items, lambda record, ns: send(record), speed, should_stop, progress)
