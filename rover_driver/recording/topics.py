"""The topics of a run's MCAP log and the schemas of the JSON ones.

Foxglove well-known protobuf schemas (from ``foxglove-schemas-protobuf``) where Foxglove
has one, so its 3D and Log panels work without set-up; JSON with a JSON Schema where every
field should be plottable in the Plot panel.
"""

from __future__ import annotations

import json

from rover_driver.control.cycle import ControlRow
from rover_driver.links.base import LinkHealth
from rover_driver.recording.schema import json_schema

POSE = "/rover/pose"  # foxglove.PoseInFrame: the measured pose, frame "world"
REFERENCE = "/rover/reference"  # foxglove.PoseInFrame: the reference, heading of its velocity
TF = "/tf"  # foxglove.FrameTransform: world → rover
PATH = "/rover/path"  # foxglove.SceneUpdate: the planned path, once when tracking starts
CONTROL = "/rover/control"  # JSON: every period's inputs, internals and command
HEALTH = "/rover/health"  # JSON: the link's health, once a second
LOG = "/rover/log"  # foxglove.Log: transitions, warnings, the health line

WORLD_FRAME = "world"
ROVER_FRAME = "rover"
METADATA_RUN = "rover-driver"  # version, config source and the config as JSON
METADATA_START = "start_pose"
#: the [vehicle] the run planned with when the vehicle's own limits tightened the config's
METADATA_VEHICLE = "vehicle_limits"

#: the typed record behind each JSON topic (the links' wire topics are added per link kind)
CONTROL_TITLE = "rover_driver.Control"
HEALTH_TITLE = "rover_driver.LinkHealth"


def wire_topic(kind: str, direction: str) -> str:
    """``/<kind>/rx`` or ``/<kind>/tx``: the raw traffic of a link kind (JSON, its typed
    wire record: every frame or message received / sent)."""
    return f"/{kind}/{direction}"


CAN_RX, CAN_TX = wire_topic("can", "rx"), wire_topic("can", "tx")
MAVLINK_RX, MAVLINK_TX = wire_topic("mavlink", "rx"), wire_topic("mavlink", "tx")


def control_schema() -> bytes:
    return json_schema(
        ControlRow,
        CONTROL_TITLE,
        "One control period (SI units; null where the period did not get that far)",
    )


#: what the recorder adds to each LinkHealth record: rejections, items its queue dropped
#: (file and live view alike: both are fed from it), messages handed to the live view
HEALTH_EXTRAS = ("frames_rejected", "recorder_dropped", "live_messages")


def health_schema() -> bytes:
    """LinkHealth's schema, with the recorder's counters."""
    schema = json.loads(json_schema(LinkHealth, HEALTH_TITLE))
    schema["properties"].update({name: {"type": "integer"} for name in HEALTH_EXTRAS})
    return json.dumps(schema).encode()


def wire_schema(record_type: type) -> bytes:
    """The schema of a link's wire record type (its ``schema_title`` names it)."""
    title = getattr(record_type, "schema_title", f"rover_driver.{record_type.__name__}")
    return json_schema(record_type, title)
