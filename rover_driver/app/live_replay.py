"""``replay LOG --live``: a recorded run played into the live view with its timing.

Every message of the MCAP file (its topic, schema, encoding and bytes, as recorded) goes to
a :class:`~rover_driver.recording.live.LiveView` at its original spacing (``speed`` > 1
plays faster), so Foxglove shows a past run as it showed the live one.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema

from rover_driver.app.pacing import play_timed
from rover_driver.errors import RecordingError, RecordTooLargeError
from rover_driver.recording.bounded import records
from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES

#: one message to play: (log time ns, (topic, (schema name, encoding, data), encoding, data))
Item = tuple[int, tuple[str, tuple[str, str, bytes], str, bytes]]


def load_messages(path: Path, max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES) -> list[Item]:
    """Every message of the log in log-time order, read as the other tools read it
    (:mod:`~rover_driver.recording.bounded`: no record or chunk beyond the bound)."""
    items: list[Item] = []
    schemas: dict[int, tuple[str, str, bytes]] = {0: ("", "", b"")}
    channels: dict[int, Channel] = {}
    try:
        with path.open("rb") as f:
            for record in records(f, max_record_bytes):
                if isinstance(record, Schema):
                    schemas[record.id] = (record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    described = schemas[channel.schema_id]
                    items.append(
                        (
                            record.log_time,
                            (channel.topic, described, channel.message_encoding, record.data),
                        )
                    )
    except RecordTooLargeError as exc:
        raise RecordTooLargeError(f"{path}: {exc}") from exc
    except (OSError, ValueError, KeyError, McapError) as exc:
        raise RecordingError(f"{path}: cannot read the log: {exc}") from exc
    items.sort(key=lambda item: item[0])  # stable: equal log times keep the file's order
    if not items:
        raise RecordingError(f"{path}: no messages to play")
    return items


def log_channels(items: list[Item]) -> dict[str, tuple[tuple[str, str, bytes], str]]:
    """Each topic of the messages and its (schema, message encoding), as the log has them:
    what the live view declares before it serves (``LiveView(channels=...)``)."""
    channels: dict[str, tuple[tuple[str, str, bytes], str]] = {}
    for _, (topic, schema, encoding, _) in items:
        channels.setdefault(topic, (schema, encoding))
    return channels


def play_live(
    items: list[Item],
    live: Any,
    *,
    speed: float = 1.0,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[float], None] | None = None,
) -> int:
    """Send the messages (:func:`load_messages`) to ``live`` (a LiveView) at their spacing;
    how many were sent."""

    def send(item: tuple[str, tuple[str, str, bytes], str, bytes], log_ns: int) -> None:
        topic, schema, encoding, data = item
        live.add(topic, schema, encoding, data, log_ns)

    return play_timed(items, send, speed, should_stop, progress)
