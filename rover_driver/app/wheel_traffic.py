"""A log's wheel setpoints and measured wheel speeds, per wheel, from its CAN traffic.

Where the command link reports its wheels' speeds, the log holds both ends of each wheel's
response in its wire topics: the project's CAN protocol sends ``DriverWheelSetpoint`` and
hears ``RoverWheelFeedback`` (``/can/*``, rad/s at the wheel); ODrive's axes take
``Set_Input_Vel`` and report ``Get_Encoder_Estimates`` (``/odrive/*``, motor turns/s:
turned into wheel rad/s with the recorded ``[link.odrive]`` node ids, directions and gear
ratio, by the link's own conversion). Decoded with the same codecs the links use; a frame
the codec rejects (the link counted it during the run) is left out. Times are the log's
(seconds), the same clock for a wheel's commands and its samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rover_driver.app.can_traffic import recorded_frame
from rover_driver.errors import RecordingError
from rover_driver.links.can import CanIdParams
from rover_driver.links.can_codec import CanFrame, Decoded, FrameKind, RoverCanCodec
from rover_driver.links.odrive import direction_sign, wheel_rad
from rover_driver.links.odrive_codec import Command, OdriveCodec, OdriveMessage
from rover_driver.recording.reader import LogContents

__all__ = ["WHEELS", "WheelTrace", "wheel_traces"]

WHEELS = ("left", "right")


@dataclass(frozen=True)
class WheelTrace:
    """One wheel: the setpoints sent (a zero-order hold from each ``command_t``) and the
    speeds it reported at ``sample_t`` (both rad/s, positive drives forward; times s)."""

    wheel: str
    command_t: np.ndarray
    command: np.ndarray
    sample_t: np.ndarray
    response: np.ndarray


_Sample = tuple[float, str, float]  # (time_s, wheel, rad/s)


def _project_can(
    link: dict[str, Any], wire: list[tuple[float, bool, CanFrame]]
) -> tuple[list[_Sample], list[_Sample]]:
    codec = RoverCanCodec(CanIdParams(**link.get("params", {}).get("ids", {})))
    kinds = {True: FrameKind.WHEEL_FEEDBACK, False: FrameKind.WHEEL_SETPOINT}
    commands: list[_Sample] = []
    samples: list[_Sample] = []
    for t, received, frame in wire:
        decoded = codec.decode(frame, frozenset({kinds[received]}))
        if not isinstance(decoded, Decoded):
            continue
        into = samples if received else commands
        into += [(t, wheel, decoded.signals[wheel.capitalize()]) for wheel in WHEELS]
    return commands, samples


def _odrive(
    link: dict[str, Any], wire: list[tuple[float, bool, CanFrame]]
) -> tuple[list[_Sample], list[_Sample]]:
    params = link.get("params", {})
    codec = OdriveCodec(str(params.get("dbc_version", "0.6.10")))
    gear = float(params.get("gear_ratio", 1.0))
    axes = {
        int(params.get(f"{wheel}_node_id", n)): (
            wheel,
            direction_sign(params.get(f"{wheel}_direction", "forward")),
        )
        for n, wheel in enumerate(WHEELS)
    }
    wanted = {
        True: (Command.GET_ENCODER_ESTIMATES, "Vel_Estimate"),
        False: (Command.SET_INPUT_VEL, "Input_Vel"),
    }
    commands: list[_Sample] = []
    samples: list[_Sample] = []
    for t, received, frame in wire:
        message = codec.decode(frame)
        command, signal = wanted[received]
        if not isinstance(message, OdriveMessage) or message.command != command:
            continue
        if message.node_id not in axes:
            continue
        wheel, sign = axes[message.node_id]
        into = samples if received else commands
        into.append((t, wheel, wheel_rad(message.signals[signal], sign, gear)))
    return commands, samples


_DECODERS = {"can": _project_can, "odrive": _odrive}


def wheel_traces(contents: LogContents) -> list[WheelTrace]:
    """Both wheels' traces of a log read with ``wire=True``; empty when the command link
    reports no wheel speeds (MAVLink) or the log has no wire traffic."""
    link = contents.config().get("link", {})
    kind = str(link.get("kind", "can"))
    decoder = _DECODERS.get(kind)
    if decoder is None:
        return []
    topics = {f"/{kind}/rx": True, f"/{kind}/tx": False}
    wire = []
    for ns, topic, record in contents.wire:
        frame = recorded_frame(record) if topic in topics else None
        if frame is not None:  # (a record that is no frame: left out, as export does)
            wire.append((ns * 1e-9, topics[topic], frame))
    wire.sort(key=lambda item: item[0])
    try:
        commands, samples = decoder(link, wire)
    except (TypeError, ValueError, KeyError) as exc:  # a recorded [link] that is not one
        raise RecordingError(
            f"{contents.path}: the recorded [link] is unreadable: {exc!r}"
        ) from exc
    traces = []
    for wheel in WHEELS:
        c = np.array([(t, v) for t, w, v in commands if w == wheel], dtype=float).reshape(-1, 2)
        s = np.array([(t, v) for t, w, v in samples if w == wheel], dtype=float).reshape(-1, 2)
        if len(c) < 2 or len(s) < 2:
            return []
        keep = np.concatenate([[True], np.diff(s[:, 0]) > 0.0])  # one sample per instant
        traces.append(WheelTrace(wheel, c[:, 0], c[:, 1], s[keep, 0], s[keep, 1]))
    return traces
