"""``[recording]``: where and how runs are logged (no MCAP import: config loads this)."""

from __future__ import annotations

from dataclasses import dataclass

from rover_driver.params import param

#: chunk compressions the writers offer
COMPRESSIONS = ("zstd", "lz4", "none")
#: the MCAP writers (rover_driver.recording.sinks)
WRITERS = ("mcap", "foxglove-sdk")
#: the log tools refuse a record or inflated chunk larger than this (bytes; their
#: ``--max-record-mib``, :mod:`rover_driver.recording.bounded`): 64 MiB, 64× the chunks the
#: recorder writes and far below a companion computer's memory
DEFAULT_MAX_RECORD_BYTES = 64 * 2**20


@dataclass(frozen=True, slots=True)
class RecordingParams:
    """``[recording]``: where and how runs are logged."""

    enabled: bool = param(True, description="write an MCAP log of every run")
    directory: str = param("logs", description="folder for the logs; relative: from the cwd")
    compression: str = param("zstd", choices=COMPRESSIONS, description="chunk compression")
    writer: str = param(
        WRITERS[0],
        choices=WRITERS,
        description="the MCAP writer: mcap (the Python library) or foxglove-sdk (Rust)",
    )
    queue_size: int = param(
        20_000, ge=100, le=10_000_000, description="items waiting for the writer; more drop"
    )
    flush_interval_s: float = param(
        0.5,
        unit="s",
        gt=0.0,
        le=10.0,
        description="close the open chunk at least this often: what a SIGKILL can lose",
    )
    raw_wire: bool = param(True, description="record every CAN frame / MAVLink message")
