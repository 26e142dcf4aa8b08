"""The protocol every link implements, the base class that owns the shared part, and the
literal registry of link kinds (loaded lazily, as python-can's ``BACKENDS``).

A link connects the driver to the vehicle. The control loop only ever calls the
non-blocking methods below; reception runs on the link's own thread and leaves the latest
valid pose in a slot:

* :meth:`Link.latest_pose` — the newest valid pose and when it arrived (never blocks);
* :meth:`Link.send` — a setpoint in the link's own command type (wheel speeds on CAN,
  a twist on MAVLink);
* :meth:`Link.send_status` — the driver's state, for the vehicle's heartbeat;
* :meth:`Link.health` — counters and ages for logs and the failsafe;
* :meth:`Link.close` — idempotent; also via ``with``.

Backends subclass :class:`LinkBase` and implement ``_open``, ``_send_command``,
``_send_status`` and ``_close``; their receive path calls :meth:`LinkBase._deliver_pose`,
:meth:`LinkBase._reject` and :meth:`LinkBase._count_received`.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar, Protocol, Self

from rover_driver.errors import LinkError
from rover_driver.links.pose_gate import PoseGate
from rover_driver.types import DriverState, Pose2D, Twist, WheelSpeeds

Command = Twist | WheelSpeeds

#: kind → "module:Class", imported only when that kind is opened
LINK_KINDS: dict[str, str] = {
    "can": "rover_driver.links.can:CanLink",
    "mavlink": "rover_driver.links.mavlink:MavlinkLink",
}


@dataclass(frozen=True, slots=True)
class PoseSample:
    """A pose with the local monotonic time (s) at which the link received it."""

    pose: Pose2D
    received_s: float


@dataclass(frozen=True)
class LinkHealth:
    """What a link reports about itself (a snapshot)."""

    kind: str
    is_open: bool
    healthy: bool
    frames_received: int
    frames_sent: int
    rejected: Mapping[str, int]
    poses_received: int
    last_pose_age_s: float | None
    bus_errors: int
    send_errors: int
    vehicle_state: str
    vehicle_status_age_s: float | None
    detail: str = ""

    @property
    def frames_rejected(self) -> int:
        return sum(self.rejected.values())


class Link(Protocol):
    kind: ClassVar[str]
    command_type: ClassVar[type]

    def open(self) -> None: ...
    def latest_pose(self) -> PoseSample | None: ...
    def send(self, command: Command) -> None: ...
    def send_status(self, state: DriverState) -> None: ...
    def health(self) -> LinkHealth: ...
    def problem(self) -> str: ...
    def close(self) -> None: ...


class LinkBase:
    """Thread-safe pose slot, counters and health shared by every backend."""

    kind: ClassVar[str] = "base"
    command_type: ClassVar[type] = WheelSpeeds

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._pose_arrived = threading.Condition(self._lock)
        self._latest: PoseSample | None = None
        self._poses_received = 0
        self._frames_received = 0
        self._frames_sent = 0
        self._rejected: Counter[str] = Counter()
        self._bus_errors = 0
        self._send_errors = 0
        self._failure = ""  # set by a backend while its bus is failing
        self._vehicle_state = "unknown"
        self._vehicle_state_s: float | None = None
        self._is_open = False
        #: called with (direction "rx"/"tx", record) for every frame or message on the wire
        self.wire_tap: Callable[[str, dict[str, Any]], None] | None = None
        #: plausibility checks on poses before they reach the slot (set by the stack)
        self.pose_gate: PoseGate | None = None

    # --- the public, non-blocking surface ----------------------------------------------

    def open(self) -> None:
        if self._is_open:
            return
        self._open()
        self._is_open = True

    def latest_pose(self) -> PoseSample | None:
        with self._lock:
            return self._latest

    def wait_for_pose(self, newer_than_t: float, timeout_s: float) -> PoseSample:
        """Block until a pose measured after ``newer_than_t`` arrives (lock-step runs and
        tests only; the service never blocks). Raises LinkError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._pose_arrived:
            while self._latest is None or not self._latest.pose.t > newer_than_t:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise LinkError(
                        f"{self.kind} link: no pose newer than t = {newer_than_t:.6f} s "
                        f"within {timeout_s:g} s"
                    )
                self._pose_arrived.wait(remaining)
            return self._latest

    def wait_for_new_pose(self, newer_than_t: float, until_monotonic_s: float) -> bool:
        """Wait until a pose measured after ``newer_than_t`` is in the slot, or until the
        monotonic time ``until_monotonic_s``; True if one came (the pose-triggered loop)."""
        with self._pose_arrived:
            while self._latest is None or not self._latest.pose.t > newer_than_t:
                remaining = until_monotonic_s - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._pose_arrived.wait(remaining)
            return True

    def send(self, command: Command) -> None:
        if not isinstance(command, self.command_type):
            raise LinkError(
                f"{self.kind} link sends {self.command_type.__name__}, not {type(command).__name__}"
            )
        if not self._is_open:
            raise LinkError(f"{self.kind} link is not open")
        self._send_command(command)

    def send_status(self, state: DriverState) -> None:
        if self._is_open:
            self._send_status(state)

    def problem(self) -> str:
        """Why the link is unhealthy right now, or "" when it is healthy.

        The cheap form of ``health().healthy`` / ``health().detail`` that the control loop
        asks every period."""
        failure = self._failure or self._condition(self._clock())
        if failure:
            return failure
        return "" if self._is_open else "not open"

    def health(self) -> LinkHealth:
        now = self._clock()
        condition = self._condition(now)
        with self._lock:
            latest = self._latest
            failure = self._failure or condition
            return LinkHealth(
                kind=self.kind,
                is_open=self._is_open,
                healthy=self._is_open and not failure,
                frames_received=self._frames_received,
                frames_sent=self._frames_sent,
                rejected=dict(self._rejected),
                poses_received=self._poses_received,
                last_pose_age_s=None if latest is None else now - latest.received_s,
                bus_errors=self._bus_errors,
                send_errors=self._send_errors,
                vehicle_state=self._vehicle_state,
                vehicle_status_age_s=None
                if self._vehicle_state_s is None
                else now - self._vehicle_state_s,
                detail=failure,
            )

    def close(self) -> None:
        if not self._is_open:
            return
        self._is_open = False
        self._close()

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- for backends -------------------------------------------------------------------

    def _deliver_pose(self, pose: Pose2D) -> None:
        now = self._clock()
        if self.pose_gate is not None:
            reason = self.pose_gate.check(pose, now)
            if reason is not None:
                self._reject(reason)
                return
        with self._pose_arrived:
            self._latest = PoseSample(pose, now)
            self._poses_received += 1
            self._pose_arrived.notify_all()

    def _reject(self, reason: str) -> None:
        with self._lock:
            self._rejected[reason] += 1

    def _count_received(self) -> None:
        with self._lock:
            self._frames_received += 1

    def _count_sent(self, ok: bool) -> None:
        with self._lock:
            if ok:
                self._frames_sent += 1
            else:
                self._send_errors += 1

    def _set_failure(self, detail: str) -> None:
        with self._lock:
            if detail:
                self._bus_errors += 1
            self._failure = detail

    def _set_vehicle_state(self, state: str) -> None:
        now = self._clock()
        with self._lock:
            self._vehicle_state = state
            self._vehicle_state_s = now

    # --- to implement -------------------------------------------------------------------

    def _condition(self, now: float) -> str:
        """A backend's own reason to be unhealthy right now (e.g. heartbeat lost); ""."""
        del now
        return ""

    def _open(self) -> None:
        raise NotImplementedError

    def _send_command(self, command: Command) -> None:
        raise NotImplementedError

    def _send_status(self, state: DriverState) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError


def link_class(kind: str) -> type[LinkBase]:
    """The link class registered for ``kind`` (imported on first use)."""
    try:
        target = LINK_KINDS[kind]
    except KeyError:
        raise LinkError(f"unknown link kind {kind!r}; known: {', '.join(LINK_KINDS)}") from None
    module_name, _, class_name = target.partition(":")
    cls: type[LinkBase] = getattr(importlib.import_module(module_name), class_name)
    return cls


def make_link(kind: str, params: Any, **kwargs: Any) -> LinkBase:
    """A link of ``kind`` built from its validated parameter dataclass."""
    return link_class(kind)(params, **kwargs)
