"""What a run's log says, in one row: for ``rover-driver info`` and, over many logs in
parallel on the campaign engine (Dask), ``rover-driver report``.

:func:`outcome` reads a log's failsafes and how the run ended; :func:`summarise` makes the
row — the tracking figures, failsafes, rejections, the link's traffic and pose rate —
from a log path, on whichever worker runs it; :func:`report` runs it over many paths on a
``distributed.Client`` and returns the rows in the paths' order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rover_driver.errors import RecordingError
from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES
from rover_driver.service import ENDING_EVENTS
from rover_driver.tracking import summarize

if TYPE_CHECKING:  # the reader loads mcap: only when a log is read
    from rover_driver.recording.reader import LogContents

#: the columns of a report row, in order
COLUMNS = (
    "log",
    "closed_cleanly",
    "duration_s",
    "link",
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "failsafes",
    "ended",
    "rejected",
    "frames_received",
    "frames_sent",
    "pose_rate_hz",
    "error",
)


def outcome(contents: LogContents) -> tuple[list[str], str]:
    """The run's failsafe transitions, and how it ended: its last transition to FINISHED,
    or an event that ends a run (an emergency stop, the link given up on, a stop while it
    waited for the vehicle) after it."""
    failsafes = [text for _, _, text in contents.logs if "-> FAILSAFE" in text]
    endings = [
        text
        for _, _, text in contents.logs
        if "-> FINISHED" in text or text.startswith(ENDING_EVENTS)
    ]
    return failsafes, endings[-1] if endings else "no end recorded (the run was killed?)"


def summarise(path: str, max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES) -> dict[str, Any]:
    """One log's row (never raises for a bad log: its ``error`` column says why, also for
    a record or chunk larger than ``max_record_bytes``)."""
    from rover_driver.recording.reader import read_log  # noqa: PLC0415 - loads mcap

    row: dict[str, Any] = dict.fromkeys(COLUMNS, "")
    row["log"] = path
    try:
        contents = read_log(Path(path), max_record_bytes=max_record_bytes)
    except RecordingError as exc:
        row["error"] = str(exc)
        return row
    if contents.problem:  # read up to a corrupt or missing part: what it holds is reported
        row["error"] = f"read up to a bad record: {contents.problem}"
    failsafes, ended = outcome(contents)
    health = contents.last_health
    duration_s = contents.duration_s
    row.update(
        closed_cleanly=contents.closed_cleanly,
        duration_s=round(duration_s, 3),
        link=health.get("kind", ""),
        failsafes=len(failsafes),
        ended=ended,
        rejected=sum(int(v) for v in health.get("rejected", {}).values()),
        frames_received=health.get("frames_received", ""),
        frames_sent=health.get("frames_sent", ""),
        pose_rate_hz=round(health["poses_received"] / duration_s, 2)
        if duration_s > 0 and "poses_received" in health
        else "",
    )
    try:
        summary = summarize(contents.tracking_trace())
    except RecordingError as exc:
        row["error"] = str(exc)
        return row
    row.update(
        rms_error_m=summary.rms_error_m,
        max_error_m=summary.max_error_m,
        final_error_m=summary.final_error_m,
    )
    return row


def report(
    paths: Sequence[str], client: Any, max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES
) -> list[dict[str, Any]]:
    """Every log's row, read in parallel on ``client``'s workers, in the paths' order."""
    futures = client.map(
        summarise, list(paths), max_record_bytes=max_record_bytes, retries=1, pure=False
    )
    rows: list[dict[str, Any]] = client.gather(futures)
    return rows


def finite(value: object) -> bool:
    """A number that can be plotted."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
