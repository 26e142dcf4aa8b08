"""What every link shares: the registry of link kinds, the receive loop, the pose slot,
health and counters.

A link connects the driver to the vehicle. The control loop only ever calls the
non-blocking methods of :class:`LinkBase`: :meth:`~LinkBase.latest_pose` (the newest valid
pose and when it arrived), :meth:`~LinkBase.send` (a setpoint in the link's own command
type: wheel speeds on CAN, a twist on MAVLink), :meth:`~LinkBase.send_status`,
:meth:`~LinkBase.problem` (the transport's health), :meth:`~LinkBase.disobedience` (the
obedience monitor: the vehicle out of GUIDED, disarmed, reporting a fault or e-stop, or
driven by somebody else), :meth:`~LinkBase.health` and :meth:`~LinkBase.close`. Every pose
passes the :class:`~rover_driver.links.pose_gate.PoseGate` (its time anchored to the local
clock) before it reaches the slot.

Shaped like python-can's ``BusABC``: the base class owns the receive loop
(:class:`ReceiveLoop`: on its own thread, or drained by :meth:`LinkBase.poll` in lock-step
runs) and each transport implements only ``_open``, ``_close``, ``_receive`` (take one
frame or message off the wire), ``_handle`` (hand what it means to ``_deliver_pose`` /
``_reject``), ``_send_command`` and ``_send_status``. The simulator's bus nodes reuse the same
:class:`ReceiveLoop`.

Link kinds are a literal registry (:data:`LINK_KINDS`, loaded lazily as python-can's
``BACKENDS``): kind → the module and class of its ``[link.<kind>]`` parameters (cheap to
import: config validation never loads a transport library) and of its link, and which
halves of a split link it can be (:class:`LinkKind`).

A link has a role (:data:`LinkRole`): ``"full"`` (the pose and the setpoints: the vehicle
is one box), or one half of a :class:`~rover_driver.links.split.SplitLink`: ``"pose"``
(only the pose; it sends no setpoint and no driver status, and does not judge the
vehicle's obedience to setpoints it never sent) or ``"wheels"`` (the setpoints; its own
pose, if any, is not used). Either half may share a bus with the other: it hears only its
own ids. What
the service and the assembly layer use of either is :class:`Link`.
"""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar, Generic, Literal, Protocol, Self, TypeVar

from rover_driver.errors import LinkError
from rover_driver.links.pose_gate import REBASED, PoseGate
from rover_driver.throttle import ThrottledLog
from rover_driver.types import DriverState, Pose2D, Twist, VehicleLimit, WheelSpeeds

log = logging.getLogger(__name__)
_throttled = ThrottledLog(log)  # a transport that is gone fails every receive
T = TypeVar("T")

Command = Twist | WheelSpeeds
#: "thread": a receive thread per link; "poll": the caller drains the wire with poll()
ReceiveMode = Literal["thread", "poll"]
#: "full": pose and setpoints; a split link's halves: "pose" (only the pose), "wheels" (the
#: setpoints, beside the pose link)
LinkRole = Literal["full", "pose", "wheels"]
#: how long one blocking receive waits; bounds how long stopping a receive loop takes
RECEIVE_POLL_S = 0.05


@dataclass(frozen=True, slots=True)
class LinkKind:
    """One registry entry: ``module:Class`` of the kind's parameters and of its link, and
    the halves of a split link it can be."""

    params: str
    link: str
    #: it can be the pose source beside another link (``[link] pose_link``)
    pose_only: bool = False
    #: it can take setpoints while the pose comes from another link (motor controllers);
    #: an autopilot that drives on its own estimate cannot
    separate_pose: bool = False


#: the literal registry of link kinds; a new kind is one line here and its two modules
LINK_KINDS: dict[str, LinkKind] = {
    "can": LinkKind(
        "rover_driver.links.can:CanLinkParams",
        "rover_driver.links.can_link:CanLink",
        pose_only=True,
        separate_pose=True,
    ),
    "mavlink": LinkKind(
        "rover_driver.links.mavlink:MavlinkLinkParams",
        "rover_driver.links.mavlink_link:MavlinkLink",
        pose_only=True,
    ),
    "odrive": LinkKind(
        "rover_driver.links.odrive:OdriveLinkParams",
        "rover_driver.links.odrive_link:OdriveLink",
        pose_only=True,
        separate_pose=True,
    ),
}
#: the kinds that can be ``[link] pose_link``, and those that can take setpoints beside it
POSE_LINK_KINDS = tuple(kind for kind, entry in LINK_KINDS.items() if entry.pose_only)
SEPARATE_POSE_KINDS = tuple(kind for kind, entry in LINK_KINDS.items() if entry.separate_pose)


