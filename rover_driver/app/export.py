"""A log's CAN traffic as a CAN log file for the usual tools (python-can's writers)."""

from __future__ import annotations

from pathlib import Path

from rover_driver.app.can_traffic import RecordedBus, recorded_buses
from rover_driver.links.can_bus import write_can_log
from rover_driver.recording.reader import LogContents


def export_can(contents: LogContents, path: Path) -> tuple[int, list[RecordedBus]]:
    """Every CAN frame the run received and sent (``/can/*``, ``/odrive/*``), in time order,
    with the log's times; each bus of a split run on two buses as its own channel (0, 1,
    in :func:`~rover_driver.app.can_traffic.recorded_buses`' order). How many frames were
    written, and the buses."""
    buses = recorded_buses(contents)
    frames = sorted(
        (
            (ns * 1e-9, frame, received, channel)
            for channel, bus in enumerate(buses)
            for ns, frame, received in bus.frames
        ),
        key=lambda item: item[0],
    )
    return write_can_log(path, frames), buses
