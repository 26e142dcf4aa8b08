"""Reading a run's MCAP log back, also one that was never closed (a killed process).

The whole file is read once, front to back, with mcap's stream reader (the non-seeking
path: it needs no summary section, so a file cut off by SIGKILL reads up to its last
complete chunk), no record or chunk larger than a bound (:mod:`.bounded`: a decompression
bomb is refused before it is inflated). ``closed_cleanly`` says whether the footer was
reached.
"""

from __future__ import annotations

import itertools
import json
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema

from rover_driver.control.cycle import ControlRow
from rover_driver.errors import RecordingError, RecordTooLargeError
from rover_driver.recording import topics
from rover_driver.recording.bounded import records
from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES
from rover_driver.recording.schema import from_json
from rover_driver.tracking import TrackingTrace

_LEVELS = {Log.Level.INFO: "info", Log.Level.WARNING: "warning", Log.Level.ERROR: "error"}


@dataclass
class LogContents:
    path: Path
    closed_cleanly: bool = False
    problem: str = ""  # why the file ended early, if it did
    counts: Counter[str] = field(default_factory=Counter)
    schemas: dict[str, str] = field(default_factory=dict)  # topic → schema name
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    control: list[ControlRow] = field(default_factory=list)
    control_ns: list[int] = field(default_factory=list)
    logs: list[tuple[int, str, str]] = field(default_factory=list)  # (log_time_ns, level, text)
    wire: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)
    last_health: dict[str, Any] = field(default_factory=dict)  # the last /rover/health record
    last_health_ns: int | None = None  # ... and its log time
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def duration_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) * 1e-9

    def config(self) -> dict[str, Any]:
        """The run's config as recorded (plain data, see ``config_as_dict``), with the
        ``[vehicle]`` the run planned with when the vehicle's own limits tightened it."""
        text = self.metadata.get(topics.METADATA_RUN, {}).get("config", "{}")
        data: dict[str, Any] = json.loads(text)
        applied = self.metadata.get(topics.METADATA_VEHICLE, {}).get("vehicle")
        if applied is not None:
            data["vehicle"] = json.loads(applied)
        return data

    def tracking_trace(self) -> TrackingTrace:
        """The tracked periods as a trace (for plots and summaries)."""
        trace = TrackingTrace.from_rows(self.control)
        if trace.t.size == 0:
            raise RecordingError(f"{self.path}: the log has no tracked periods")
        return trace


def read_log(
    path: Path,
    *,
    wire: bool = False,
    progress: Callable[[float], None] | None = None,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
) -> LogContents:
    """Everything the tools need from a log; ``wire`` also collects the raw traffic;
    ``progress`` is told the fraction of the file read now and then. A record or chunk
    larger than ``max_record_bytes`` is refused (:mod:`.bounded`): RecordTooLargeError."""
    contents = LogContents(path)
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open the log: {exc}") from exc
    with stream:
        size = max(path.stat().st_size, 1)
        stored = records(stream, max_record_bytes)
        for count in itertools.count():
            try:
                record = next(stored)
            except StopIteration:
                break
            except RecordTooLargeError as exc:  # refused, not a corrupt file read in part
                raise RecordTooLargeError(f"{path}: {exc}") from exc
            except Exception as exc:  # the decoders on corrupt bytes: mcap's,
                # zstandard's and lz4's own errors, OverflowError, ...: the file's problem
                contents.problem = _problem(exc)
                break
            if progress is not None and count % 5000 == 0:
                progress(min(stream.tell() / size, 1.0))
            try:
                _take_record(contents, record, channels, schemas, wire)
            except (McapError, struct.error, KeyError, ValueError, EOFError, TypeError) as exc:
                contents.problem = _problem(exc)  # a record that decoded into nonsense
                break
    if not contents.counts and not contents.metadata:
        raise RecordingError(f"{path}: not a readable MCAP log ({contents.problem or 'empty'})")
    return contents


def _problem(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _take_record(
    contents: LogContents,
    record: object,
    channels: dict[int, Channel],
    schemas: dict[int, Schema],
    wire: bool,
) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Channel):
        channels[record.id] = record
        schema = schemas.get(record.schema_id)
        contents.schemas[record.topic] = schema.name if schema else ""
    elif isinstance(record, Message):
        _take_message(contents, channels[record.channel_id], record, wire)
    elif isinstance(record, Metadata):
        contents.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, Footer):
        contents.closed_cleanly = True


def _take_message(contents: LogContents, channel: Channel, message: Message, wire: bool) -> None:
    topic = channel.topic
    contents.counts[topic] += 1
    ns = message.log_time
    contents.first_ns = ns if contents.first_ns is None else min(contents.first_ns, ns)
    contents.last_ns = ns if contents.last_ns is None else max(contents.last_ns, ns)
    if topic == topics.CONTROL:
        contents.control.append(from_json(ControlRow, json.loads(message.data)))
        contents.control_ns.append(ns)
    elif topic == topics.HEALTH:
        contents.last_health = json.loads(message.data)
        contents.last_health_ns = ns
    elif topic == topics.LOG:
        entry = Log()
        try:
            entry.ParseFromString(message.data)
        except Exception:  # protobuf's DecodeError: a corrupt entry, skipped
            return
        contents.logs.append((ns, _LEVELS.get(entry.level, "info"), entry.message))
    elif wire and topic.endswith(("/rx", "/tx")):
        contents.wire.append((ns, topic, json.loads(message.data)))