@dataclass(frozen=True, slots=True)
class LinkNeeds:
    """What the service will ask of a link, checked against its protocol at config time."""

    rate_hz: float  # setpoints per second
    max_wheel_speed_radps: float  # the fastest wheel the vehicle limits allow


class LinkParams(Protocol):
    """What each kind's ``[link.<kind>]`` parameter dataclass offers besides its keys."""

    def problems(self, needs: LinkNeeds) -> list[str]:
        """Why this link cannot carry ``needs`` (each names the keys involved); [] if it can."""
        ...

    @property
    def expected_pose_rate_hz(self) -> float | None:
        """The pose rate this config asks the vehicle for, if the link asks for one."""
        ...

    @property
    def in_process_bus(self) -> bool:
        """The bus only reaches this process (python-can's ``virtual``): the in-process
        simulated rover can sit on it, and nothing outside can."""
        ...


@dataclass(frozen=True)
class LinkSetup:
    """What the assembly layer hands every link besides its parameters."""

    clock: Callable[[], float] = time.monotonic
    receive: ReceiveMode = "thread"
    #: the vehicle's wheel limit (None: not given): a link that carries wheel speeds refuses
    #: it when its protocol cannot carry it
    max_wheel_speed_radps: float | None = None
    #: the vehicle's wheel geometry ([vehicle]), for a link that makes its pose from the
    #: wheels (odometry); None: not given
    wheel_radius_m: float | None = None
    track_width_m: float | None = None
    role: LinkRole = "full"


def _load(target: str) -> Any:
    module_name, _, name = target.partition(":")
    return getattr(importlib.import_module(module_name), name)


def _entry(kind: str) -> LinkKind:
    try:
        return LINK_KINDS[kind]
    except KeyError:
        raise LinkError(f"unknown link kind {kind!r}; known: {', '.join(LINK_KINDS)}") from None


def params_class(kind: str) -> type:
    """The ``[link.<kind>]`` parameter dataclass (its module imports no transport library)."""
    cls: type = _load(_entry(kind).params)
    return cls


def link_class(kind: str) -> type[LinkBase]:
    """The link class registered for ``kind`` (imported on first use)."""
    cls: type[LinkBase] = _load(_entry(kind).link)
    return cls


def make_link(kind: str, params: LinkParams, setup: LinkSetup | None = None) -> LinkBase:
    """A link of ``kind`` built from its validated parameter dataclass."""
    return link_class(kind).create(params, setup or LinkSetup())


class ReceiveLoop(Generic[T]):
    """Takes items off a wire with ``receive(timeout_s)`` (None: nothing came) and hands
    each to ``handle``: over and over on a daemon thread (``"thread"``), or until nothing is
    waiting each time :meth:`poll` is called (``"poll"``).

    A :class:`LinkError` that ``receive`` raises goes to ``on_error`` and the thread waits
    one ``timeout_s`` before trying again (a dead bus fails at once on every call: no spin).
    """

    #: at most this many items per poll(), so a flooded bus cannot hold the caller forever
    MAX_PER_POLL = 10_000

    def __init__(
        self,
        receive: Callable[[float], T | None],
        handle: Callable[[T], None],
        on_error: Callable[[LinkError], None],
        *,
        name: str,
        mode: ReceiveMode = "thread",
        timeout_s: float = RECEIVE_POLL_S,
    ) -> None:
        self.mode = mode
        self._receive = receive
        self._handle = handle
        self._on_error = on_error
        self._name = name
        self._timeout_s = timeout_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self.mode != "thread" or self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def poll(self) -> int:
        """Receive everything waiting now (poll mode); how many items."""
        count = 0
        while count < self.MAX_PER_POLL:
            try:
                item = self._receive(0.0)
            except LinkError as exc:
                self._on_error(exc)
                break
            if item is None:
                break
            self._handle(item)
            count += 1
        return count

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                item = self._receive(self._timeout_s)
            except LinkError as exc:
                self._on_error(exc)
                self._stop.wait(self._timeout_s)
                continue
            if item is not None:
                self._handle(item)


@dataclass(frozen=True, slots=True)
class PoseSample:
    """A pose with the local monotonic time (s) at which the link received it, and how much
    later than the link's fastest delivery that was (its timestamp mapped to the local
    clock: :attr:`rover_driver.links.pose_gate.PoseGate.delay_s`)."""

    pose: Pose2D
    received_s: float
    delay_s: float = 0.0

    @property
    def measured_s(self) -> float:
        """The local time the pose would have arrived at with the fastest delivery: its
        measurement time on the local clock, up to the link's constant latency."""
        return self.received_s - self.delay_s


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
    detail: str = ""  # why it is unhealthy: the transport's problem, or the vehicle's
    #: the vehicle does what the driver says (the obedience monitor: mode, armed, faults)
    obeying: bool = True
    #: poses accepted as the start of a re-based stream (see the pose gate)
    rebased: int = 0

    @property
    def frames_rejected(self) -> int:
        return sum(self.rejected.values())


