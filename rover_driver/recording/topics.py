"""The topics of a run's MCAP log and the schemas of the JSON ones.

Foxglove well-known protobuf schemas (from ``foxglove-schemas-protobuf``) where Foxglove
has one, so its 3D and Log panels work without set-up; JSON with a JSON Schema where every
field should be plottable in the Plot panel.
"""

from __future__ import annotations

import json

POSE = "/rover/pose"  # foxglove.PoseInFrame: the measured pose, frame "world"
REFERENCE = "/rover/reference"  # foxglove.PoseInFrame: the reference, heading of its velocity
TF = "/tf"  # foxglove.FrameTransform: world → rover
PATH = "/rover/path"  # foxglove.SceneUpdate: the planned path, once when tracking starts
CONTROL = "/rover/control"  # JSON: every period's inputs, internals and command
HEALTH = "/rover/health"  # JSON: the link's health, once a second
LOG = "/rover/log"  # foxglove.Log: transitions, warnings, the health line
CAN_RX = "/can/rx"  # JSON: every CAN frame received by the link
CAN_TX = "/can/tx"  # JSON: every CAN frame sent
MAVLINK_RX = "/mavlink/rx"  # JSON: every MAVLink message received
MAVLINK_TX = "/mavlink/tx"  # JSON: every MAVLink message sent

WORLD_FRAME = "world"
ROVER_FRAME = "rover"
METADATA_RUN = "rover-driver"  # version, config source and the config as JSON
METADATA_START = "start_pose"

_NUMBER = {"type": ["number", "null"]}

CONTROL_FIELDS = (
    "t",
    "trajectory_t",
    "pose_t",
    "x",
    "y",
    "theta",
    "pose_age_s",
    "x_ref",
    "y_ref",
    "x_e",
    "y_e",
    "theta_e",
    "theta_d",
    "theta_d_dot",
    "u1",
    "u2",
    "s3",
    "v_desired",
    "omega_desired",
    "v",
    "omega",
    "wheel_left",
    "wheel_right",
)

CONTROL_SCHEMA = json.dumps(
    {
        "title": "rover_driver.Control",
        "description": "One control period (SI units; null where the period did not get that far)",
        "type": "object",
        "properties": {
            **{name: _NUMBER for name in CONTROL_FIELDS},
            "state": {"type": "string"},
            "valid": {"type": ["boolean", "null"]},
            "saturated": {"type": "boolean"},
            "rate_limited": {"type": "boolean"},
        },
    }
).encode()

HEALTH_SCHEMA = json.dumps(
    {
        "title": "rover_driver.LinkHealth",
        "type": "object",
        "properties": {
            "kind": {"type": "string"},
            "healthy": {"type": "boolean"},
            "frames_received": {"type": "integer"},
            "frames_sent": {"type": "integer"},
            "frames_rejected": {"type": "integer"},
            "rejected": {"type": "object"},
            "poses_received": {"type": "integer"},
            "last_pose_age_s": _NUMBER,
            "bus_errors": {"type": "integer"},
            "send_errors": {"type": "integer"},
            "vehicle_state": {"type": "string"},
            "detail": {"type": "string"},
            "recorder_dropped": {"type": "integer"},
        },
    }
).encode()

CAN_FRAME_SCHEMA = json.dumps(
    {
        "title": "rover_driver.CanFrame",
        "type": "object",
        "properties": {
            "id": {"type": "integer"},
            "extended": {"type": "boolean"},
            "error_frame": {"type": "boolean"},
            "remote_frame": {"type": "boolean"},
            "dlc": {"type": "integer"},
            "data": {"type": "string", "description": "payload as hex"},
        },
    }
).encode()

MAVLINK_SCHEMA = json.dumps(
    {
        "title": "rover_driver.MavlinkMessage",
        "type": "object",
        "properties": {
            "msgid": {"type": "integer"},
            "type": {"type": "string"},
            "sysid": {"type": "integer"},
            "compid": {"type": "integer"},
            "bytes": {"type": "string", "description": "the packet as hex"},
        },
    }
).encode()

JSON_SCHEMAS = {
    CONTROL: CONTROL_SCHEMA,
    HEALTH: HEALTH_SCHEMA,
    CAN_RX: CAN_FRAME_SCHEMA,
    CAN_TX: CAN_FRAME_SCHEMA,
    MAVLINK_RX: MAVLINK_SCHEMA,
    MAVLINK_TX: MAVLINK_SCHEMA,
}
