"""A log's CAN traffic as a CAN log file for the usual tools (python-can's writers)."""

from __future__ import annotations

from pathlib import Path

from rover_driver.errors import RecordingError
from rover_driver.links.can_bus import write_can_log
from rover_driver.links.can_codec import CanFrameRecord
from rover_driver.recording import topics
from rover_driver.recording.reader import LogContents
from rover_driver.recording.schema import from_json


def export_can(contents: LogContents, path: Path) -> int:
    """Every frame of ``/can/rx`` (received) and ``/can/tx`` (sent), in time order, with the
    log's times; how many were written."""
    frames = [
        (ns * 1e-9, from_json(CanFrameRecord, record).frame(), topic == topics.CAN_RX)
        for ns, topic, record in sorted(contents.wire, key=lambda item: item[0])
        if topic in (topics.CAN_RX, topics.CAN_TX)
    ]
    if not frames:
        raise RecordingError(f"{contents.path}: no CAN traffic in the log (raw_wire off?)")
    return write_can_log(path, frames)
