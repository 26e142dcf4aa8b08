"""A log's CAN traffic, bus by bus: what ``export --can`` writes and ``replay --to-bus``
plays.

Every link kind that speaks CAN records its frames on its own wire topics as
:class:`~rover_driver.links.can_codec.CanFrameRecord` (``/can/rx``, ``/can/tx`` for the
project's protocol; ``/odrive/rx``, ``/odrive/tx`` for ODrive's CANSimple). A split run
has two such kinds, on one bus or on two; the recorded config says which bus each was on
(``[link]``'s ``params`` for the command link, ``pose_params`` for the pose half), so the
traffic is grouped by bus: two halves on the same interface and channel are one bus.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

from rover_driver.errors import RecordingError
from rover_driver.links.can_codec import CanFrame, CanFrameRecord
from rover_driver.recording.reader import LogContents
from rover_driver.recording.schema import from_json

__all__ = ["RecordedBus", "recorded_buses", "recorded_frame"]


@dataclass(frozen=True)
class RecordedBus:
    """One bus of a run: where it was, the link kinds on it, its frames in time order
    (``(log_time_ns, frame, received)``)."""

    interface: str
    channel: str
    kinds: tuple[str, ...]
    frames: list[tuple[int, CanFrame, bool]]
    unreadable: int = 0  # records on its topics that are not a frame (left out)

    @property
    def received(self) -> list[tuple[int, CanFrame]]:
        return [(ns, frame) for ns, frame, received in self.frames if received]


def recorded_frame(record: Any) -> CanFrame | None:
    """The frame of one wire record; None for a record that is not one (a damaged or
    edited log: no id, a payload that is not hex)."""
    if not isinstance(record, dict) or not isinstance(record.get("id"), int):
        return None
    try:
        frame: CanFrame = from_json(CanFrameRecord, record).frame()
    except (TypeError, ValueError):
        return None
    return frame


def _can_kinds(contents: LogContents) -> list[str]:
    """The link kinds whose wire topics carry CAN frames, in the order first recorded."""
    kinds: list[str] = []
    for topic, schema in contents.schemas.items():
        kind, _, direction = topic.strip("/").partition("/")
        is_can = schema == CanFrameRecord.schema_title and direction in ("rx", "tx")
        if is_can and kind not in kinds:
            kinds.append(kind)
    return kinds


def _bus_of(kind: str, link: dict[str, Any]) -> tuple[str, str]:
    """The (interface, channel) the recorded config gives the ``kind`` half of the link
    (a config without them: python-can's in-process bus, as the defaults are)."""
    if link.get("pose_link") == kind and link.get("kind") != kind:
        params = link.get("pose_params", {})
    else:
        params = link.get("params", {})
    return str(params.get("interface", "virtual")), str(params.get("channel", "rover"))


def recorded_buses(contents: LogContents) -> list[RecordedBus]:
    """The log's CAN traffic grouped by bus (read the log with ``wire=True``). A log with
    none is a :class:`RecordingError` that says what the log holds instead."""
    link = contents.config().get("link", {})
    grouped: dict[tuple[str, str], list[str]] = {}
    for kind in _can_kinds(contents):
        grouped.setdefault(_bus_of(kind, link), []).append(kind)
    buses = []
    for (interface, channel), kinds in grouped.items():
        topics = {f"/{kind}/{direction}" for kind in kinds for direction in ("rx", "tx")}
        frames, unreadable = [], 0
        for ns, topic, record in contents.wire:
            if topic not in topics:
                continue
            frame = recorded_frame(record)
            if frame is None:
                unreadable += 1
            else:
                frames.append((ns, frame, topic.endswith("/rx")))
        if frames:
            frames.sort(key=lambda item: item[0])
            buses.append(RecordedBus(interface, channel, tuple(kinds), frames, unreadable))
    if not buses:
        raise RecordingError(f"{contents.path}: no CAN frames in the log: {_what_it_has(contents)}")
    return buses


def _what_it_has(contents: LogContents) -> str:
    """What a log without CAN traffic holds instead, as the error says it."""
    wire = Counter(topic for _, topic, _ in contents.wire)
    if wire:
        held = ", ".join(f"{topic} ({count})" for topic, count in sorted(wire.items()))
        return f"its wire traffic is {held}"
    raw_wire = contents.config().get("recording", {}).get("raw_wire", True)
    kind = contents.config().get("link", {}).get("kind", "?")
    if not raw_wire:
        return f"the {kind} run was recorded with recording.raw_wire = false"
    topics = ", ".join(sorted(contents.schemas)) or "no topics at all"
    return f"no wire traffic was recorded (the {kind} run's log has {topics})"