class Link(Protocol):
    """What the service and the assembly layer use of a link: one :class:`LinkBase`, or a
    :class:`~rover_driver.links.split.SplitLink` of a pose source and the link that takes
    the setpoints (see :class:`LinkBase` for each method)."""

    @property
    def kind(self) -> str: ...
    @property
    def command_type(self) -> type: ...
    @property
    def parts(self) -> tuple[LinkBase, ...]:
        """The links on the wire (each with its own wire tap and topic)."""
        ...

    @property
    def pose_part(self) -> LinkBase:
        """The part the pose comes from (its pose gate checks every pose)."""
        ...

    def open(self) -> None: ...
    def interrupt_open(self) -> None: ...
    def close(self) -> None: ...
    def reopen(self) -> None: ...
    def poll(self) -> int: ...
    def latest_pose(self) -> PoseSample | None: ...
    def wait_for_pose(self, newer_than_t: float, timeout_s: float) -> PoseSample: ...
    def wait_for_new_pose(self, newer_than_t: float, until_monotonic_s: float) -> bool: ...
    def send(self, command: Command) -> None: ...
    def send_status(self, state: DriverState) -> None: ...
    def describe(self) -> str: ...
    def report(self) -> list[str]: ...
    def vehicle_limits(self) -> tuple[VehicleLimit, ...]: ...
    def problem(self) -> str: ...
    def disobedience(self) -> str: ...
    def readiness(self) -> str: ...
    def wait_until_ready(self, timeout_s: float) -> None: ...
    def finish(self) -> None: ...
    def health(self) -> LinkHealth: ...
    def __enter__(self) -> Self: ...
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class LinkBase:
    """Thread-safe pose slot, counters, health and the receive loop of every backend."""

    kind: ClassVar[str] = "base"
    command_type: ClassVar[type] = WheelSpeeds
    #: the ``[link.<kind>]`` parameter class this kind is made from
    params_type: ClassVar[type] = object

    @classmethod
    def create(cls, params: LinkParams, setup: LinkSetup) -> Self:
        """The link for ``params``, which must be this kind's ``params_type``."""
        if not isinstance(params, cls.params_type):
            raise LinkError(
                f"a {cls.kind} link needs {cls.params_type.__name__}, not {type(params).__name__}"
            )
        cls.check_setup(setup)
        return cls(params, setup)  # type: ignore[call-arg, arg-type]  # kinds take (params, setup)

    @classmethod
    def check_setup(cls, setup: LinkSetup) -> None:
        """Refuse a set-up this kind cannot work with (LinkError); every set-up by default."""
        del setup

    def __init__(self, setup: LinkSetup | None = None) -> None:
        setup = setup or LinkSetup()
        self._clock = setup.clock
        self.role: LinkRole = setup.role
        self._receiver: ReceiveLoop[Any] = ReceiveLoop(
            self._receive,
            self._handle,
            self._on_receive_error,
            name=f"{self.kind} rx",
            mode=setup.receive,
        )
        self._lock = threading.Lock()
        self._pose_arrived = threading.Condition(self._lock)
        self._latest: PoseSample | None = None
        self._poses_received = 0
        self._frames_received = 0
        self._frames_sent = 0
        self._rejected: Counter[str] = Counter()
        self._rebased = 0
        self._bus_errors = 0
        self._send_errors = 0
        self._failure = ""  # set by a backend while its bus is failing
        self._vehicle_state = "unknown"
        self._vehicle_state_s: float | None = None
        self._is_open = False
        #: called with (direction "rx"/"tx", record) for every frame or message on the wire;
        #: the record is the link's typed wire record (a dataclass; the log's schema is
        #: generated from its type)
        self.wire_tap: Callable[[str, Any], None] | None = None
        #: plausibility checks on poses before they reach the slot (set by the stack)
        self.pose_gate: PoseGate | None = None

    # --- the public, non-blocking surface ----------------------------------------------

    @property
    def parts(self) -> tuple[LinkBase, ...]:
        return (self,)

    @property
    def pose_part(self) -> LinkBase:
        return self

    def open(self) -> None:
        if self._is_open:
            return
        self._open()
        self._is_open = True
        self._receiver.start()

    def interrupt_open(self) -> None:
        """An ``open`` that waits for the vehicle gives up now with a LinkError (a stop
        request: safe from a signal handler). Links whose open does not wait: nothing."""

    def poll(self) -> int:
        """Take every frame or message waiting on the wire now (``receive = "poll"``)."""
        return self._receiver.poll() if self._is_open else 0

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
        if self.role == "pose":
            raise LinkError(f"{self.kind} link is the pose source only: it takes no setpoints")
        if not isinstance(command, self.command_type):
            raise LinkError(
                f"{self.kind} link sends {self.command_type.__name__}, not {type(command).__name__}"
            )
        if not self._is_open:
            raise LinkError(f"{self.kind} link is not open")
        self._send_command(command)

    def send_status(self, state: DriverState) -> None:
        if self._is_open and self.role != "pose":  # (a pose source is not driven)
            self._send_status(state)

    def describe(self) -> str:
        """Where this link goes, in one line (for ``link-check``)."""
        return self.kind

    def report(self) -> list[str]:
        """What the link learned of the vehicle while opening, as lines (``link-check``)."""
        return []

    def vehicle_limits(self) -> tuple[VehicleLimit, ...]:
        """The bounds the vehicle itself puts on what it does with a command, learned while
        opening (ArduPilot's ATC_* parameters); none by default."""
        return ()

    def problem(self) -> str:
        """Why the link (the transport) is unhealthy right now, or "" when it is healthy.

        The cheap form of ``health()`` that the control loop asks every period; a vehicle
        that does not obey is :meth:`disobedience`."""
        failure = self._failure or self._condition(self._clock())
        if failure:
            return failure
        return "" if self._is_open else "not open"

    def disobedience(self) -> str:
        """Why the vehicle is not doing what the driver says right now (out of GUIDED,
        disarmed, a fault or e-stop it reports, someone else driving it), or "" while it
        obeys as far as the link can tell: the obedience monitor."""
        return self._disobedience(self._clock())

    def readiness(self) -> str:
        """What the vehicle still needs before it can be driven ("" when it is ready): a
        booting autopilot's own reason (e.g. "arming refused: ... Need Position
        Estimate"). The service waits for it up to ``[service] ready_timeout_s``."""
        return self._readiness_now()

    def wait_until_ready(self, timeout_s: float) -> None:
        """Block until :meth:`readiness` is "" (for tools and tests; the service waits
        without blocking). LinkError with the vehicle's last reason after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while reason := self.readiness():
            if time.monotonic() >= deadline:
                raise LinkError(f"vehicle not ready within {timeout_s:g} s: {reason}")
            time.sleep(0.05)

    def finish(self) -> None:
        """Leave the vehicle as the end of a run should (MAVLink: ``on_finish``); best
        effort and bounded in time, never raises. Called once, after the last setpoint."""

    def health(self) -> LinkHealth:
        now = self._clock()
        condition = self._condition(now)
        disobedience = self._disobedience(now)
        with self._lock:
            latest = self._latest
            failure = self._failure or condition
            return LinkHealth(
                kind=self.kind,
                is_open=self._is_open,
                healthy=self._is_open and not failure and not disobedience,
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
                detail=failure or disobedience,
                obeying=not disobedience,
                rebased=self._rebased,
            )

    def close(self) -> None:
        if not self._is_open:
            return
        self._is_open = False
        self._receiver.stop()
        self._close()

    def reopen(self) -> None:
        """Close and open again (the service's reconnect); LinkError if opening fails."""
        self.close()
        self.open()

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

    def _deliver_pose(self, pose: Pose2D) -> PoseSample | None:
        """Gate a decoded pose into the slot: the sample it became, or None when the gate
        rejected it (counted)."""
        now = self._clock()
        delay_s = 0.0
        if self.pose_gate is not None:
            reason = self.pose_gate.check(pose, now)
            if reason == REBASED:
                log.warning("%s link: pose stream re-based at t = %.3f s", self.kind, pose.t)
                with self._lock:
                    self._rebased += 1
            elif reason is not None:
                self._reject(reason)
                self._pose_rejected(reason, now)
                return None
            delay_s = self.pose_gate.delay_s
        sample = PoseSample(pose, now, delay_s)
        with self._pose_arrived:
            self._latest = sample
            self._poses_received += 1
            self._pose_arrived.notify_all()
        return sample

    def _pose_rejected(self, reason: str, now: float) -> None:
        """A backend's look at each pose the gate rejected (``reason``, at local ``now``)."""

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

    def _on_receive_error(self, exc: LinkError) -> None:
        self._set_failure(str(exc))
        _throttled.log(logging.WARNING, f"{self.kind} link: {exc}")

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

    def _disobedience(self, now: float) -> str:
        """A backend's reason to think the vehicle does not obey right now; ""."""
        del now
        return ""

    def _readiness_now(self) -> str:
        """A backend's "not ready yet" reason; ""."""
        return ""

    def _open(self) -> None:
        raise NotImplementedError

    def _receive(self, timeout_s: float) -> Any:
        """One frame or message off the wire (waiting up to ``timeout_s``), or None.
        Raises LinkError when the transport fails."""
        raise NotImplementedError

    def _handle(self, item: Any) -> None:
        """Act on one received frame or message."""
        raise NotImplementedError

    def _send_command(self, command: Command) -> None:
        raise NotImplementedError

    def _send_status(self, state: DriverState) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError
