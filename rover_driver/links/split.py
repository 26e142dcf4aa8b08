"""A link made of two: the pose from one (``[link] pose_link``), the setpoints to the
other (``[link] kind``).

Real rovers rarely get their pose from the box that drives the wheels: the pose comes from
the autopilot's EKF or a localisation system over MAVLink (or from the project's own CAN
pose frames), while the setpoints go to the motor controllers (ODrive on CAN). A
:class:`SplitLink` joins the two behind the one :class:`~rover_driver.links.base.Link`
surface the service drives:

* the pose (:meth:`latest_pose`, the waits, the pose gate) is the pose link's; the wheels'
  own pose (ODrive's odometry), if any, is not used;
* setpoints, the driver's status and the end of the run (:meth:`finish`) go to the
  actuator only; the pose link is opened with ``role = "pose"`` and sends none;
* health is both: :meth:`problem` is the first half that has one (named: "pose link
  (mavlink): vehicle heartbeat lost ..."), so a lost pose stream and a lost ODrive
  heartbeat are both a failsafe; :meth:`disobedience` and :meth:`readiness` likewise;
* a reconnect (:meth:`reopen`) reopens only the half that is unhealthy, so a MAVLink
  reconnect does not restart the ODrive axes (they hold zero meanwhile: the service keeps
  commanding it).

Each half keeps its own wire tap, counters and topic in the log (``/mavlink/rx``,
``/odrive/tx``, ...); :meth:`health` sums the counters and names both kinds
(``"mavlink+odrive"``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from types import TracebackType
from typing import Self

from rover_driver.links.base import Command, LinkBase, LinkHealth, PoseSample
from rover_driver.types import DriverState, VehicleLimit


class SplitLink:
    """The pose from ``pose``, the setpoints to ``actuator`` (two different links)."""

    def __init__(self, pose: LinkBase, actuator: LinkBase) -> None:
        if pose is actuator:
            raise ValueError("a split link needs two different links")
        self.pose = pose
        self.actuator = actuator

    # --- what it is -----------------------------------------------------------------------

    @property
    def kind(self) -> str:
        return f"{self.pose.kind}+{self.actuator.kind}"

    @property
    def command_type(self) -> type:
        return self.actuator.command_type

    @property
    def parts(self) -> tuple[LinkBase, ...]:
        return (self.pose, self.actuator)

    @property
    def pose_part(self) -> LinkBase:
        return self.pose

    def _halves(self) -> tuple[tuple[str, LinkBase], ...]:
        return (
            (f"pose link ({self.pose.kind})", self.pose),
            (f"wheel link ({self.actuator.kind})", self.actuator),
        )

    def describe(self) -> str:
        return "; ".join(f"{name}: {link.describe()}" for name, link in self._halves())

    def report(self) -> list[str]:
        return [f"{name}: {line}" for name, link in self._halves() for line in link.report()]

    def vehicle_limits(self) -> tuple[VehicleLimit, ...]:
        """The actuator's: it is the one that executes the commands."""
        return self.actuator.vehicle_limits()

    # --- opening and closing ---------------------------------------------------------------

    def open(self) -> None:
        """Open the pose link, then the actuator; if the actuator fails, both are closed."""
        self.pose.open()
        try:
            self.actuator.open()
        except BaseException:
            self.pose.close()
            raise

    def interrupt_open(self) -> None:
        self.pose.interrupt_open()
        self.actuator.interrupt_open()

    def close(self) -> None:
        """Close the actuator (after the service's last zero setpoint), then the pose link."""
        try:
            self.actuator.close()
        finally:
            self.pose.close()

    def reopen(self) -> None:
        """Reopen the halves that have a problem (or are closed); the healthy half stays."""
        for _, link in self._halves():
            if link.problem():
                link.reopen()

    def poll(self) -> int:
        return self.pose.poll() + self.actuator.poll()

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

    # --- the pose ----------------------------------------------------------------------------

    def latest_pose(self) -> PoseSample | None:
        return self.pose.latest_pose()

    def wait_for_pose(self, newer_than_t: float, timeout_s: float) -> PoseSample:
        return self.pose.wait_for_pose(newer_than_t, timeout_s)

    def wait_for_new_pose(self, newer_than_t: float, until_monotonic_s: float) -> bool:
        return self.pose.wait_for_new_pose(newer_than_t, until_monotonic_s)

    # --- the setpoints ---------------------------------------------------------------------

    def send(self, command: Command) -> None:
        self.actuator.send(command)

    def send_status(self, state: DriverState) -> None:
        self.actuator.send_status(state)

    def finish(self) -> None:
        self.actuator.finish()

    # --- health ------------------------------------------------------------------------------

    def problem(self) -> str:
        return self._first(lambda link: link.problem())

    def disobedience(self) -> str:
        return self._first(lambda link: link.disobedience())

    def readiness(self) -> str:
        return self._first(lambda link: link.readiness())

    def wait_until_ready(self, timeout_s: float) -> None:
        self.pose.wait_until_ready(timeout_s)
        self.actuator.wait_until_ready(timeout_s)

    def _first(self, ask: Callable[[LinkBase], str]) -> str:
        for name, link in self._halves():
            said = ask(link)
            if said:
                return f"{name}: {said}"
        return ""

    def health(self) -> LinkHealth:
        pose, wheels = self.pose.health(), self.actuator.health()
        rejected = Counter(pose.rejected)
        rejected.update(wheels.rejected)
        detail = "; ".join(
            f"{name}: {health.detail}"
            for (name, _), health in zip(self._halves(), (pose, wheels), strict=True)
            if health.detail
        )
        return LinkHealth(
            kind=self.kind,
            is_open=pose.is_open and wheels.is_open,
            healthy=pose.healthy and wheels.healthy,
            frames_received=pose.frames_received + wheels.frames_received,
            frames_sent=pose.frames_sent + wheels.frames_sent,
            rejected=dict(rejected),
            poses_received=pose.poses_received,
            last_pose_age_s=pose.last_pose_age_s,
            bus_errors=pose.bus_errors + wheels.bus_errors,
            send_errors=pose.send_errors + wheels.send_errors,
            vehicle_state=f"pose: {pose.vehicle_state}; wheels: {wheels.vehicle_state}",
            vehicle_status_age_s=wheels.vehicle_status_age_s,
            detail=detail,
            obeying=pose.obeying and wheels.obeying,
            rebased=pose.rebased,
        )
