"""Playing a log's received wire traffic back onto a bus or a MAVLink connection.

Like python-can's ``can.player``: every frame the driver received (``/can/rx``, or
``/mavlink/rx`` packets) is sent again with its original spacing (``speed`` > 1 plays
faster), so a service listening on that bus is driven from the recording exactly as the
vehicle drove the original run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rover_driver.app.pacing import play_timed
from rover_driver.errors import LinkError
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_bus import CanBus
from rover_driver.links.can_codec import CanFrameRecord
from rover_driver.links.mavlink_adapter import MavlinkConnection
from rover_driver.recording import topics
from rover_driver.recording.reader import LogContents
from rover_driver.recording.schema import from_json


def play_can(
    contents: LogContents,
    params: CanLinkParams,
    *,
    speed: float = 1.0,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[float], None] | None = None,
) -> int:
    """Send the log's received CAN frames on the bus of ``params``; returns how many."""
    frames = [(ns, record) for ns, topic, record in contents.wire if topic == topics.CAN_RX]
    if not frames:
        raise LinkError(f"{contents.path}: no {topics.CAN_RX} frames to play")
    bus = CanBus(params)

    def send(record: dict[str, Any]) -> None:
        bus.send(from_json(CanFrameRecord, record).frame(), timeout_s=0.01)

    try:
        return _play(frames, send, speed, should_stop, progress)
    finally:
        bus.shutdown()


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
    items: list[tuple[int, dict[str, Any]]],
    send: Callable[[dict[str, Any]], None],
    speed: float,
    should_stop: Callable[[], bool],
    progress: Callable[[float], None] | None,
) -> int:
    return play_timed(items, lambda record, ns: send(record), speed, should_stop, progress)
