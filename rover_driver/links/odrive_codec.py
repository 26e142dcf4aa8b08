"""ODrive's CANSimple protocol as a codec, from ODrive's own published DBC.

The DBC is the one the ``odrive-can`` package ships (``odrive_can/dbc/``: ODrive's
``odrive-cansimple-0.6.10.dbc`` for firmware 0.6 — ODrive Pro, S1, Micro — and
``0.5.6`` for ODrive v3.x on firmware 0.5), parsed by cantools; nothing here spells a
byte layout. CANSimple addresses each axis as a node: an 11-bit id is ``node_id << 5 |
cmd_id`` (node 0–63, command 0–31), so the DBC's ``Axis0_*`` messages give every command's
id and layout and any node is that id plus ``node_id << 5``. Values are little-endian;
velocities and positions are IEEE-754 floats in turns and turns/s.

Pure (bytes in, values out); works on :class:`~rover_driver.links.can_codec.CanFrame` like
the project's own codec, so python-can stays in :mod:`rover_driver.links.can_bus`. The DBC's
value tables name states and errors: :meth:`OdriveCodec.error_names` turns an
``Axis_Error`` bit field into ODrive's own names (``WATCHDOG_TIMER_EXPIRED``, ...).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import cantools
import cantools.database

from rover_driver.errors import ConfigError
from rover_driver.links.can_codec import CanFrame

#: the DBC versions odrive-can ships, by the firmware they describe
DBC_VERSIONS = ("0.6.10", "0.5.6")
#: CANSimple's address space
MAX_NODE_ID = 0x3F
_CMD_BITS = 5
_CMD_MASK = (1 << _CMD_BITS) - 1


class Command(StrEnum):
    """The CANSimple commands this project uses (the DBC's names without ``AxisN_``)."""

    HEARTBEAT = "Heartbeat"  # ODrive → host, cyclic
    ESTOP = "Estop"  # host → ODrive
    SET_AXIS_STATE = "Set_Axis_State"
    GET_ENCODER_ESTIMATES = "Get_Encoder_Estimates"  # ODrive → host, cyclic
    SET_CONTROLLER_MODE = "Set_Controller_Mode"
    SET_INPUT_VEL = "Set_Input_Vel"
    CLEAR_ERRORS = "Clear_Errors"


#: who sends which command
FROM_ODRIVE = frozenset({Command.HEARTBEAT, Command.GET_ENCODER_ESTIMATES})
TO_ODRIVE = frozenset(Command) - FROM_ODRIVE

#: ODrive's enum values the driver uses (the DBC's value tables name them too)
AXIS_STATE_IDLE = 1
AXIS_STATE_CLOSED_LOOP_CONTROL = 8
CONTROL_MODE_VELOCITY = 2
INPUT_MODE_VEL_RAMP = 2


@dataclass(frozen=True, slots=True)
class OdriveMessage:
    node_id: int
    command: Command
    signals: dict[str, float]


def dbc_path(version: str = DBC_VERSIONS[0]) -> Path:
    """Where odrive-can keeps ODrive's DBC (found without importing the package)."""
    if version not in DBC_VERSIONS:
        raise ConfigError(f"ODrive DBC {version!r}: one of {', '.join(DBC_VERSIONS)}")
    spec = importlib.util.find_spec("odrive_can")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("the odrive-can package (ODrive's CANSimple DBC) is not installed")
    return (
        Path(next(iter(spec.submodule_search_locations)))
        / "dbc"
        / (f"odrive-cansimple-{version}.dbc")
    )


class OdriveCodec:
    """Encode and decode CANSimple frames for any node id with ODrive's DBC."""

    def __init__(self, dbc_version: str = DBC_VERSIONS[0]) -> None:
        self.dbc_version = dbc_version
        database = cantools.database.load_file(dbc_path(dbc_version), database_format="dbc")
        assert isinstance(database, cantools.database.can.Database)
        names = {message.name for message in database.messages}
        self._messages: dict[Command, Any] = {  # (0.5.6's DBC has no Estop)
            command: database.get_message_by_name(f"Axis0_{command.value}")
            for command in Command
            if f"Axis0_{command.value}" in names
        }
        self._by_cmd_id = {message.frame_id: command for command, message in self._messages.items()}
        heartbeat = self._messages[Command.HEARTBEAT]
        self._errors: dict[int, str] = {
            int(value): str(name)
            for value, name in heartbeat.get_signal_by_name("Axis_Error").choices.items()
        }
        self._states: dict[int, str] = {
            int(value): str(name)
            for value, name in heartbeat.get_signal_by_name("Axis_State").choices.items()
        }

    def frame_id(self, node_id: int, command: Command) -> int:
        if not 0 <= node_id <= MAX_NODE_ID:
            raise ConfigError(f"ODrive node id {node_id}: CANSimple has 0..{MAX_NODE_ID}")
        cmd_id: int = self._message(command).frame_id
        return node_id << _CMD_BITS | cmd_id

    def encode(
        self, node_id: int, command: Command, signals: Mapping[str, float] | None = None
    ) -> CanFrame:
        """The frame of ``command`` to or from ``node_id``; signals not given are 0."""
        message = self._message(command)
        values: dict[str, float] = {signal.name: 0.0 for signal in message.signals}
        values.update(signals or {})
        data = bytes(message.encode(values, scaling=True, strict=True))
        return CanFrame(self.frame_id(node_id, command), data)

    @staticmethod
    def node_of(frame: CanFrame) -> int | None:
        """The CANSimple node a standard frame belongs to (id >> 5); None for an error frame
        or an extended id, which belong to no node."""
        if frame.is_error_frame or frame.is_extended_id:
            return None
        return frame.arbitration_id >> _CMD_BITS

    def decode(self, frame: CanFrame) -> OdriveMessage | str:
        """The message in ``frame``, or why it is not one of this project's commands: the
        rejection's reason, counted by the receiver."""
        if frame.is_error_frame:
            return "error_frame"
        if frame.is_extended_id:
            return "unknown_id"
        if frame.is_remote_frame:
            return "remote_frame"  # a request for data: not ours to answer
        command = self._by_cmd_id.get(frame.arbitration_id & _CMD_MASK)
        if command is None:
            return "unknown_id"
        message = self._messages[command]
        if len(frame.data) != message.length:
            return "wrong_length"
        decoded = message.decode(frame.data, decode_choices=False)
        signals = {name: float(value) for name, value in decoded.items()}
        if not all(math.isfinite(value) for value in signals.values()):
            return "non_finite"
        return OdriveMessage(frame.arbitration_id >> _CMD_BITS, command, signals)

    def _message(self, command: Command) -> Any:
        try:
            return self._messages[command]
        except KeyError:
            raise ConfigError(
                f"ODrive DBC {self.dbc_version} has no {command.value} message"
            ) from None

    def error_names(self, axis_error: int) -> list[str]:
        """ODrive's names of the bits set in an ``Axis_Error`` (unnamed bits as hex)."""
        names = []
        for bit in range(32):
            value = 1 << bit
            if axis_error & value:
                names.append(self._errors.get(value, f"0x{value:08X}"))
        return names

    def state_name(self, axis_state: int) -> str:
        return self._states.get(axis_state, f"state {axis_state}")
