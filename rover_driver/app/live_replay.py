"""``replay LOG --live``: a recorded run played into the live view with its timing.

Every message of the MCAP file (its topic, schema, encoding and bytes, as recorded) goes to
a :class:`~rover_driver.recording.live.LiveView` at its original spacing (``speed`` > 1
plays faster), so Foxglove shows a past run as it showed the live one.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from rover_driver.app.pacing import play_timed
from rover_driver.errors import RecordingError


def play_live(
    path: Path,
    live: Any,
    *,
    speed: float = 1.0,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[float], None] | None = None,
) -> int:
    """Send the log's messages to ``live`` (a LiveView); how many were sent."""
    items: list[tuple[int, tuple[str, tuple[str, str, bytes], str, bytes]]] = []
    try:
        with path.open("rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                described = (schema.name, schema.encoding, schema.data) if schema else ("", "", b"")
                items.append(
                    (
                        message.log_time,
                        (channel.topic, described, channel.message_encoding, message.data),
                    )
                )
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{path}: cannot read the log: {exc}") from exc
    if not items:
        raise RecordingError(f"{path}: no messages to play")

    def send(item: tuple[str, tuple[str, str, bytes], str, bytes], log_ns: int) -> None:
        topic, schema, encoding, data = item
        live.add(topic, schema, encoding, data, log_ns)

    return play_timed(items, send, speed, should_stop, progress)
