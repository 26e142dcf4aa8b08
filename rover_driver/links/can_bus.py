"""The python-can edge: a bus opened from ``[link.can]``, frames in and out as
:class:`~rover_driver.links.can_codec.CanFrame`.

The one module of the driver that imports python-can; the CAN link, the simulator's CAN
node and the bus player use it, so ``can.Message`` and python-can's exceptions never
leave it (they become :class:`~rover_driver.errors.LinkError`).

python-can's own configuration (``~/.canrc``, ``/etc/can.conf``, ``CAN_INTERFACE`` /
``CAN_CHANNEL`` / ``CAN_BITRATE``) fills every parameter left empty, so ``virtual``,
``socketcan`` (``vcan0``, ``can0``), ``slcan``, ``pcan``, ... all work.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import can

from rover_driver.errors import ConfigError, HostError, LinkError, UsageError
from rover_driver.links.can_codec import CanFrame

log = logging.getLogger(__name__)


#: what to do when the kernel has no SocketCAN (python-can's socketcan opens an AF_CAN socket)
NO_SOCKETCAN = (
    "this kernel has no SocketCAN (socket(AF_CAN): address family not supported); load it "
    "with `sudo modprobe can_raw` (and `sudo modprobe vcan` for a virtual bus such as vcan0), "
    "or use a bus python-can reaches another way: interface = 'virtual' within one process, "
    "interface = 'remote' across processes (sim-bridge --serve-remote), or an adapter's own "
    "interface (slcan, pcan, ...)"
)


def _frame(msg: can.Message) -> CanFrame:
    return CanFrame(
        arbitration_id=int(msg.arbitration_id),
        data=bytes(msg.data),
        is_extended_id=bool(msg.is_extended_id),
        is_error_frame=bool(msg.is_error_frame),
        is_remote_frame=bool(msg.is_remote_frame),
    )


class BusParams(Protocol):
    """The bus keys a link's parameters share (``[link.can]``, ``[link.odrive]``)."""

    @property
    def interface(self) -> str: ...
    @property
    def channel(self) -> str: ...
    @property
    def bitrate(self) -> int: ...
    @property
    def config_context(self) -> str: ...


def bus_problem(params: BusParams, section: str = "[link.can]") -> str | None:
    """What makes ``params`` a bus python-can cannot open whatever the hardware does, found
    without opening it (``check-config`` and ``run`` ask the same): an empty interface with
    none in python-can's own config, or an interface name it does not know. None: none."""
    interface: str | None = params.interface
    if not interface:
        try:  # python-can 4.6 raises here for "no interface" itself
            interface = can.util.load_config(context=params.config_context or None).get("interface")
        except can.CanInterfaceNotImplementedError:
            interface = None
        if not interface:
            return (
                f"{section} interface is empty and python-can has no interface configured "
                "(~/.canrc, /etc/can.conf or CAN_INTERFACE): name one, e.g. "
                "interface = 'socketcan'"
            )
    if interface not in can.interfaces.VALID_INTERFACES:
        return (
            f"{section} interface {interface!r} is not one python-can knows; it knows: "
            + ", ".join(sorted(can.interfaces.VALID_INTERFACES))
        )
    return None


class CanBus:
    """A python-can bus that sends and receives :class:`CanFrame` s."""

    def __init__(self, params: BusParams) -> None:
        kwargs: dict[str, Any] = {}
        if params.interface:
            kwargs["interface"] = params.interface
        if params.channel:
            kwargs["channel"] = params.channel
        if params.bitrate:
            kwargs["bitrate"] = params.bitrate
        if params.config_context:
            kwargs["config_context"] = params.config_context
        problem = bus_problem(params)
        if problem is not None:
            raise ConfigError(problem)
        try:
            self._bus = can.Bus(**kwargs)
        except OSError as exc:
            if exc.errno == errno.EAFNOSUPPORT:  # socket(AF_CAN): the kernel lacks it
                raise HostError(f"cannot open CAN bus {kwargs}: {NO_SOCKETCAN}") from exc
            raise LinkError(f"cannot open CAN bus {kwargs}: {exc}") from exc
        except (can.CanError, ValueError, ImportError, NotImplementedError) as exc:
            raise LinkError(f"cannot open CAN bus {kwargs}: {exc}") from exc

    @property
    def channel_info(self) -> str:
        return str(self._bus.channel_info)

    def send(self, frame: CanFrame, timeout_s: float) -> None:
        message = can.Message(
            arbitration_id=frame.arbitration_id,
            data=frame.data,
            is_extended_id=frame.is_extended_id,
        )
        try:
            self._bus.send(message, timeout=timeout_s)
        except Exception as exc:  # a plug-in interface raises its own types
            raise LinkError(f"send failed: {_describe(exc)}") from exc

    def receive(self, timeout_s: float) -> CanFrame | None:
        """The next frame, waiting up to ``timeout_s``; None when none came."""
        try:
            msg = self._bus.recv(timeout=timeout_s)
        except Exception as exc:  # (python-can-remote: WebsocketClosed)
            raise LinkError(f"bus error: {_describe(exc)}") from exc
        return None if msg is None else _frame(msg)

    def shutdown(self, timeout_s: float = 2.0) -> None:
        """Shut the bus down, waiting at most ``timeout_s``: a network interface waits for
        its server to acknowledge (python-can-remote waits for ever on a hung server)."""

        def shut() -> None:
            try:
                self._bus.shutdown()
            except Exception as exc:  # closing: report, never raise
                log.warning("CAN bus shutdown: %s", _describe(exc))
                # the interface's own shutdown failed half-way (python-can-remote with its
                # server gone): finish python-can's part, or its __del__ tries again loudly
                with contextlib.suppress(Exception):
                    can.BusABC.shutdown(self._bus)

        thread = threading.Thread(target=shut, name="CAN bus shutdown", daemon=True)
        thread.start()
        thread.join(timeout_s)
        if thread.is_alive():
            log.warning("CAN bus shutdown did not finish within %g s: left behind", timeout_s)


def _describe(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


def write_can_log(path: Path, frames: Iterable[tuple[float, CanFrame, bool, int]]) -> int:
    """Write ``(timestamp_s, frame, received, channel)`` to a CAN log file in the format
    python-can picks from the suffix (``.asc``, ``.blf``, ``.log``, ``.csv``, ``.trc``, ...),
    so ``python -m can.player``, ``cantools decode`` and ``cantools plot`` read it; how many.
    ``channel`` numbers the bus from 0 (BLF and ASC store it 1-based, python-can's readers
    give it back from 0)."""
    count = 0
    try:
        with can.Logger(str(path)) as writer:
            for timestamp_s, frame, received, channel in frames:
                writer.on_message_received(
                    can.Message(
                        timestamp=timestamp_s,
                        arbitration_id=frame.arbitration_id,
                        data=frame.data,
                        is_extended_id=frame.is_extended_id,
                        is_error_frame=frame.is_error_frame,
                        is_remote_frame=frame.is_remote_frame,
                        is_rx=received,
                        channel=channel,
                    )
                )
                count += 1
    except ValueError as exc:  # an unknown suffix
        raise UsageError(f"{path}: python-can cannot write this kind of file: {exc}") from exc
    except OSError as exc:
        raise LinkError(f"{path}: cannot write the CAN log: {exc}") from exc
    return count
