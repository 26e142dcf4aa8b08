"""The MCAP recorder: one file per run, written on its own thread.

The service hands every period (its :class:`~rover_driver.control.cycle.ControlRow`),
event and wire record to :class:`McapRecorder` through a bounded queue (``put_nowait``: a
full queue drops the item and counts it, it never blocks the loop). Each queued item is a
small typed record; the writer thread dispatches on its type, turns it into messages
(topics in :mod:`rover_driver.recording.topics`, JSON schemas generated from the record
types by :mod:`rover_driver.recording.schema`), registers each schema once and each channel
on first use (as ``mcap-protobuf-support`` does; protobuf schemas with its
``register_schema``), numbers each channel's messages, and closes the open chunk at least
every ``flush_interval_s`` so a killed process loses at most that much. A clean close
writes the chunk index and statistics. Chunks are zstd (or lz4) compressed.

Each message is built once and goes to every sink: the file (unless ``path`` is None) and a
:class:`~rover_driver.recording.live.LiveView` (``live``), which gets the same topic,
schema and payload on the same thread.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.schema import build_file_descriptor_set

from rover_driver import __version__
from rover_driver.control.cycle import ControlRow
from rover_driver.control.kinematics import VehicleParams
from rover_driver.links.base import LinkHealth
from rover_driver.recording import topics
from rover_driver.recording.params import RecordingParams
from rover_driver.recording.schema import as_json
from rover_driver.recording.sinks import FileSink, Schema, open_file_sink
from rover_driver.types import Pose2D

log = logging.getLogger(__name__)

_LOG_LEVELS = {"info": Log.Level.INFO, "warning": Log.Level.WARNING, "error": Log.Level.ERROR}


#: the topics every run records, and the protobuf message type of each (None: JSON, its
#: schema generated from the record type)
RUN_TOPICS: dict[str, type | None] = {
    topics.LOG: Log,
    topics.CONTROL: None,
    topics.HEALTH: None,
    topics.POSE: PoseInFrame,
    topics.TF: FrameTransform,
    topics.REFERENCE: PoseInFrame,
    topics.PATH: SceneUpdate,
}


def protobuf_schema(message_type: type) -> tuple[Schema, str]:
    """(schema name, encoding, data) and the message encoding of a protobuf topic: the
    message's file descriptor set, as ``mcap-protobuf-support`` registers it."""
    descriptor = build_file_descriptor_set(message_type).SerializeToString()
    return (message_type.DESCRIPTOR.full_name, "protobuf", descriptor), "protobuf"  # type: ignore[attr-defined]


def json_schema(data: bytes) -> tuple[Schema, str]:
    """The same for a JSON topic, from its JSON Schema."""
    return (json.loads(data)["title"], "jsonschema", data), "json"


def run_topic_schemas() -> dict[str, tuple[Schema, str]]:
    """The schema of every topic in ``RUN_TOPICS``, as the recorder writes it: what a live
    view declares before it serves (:class:`~rover_driver.recording.live.LiveView`)."""
    fixed = {topics.CONTROL: topics.control_schema(), topics.HEALTH: topics.health_schema()}
    return {
        topic: protobuf_schema(kind) if kind is not None else json_schema(fixed[topic])
        for topic, kind in RUN_TOPICS.items()
    }


def log_file_name(start: datetime) -> str:
    """``rover-YYYYmmddTHHMMSS.ffffffZ.mcap`` for a UTC start time."""
    return f"rover-{start.strftime('%Y%m%dT%H%M%S.%fZ')}.mcap"


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _yaw_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


# --- what the queue carries: one typed record per kind of item --------------------------


class _Period(NamedTuple):
    log_ns: int
    row: ControlRow


class _Event(NamedTuple):
    log_ns: int
    level: str
    text: str


class _Plan(NamedTuple):
    log_ns: int
    start: Pose2D
    points: list[tuple[float, float]]


class _Health(NamedTuple):
    log_ns: int
    health: LinkHealth


class _Wire(NamedTuple):
    log_ns: int
    topic: str
    record: Any  # a link's wire record (NamedTuple)


class _Metadata(NamedTuple):
    name: str
    values: dict[str, str]


_Item = _Period | _Event | _Plan | _Health | _Wire | _Metadata


class McapRecorder:
    """Implements the service's ``Recorder``; also takes wire frames from the links. Writes
    the MCAP file at ``path`` (None: no file) and feeds ``live`` (a live view), if any."""

    def __init__(
        self,
        path: Path | None,
        params: RecordingParams,
        *,
        clock: Callable[[], float],
        config: dict[str, Any] | None = None,
        source: str = "",
        live: Any = None,
    ) -> None:
        self.path = path
        self.live = live
        self.params = params
        self._clock = clock
        self._clock_start_s = clock()
        self._wall_start_ns = time.time_ns()
        self.dropped = 0
        self.written = 0
        self.error = ""
        self._queue: queue.Queue[_Item | None] = queue.Queue(params.queue_size)
        self._file: FileSink | None = None
        self._topic_schemas: dict[str, tuple[Schema, str]] = {}
        self._write_item = {
            _Period: self._write_period,
            _Event: self._write_event,
            _Plan: self._write_plan,
            _Health: self._write_health,
            _Wire: self._write_wire,
            _Metadata: self._write_metadata,
        }
        if path is not None:
            self._file = open_file_sink(
                params.writer, path, params.compression, f"rover-driver {__version__}"
            )  # RecordingError when it cannot be created
            self._file.metadata(
                topics.METADATA_RUN,
                {
                    "version": __version__,
                    "source": source,
                    "config": json.dumps(config or {}, default=str, sort_keys=True),
                    "started_utc": datetime.now(UTC).isoformat(),
                },
            )
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap recorder", daemon=True)
        self._thread.start()

    # --- the service's Recorder protocol (called from the control loop) -----------------

    def record(self, row: ControlRow) -> None:
        self._put(_Period(self._now_ns(), row))

    def event(self, now_s: float, text: str, level: str = "info") -> None:
        self._put(_Event(self._ns(now_s), level, text))

    def vehicle(self, vehicle: VehicleParams) -> None:
        """The ``[vehicle]`` the run plans with, when the vehicle's own limits tightened the
        config's: the log's config reads as this, so a replay plans with the same."""
        values = {"vehicle": json.dumps(dataclasses.asdict(vehicle), sort_keys=True)}
        self._put(_Metadata(topics.METADATA_VEHICLE, values))

    def plan(self, now_s: float, start: Pose2D, points: list[tuple[float, float]]) -> None:
        self._put(_Plan(self._ns(now_s), start, points))

    def health(self, now_s: float, health: LinkHealth) -> None:
        self._put(_Health(self._ns(now_s), health))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._thread.is_alive():  # a writer that failed has stopped taking items
            try:
                self._queue.put(None, timeout=30.0)
            except queue.Full:
                self.error = self.error or f"{self.path}: the writer is stuck; log not closed"
        self._thread.join(timeout=30.0)
        if self.dropped:
            log.warning("recorder dropped %d items (queue full)", self.dropped)

    # --- links' wire taps (any thread) ---------------------------------------------------

    def wire(self, topic: str, record: Any) -> None:
        """A link's typed wire record (``/<kind>/rx`` or ``/<kind>/tx``)."""
        if self.params.raw_wire:
            self._put(_Wire(self._now_ns(), topic, record))

    # --- internals ----------------------------------------------------------------------

    def _ns(self, clock_s: float) -> int:
        return self._wall_start_ns + round((clock_s - self._clock_start_s) * 1e9)

    def _now_ns(self) -> int:
        return self._ns(self._clock())

    def _put(self, item: _Item) -> None:
        if self._closed or self.error:
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        last_flush = time.monotonic()
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self.params.flush_interval_s)
                except queue.Empty:
                    item = ()  # type: ignore[assignment]
                if item is None:
                    break
                if item:
                    self._write_item[type(item)](item)  # type: ignore[operator]
                if time.monotonic() - last_flush >= self.params.flush_interval_s:
                    if self._file is not None:
                        self._file.flush()
                    last_flush = time.monotonic()
            if self._file is not None:
                self._file.finish()
                self._file = None
        except Exception as exc:
            self.error = f"{self.path}: writing the log failed: {type(exc).__name__}: {exc}"
            log.error("%s; the run goes on without recording", self.error)
        finally:
            if self._file is not None:
                try:
                    self._file.abandon()
                except Exception as exc:
                    self.error = self.error or f"{self.path}: closing the log failed: {exc}"

    def _json_schema(self, topic: str, record: Any) -> bytes:
        if topic == topics.CONTROL:
            return topics.control_schema()
        if topic == topics.HEALTH:
            return topics.health_schema()
        return topics.wire_schema(type(record))

    def _topic_schema(self, topic: str, message: Any, record: Any) -> tuple[Schema, str]:
        """(schema name, schema encoding, schema data) and the message encoding of a topic:
        a protobuf message's file descriptor set (as ``mcap-protobuf-support`` registers
        it), or the JSON schema generated from the record type."""
        known = self._topic_schemas.get(topic)
        if known is None:
            if message is not None:
                known = protobuf_schema(type(message))
            else:
                known = json_schema(self._json_schema(topic, record))
            self._topic_schemas[topic] = known
        return known

    def _add(
        self, topic: str, log_ns: int, message: Any = None, data: bytes = b"", record: Any = None
    ) -> None:
        payload = message.SerializeToString() if message is not None else data
        schema, encoding = self._topic_schema(topic, message, record)
        if self._file is not None:
            self._file.add(topic, schema, encoding, payload, log_ns)
        if self.live is not None:
            try:
                self.live.add(topic, schema, encoding, payload, log_ns)
            except Exception as exc:  # the live view must never end the recording
                log.warning("live view dropped: %s", exc)
                self.live = None
        self.written += 1

    def _json(self, topic: str, log_ns: int, record: Any, data: bytes | None = None) -> None:
        self._add(topic, log_ns, data=as_json(record) if data is None else data, record=record)

    def _write_metadata(self, item: _Metadata) -> None:
        if self._file is not None:
            self._file.metadata(item.name, item.values)

    def _write_event(self, item: _Event) -> None:
        message = Log(
            timestamp=_stamp(item.log_ns),
            level=_LOG_LEVELS.get(item.level, Log.Level.INFO),
            message=item.text,
            name="rover_driver",
        )
        self._add(topics.LOG, item.log_ns, message)

    def _write_health(self, item: _Health) -> None:
        health, log_ns = item.health, item.log_ns
        record = json.loads(as_json(health))
        live_messages = 0 if self.live is None else int(self.live.sent)
        record.update(
            frames_rejected=health.frames_rejected,
            recorder_dropped=self.dropped,
            live_messages=live_messages,
        )
        self._json(topics.HEALTH, log_ns, health, json.dumps(record).encode())
        text = (
            f"{health.kind} {'healthy' if health.healthy else 'UNHEALTHY'}: "
            f"{health.frames_received} in, {health.frames_sent} out, "
            f"{health.frames_rejected} rejected, vehicle {health.vehicle_state}"
            + (f", {health.detail}" if health.detail else "")
        )
        level = Log.Level.INFO if health.healthy else Log.Level.WARNING
        self._add(
            topics.LOG,
            log_ns,
            Log(timestamp=_stamp(log_ns), level=level, message=text, name="health"),
        )

    def _write_wire(self, item: _Wire) -> None:
        self._json(item.topic, item.log_ns, item.record)

    def _write_period(self, item: _Period) -> None:
        log_ns, row = item.log_ns, item.row
        self._json(topics.CONTROL, log_ns, row)
        pose, ref = row.pose, row.reference
        stamp = _stamp(log_ns)
        if pose is not None and pose.is_finite():
            orientation = _yaw_quaternion(pose.theta)
            position = Vector3(x=pose.x, y=pose.y, z=0.0)
            self._add(
                topics.POSE,
                log_ns,
                PoseInFrame(
                    timestamp=stamp,
                    frame_id=topics.WORLD_FRAME,
                    pose=Pose(position=position, orientation=orientation),
                ),
            )
            self._add(
                topics.TF,
                log_ns,
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=topics.WORLD_FRAME,
                    child_frame_id=topics.ROVER_FRAME,
                    translation=position,
                    rotation=orientation,
                ),
            )
        if ref is not None:
            heading = math.atan2(ref.vy, ref.vx) if (ref.vx or ref.vy) else 0.0
            self._add(
                topics.REFERENCE,
                log_ns,
                PoseInFrame(
                    timestamp=stamp,
                    frame_id=topics.WORLD_FRAME,
                    pose=Pose(
                        position=Vector3(x=ref.x, y=ref.y, z=0.0),
                        orientation=_yaw_quaternion(heading),
                    ),
                ),
            )

    def _write_plan(self, item: _Plan) -> None:
        log_ns, start, points = item.log_ns, item.start, item.points
        if self._file is not None:
            self._add_start_metadata(start)
        line = LinePrimitive(
            type=LinePrimitive.Type.LINE_STRIP,
            thickness=0.03,
            scale_invariant=False,
            points=[Point3(x=x, y=y, z=0.0) for x, y in points],
            color=Color(r=1.0, g=0.3, b=0.2, a=1.0),
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_yaw_quaternion(0.0)),
        )
        entity = SceneEntity(
            timestamp=_stamp(log_ns), frame_id=topics.WORLD_FRAME, id="path", lines=[line]
        )
        self._add(topics.PATH, log_ns, SceneUpdate(entities=[entity]))

    def _add_start_metadata(self, start: Pose2D) -> None:
        assert self._file is not None
        self._file.metadata(
            topics.METADATA_START,
            {
                "t": repr(start.t),
                "x": repr(start.x),
                "y": repr(start.y),
                "theta": repr(start.theta),
            },
        )
