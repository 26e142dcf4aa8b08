"""The MCAP recorder: one file per run, written on its own thread.

The service hands every period, event and wire frame to :class:`McapRecorder` through a
bounded queue (``put_nowait``: a full queue drops the item and counts it, it never blocks
the loop). The writer thread turns them into messages (topics in
:mod:`rover_driver.recording.topics`), registers each schema and channel on first use (as
``mcap-protobuf-support`` does; protobuf schemas are registered with its
``register_schema``), and closes the open chunk at least every ``flush_interval_s`` so a
killed process loses at most that much. A clean close writes the chunk index and
statistics. Chunks are zstd (or lz4) compressed.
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
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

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
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from rover_driver import __version__
from rover_driver.errors import RecordingError
from rover_driver.links.base import LinkHealth
from rover_driver.params import param
from rover_driver.recording import topics
from rover_driver.service import Period
from rover_driver.types import Pose2D

log = logging.getLogger(__name__)

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_LOG_LEVELS = {"info": Log.Level.INFO, "warning": Log.Level.WARNING, "error": Log.Level.ERROR}


@dataclass(frozen=True, slots=True)
class RecordingParams:
    """``[recording]``: where and how runs are logged."""

    enabled: bool = param(True, description="write an MCAP log of every run")
    directory: str = param("logs", description="folder for the logs; relative: from the cwd")
    compression: str = param("zstd", choices=tuple(_COMPRESSION), description="chunk compression")
    queue_size: int = param(
        20_000, ge=100, le=10_000_000, description="items waiting for the writer; more drop"
    )
    flush_interval_s: float = param(
        1.0, unit="s", gt=0.0, le=10.0, description="close the open chunk at least this often"
    )
    raw_wire: bool = param(True, description="record every CAN frame / MAVLink message")


def log_file_name(start: datetime) -> str:
    """``rover-YYYYmmddTHHMMSS.ffffffZ.mcap`` for a UTC start time."""
    return f"rover-{start.strftime('%Y%m%dT%H%M%S.%fZ')}.mcap"


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _yaw_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def _number(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


class McapRecorder:
    """Implements the service's ``Recorder``; also takes wire frames from the links."""

    def __init__(
        self,
        path: Path,
        params: RecordingParams,
        *,
        clock: Callable[[], float],
        config: dict[str, Any] | None = None,
        source: str = "",
    ) -> None:
        self.path = path
        self.params = params
        self._clock = clock
        self._clock_start_s = clock()
        self._wall_start_ns = time.time_ns()
        self.dropped = 0
        self.written = 0
        self.error = ""
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue(params.queue_size)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = path.open("wb")
        except OSError as exc:
            raise RecordingError(f"{path}: cannot create the log: {exc}") from exc
        self._writer = Writer(self._file, compression=_COMPRESSION[params.compression])
        self._writer.start(profile="", library=f"rover-driver {__version__}")
        self._writer.add_metadata(
            topics.METADATA_RUN,
            {
                "version": __version__,
                "source": source,
                "config": json.dumps(config or {}, default=str, sort_keys=True),
                "started_utc": datetime.now(UTC).isoformat(),
            },
        )
        self._channels: dict[str, int] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap recorder", daemon=True)
        self._thread.start()

    # --- the service's Recorder protocol (called from the control loop) -----------------

    def record(self, period: Period) -> None:
        self._put(("period", self._now_ns(), period))

    def event(self, now_s: float, text: str, level: str = "info") -> None:
        self._put(("log", self._ns(now_s), level, text))

    def plan(self, now_s: float, start: Pose2D, points: list[tuple[float, float]]) -> None:
        self._put(("plan", self._ns(now_s), start, points))

    def health(self, now_s: float, health: LinkHealth) -> None:
        self._put(("health", self._ns(now_s), health))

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

    def wire(self, topic: str, record: dict[str, Any]) -> None:
        if self.params.raw_wire:
            self._put(("wire", self._now_ns(), topic, record))

    # --- internals ----------------------------------------------------------------------

    def _ns(self, clock_s: float) -> int:
        return self._wall_start_ns + round((clock_s - self._clock_start_s) * 1e9)

    def _now_ns(self) -> int:
        return self._ns(self._clock())

    def _put(self, item: tuple[Any, ...]) -> None:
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
                    item = ()
                if item is None:
                    break
                if item:
                    self._write(item)
                if time.monotonic() - last_flush >= self.params.flush_interval_s:
                    self._writer.flush()
                    last_flush = time.monotonic()
            self._writer.finish()
        except (OSError, ValueError) as exc:
            self.error = f"{self.path}: writing the log failed: {exc}"
            log.error("%s; the run goes on without recording", self.error)
        finally:
            try:
                self._file.close()
            except OSError as exc:
                self.error = self.error or f"{self.path}: closing the log failed: {exc}"

    def _channel(self, topic: str, message: Any = None) -> int:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        if message is not None:
            schema = register_schema(self._writer, type(message))
            channel = self._writer.register_channel(topic, "protobuf", schema)
        else:
            schema = self._writer.register_schema(
                name=json.loads(topics.JSON_SCHEMAS[topic])["title"],
                encoding="jsonschema",
                data=topics.JSON_SCHEMAS[topic],
            )
            channel = self._writer.register_channel(topic, "json", schema)
        self._channels[topic] = channel
        return channel

    def _add(self, topic: str, log_ns: int, message: Any = None, data: bytes = b"") -> None:
        channel = self._channel(topic, message)
        payload = message.SerializeToString() if message is not None else data
        self._writer.add_message(channel, log_time=log_ns, data=payload, publish_time=log_ns)
        self.written += 1

    def _json(self, topic: str, log_ns: int, record: dict[str, Any]) -> None:
        self._add(topic, log_ns, data=json.dumps(record, separators=(",", ":")).encode())

    def _write(self, item: tuple[Any, ...]) -> None:
        kind, log_ns = item[0], item[1]
        if kind == "period":
            self._write_period(log_ns, item[2])
        elif kind == "log":
            level, text = item[2], item[3]
            message = Log(
                timestamp=_stamp(log_ns),
                level=_LOG_LEVELS.get(level, Log.Level.INFO),
                message=text,
                name="rover_driver",
            )
            self._add(topics.LOG, log_ns, message)
        elif kind == "plan":
            self._write_plan(log_ns, item[2], item[3])
        elif kind == "health":
            health: LinkHealth = item[2]
            record = {
                **dataclasses.asdict(health),
                "frames_rejected": health.frames_rejected,
                "recorder_dropped": self.dropped,
            }
            self._json(topics.HEALTH, log_ns, record)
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
        elif kind == "wire":
            self._json(item[2], log_ns, item[3])

    def _write_period(self, log_ns: int, p: Period) -> None:
        pose, ref, out, cmd = p.pose, p.reference, p.output, p.command
        row: dict[str, Any] = {
            "t": _number(p.now_s - self._clock_start_s),
            "state": p.state.name,
            "trajectory_t": _number(p.trajectory_t),
            "pose_t": None if pose is None else _number(pose.t),
            "x": None if pose is None else _number(pose.x),
            "y": None if pose is None else _number(pose.y),
            "theta": None if pose is None else _number(pose.theta),
            "pose_age_s": _number(p.pose_age_s),
            "x_ref": None if ref is None else _number(ref.x),
            "y_ref": None if ref is None else _number(ref.y),
            "v": cmd.v,
            "omega": cmd.omega,
            "wheel_left": cmd.left,
            "wheel_right": cmd.right,
            "saturated": cmd.saturated,
            "rate_limited": cmd.rate_limited,
            "valid": None if out is None else out.valid,
        }
        for name in ("x_e", "y_e", "theta_e", "theta_d", "theta_d_dot", "u1", "u2", "s3"):
            row[name] = None if out is None else _number(getattr(out, name))
        row["v_desired"] = None if out is None else _number(out.v)
        row["omega_desired"] = None if out is None else _number(out.omega)
        if ref is not None:
            row.update(vx_ref=ref.vx, vy_ref=ref.vy, ax_ref=ref.ax, ay_ref=ref.ay)
        self._json(topics.CONTROL, log_ns, row)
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

    def _write_plan(self, log_ns: int, start: Pose2D, points: list[tuple[float, float]]) -> None:
        self._writer.add_metadata(
            topics.METADATA_START,
            {
                "t": repr(start.t),
                "x": repr(start.x),
                "y": repr(start.y),
                "theta": repr(start.theta),
            },
        )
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
