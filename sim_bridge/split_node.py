"""One simulated rover behind two links: its wheels on one, its pose on another.

The driver's split link (``[link] pose_link``) takes the pose from one link and sends the
setpoints to another; :class:`SplitSimNode` is the rover at the far end: the wheels' node
(two ODrive axes, or the project's CAN node) drives the one plant, and the pose node — the
project's CAN pose frames, two ODrive axes' encoder estimates, or a MAVLink autopilot
streaming its estimate — publishes that
plant's pose without moving it (``drives_plant = False``). Both share one lock around the
plant. A runner drives it like any node: :meth:`advance` (the wheels' node moves the plant,
the pose node's clock follows), :meth:`publish_due` (both).

:func:`rover_nodes` makes the nodes a config asks for — one node, or the split pair — for
``sim-bridge`` and for the in-process simulated rover alike.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

from rover_driver.links.can import CanLinkParams
from rover_driver.links.odrive import OdriveLinkParams

from sim_bridge.config import SimulatorParams
from sim_bridge.plant import SimulatedRover

if TYPE_CHECKING:  # each loads its library (python-can, pymavlink) only when used
    from sim_bridge.can_node import CanSimNode
    from sim_bridge.mavlink_node import MavlinkSimVehicle
    from sim_bridge.odrive_node import OdriveSimNode


class SplitSimNode:
    """The rover's wheels on ``wheels`` (it moves the plant) and its pose on ``pose``."""

    def __init__(
        self,
        wheels: CanSimNode | OdriveSimNode,
        pose: CanSimNode | OdriveSimNode | MavlinkSimVehicle,
    ) -> None:
        from sim_bridge.can_node import CanSimNode  # noqa: PLC0415 - (loaded with the nodes)
        from sim_bridge.odrive_node import OdriveSimNode  # noqa: PLC0415

        if pose.rover is not wheels.rover:
            raise ValueError("the wheels and the pose of one rover need one plant")
        self.wheels = wheels
        self.pose = pose
        self.rover = wheels.rover
        #: the pose node is on a CAN bus (polled in lock-step), not a MAVLink vehicle
        self._pose_bus = pose if isinstance(pose, CanSimNode | OdriveSimNode) else None

    @property
    def setpoints_received(self) -> int:
        return self.wheels.setpoints_received

    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool:
        return self.wheels.wait_for_setpoints(count, timeout_s)

    def open(self, poll: bool = False) -> None:
        """Open both; ``poll``: their buses are drained by :meth:`poll` (a MAVLink pose
        node always receives on its own thread)."""
        self.wheels.open(poll=poll)
        try:
            self._open_pose(poll)
        except BaseException:
            self.wheels.close()
            raise

    def _open_pose(self, poll: bool) -> None:
        if self._pose_bus is not None:
            self._pose_bus.open(poll=poll)
        else:
            self.pose.open()

    def close(self) -> None:
        try:
            self.pose.close()
        finally:
            self.wheels.close()

    def __enter__(self) -> SplitSimNode:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poll(self) -> int:
        pose = self._pose_bus.poll() if self._pose_bus is not None else 0
        return self.wheels.poll() + pose

    def advance(self, dt: float) -> None:
        """The wheels' node moves the plant; the pose node's own clock follows it."""
        self.wheels.advance(dt)
        self.pose.advance(dt)

    def publish_due(self, poses: bool = True) -> None:
        """What both nodes have due (``poses=False``: all but the pose, which a lock-step
        run publishes itself once a period; the wheels' encoder estimates are not it)."""
        self.wheels.publish_due()
        if self._pose_bus is not None:
            self._pose_bus.publish_due(poses=poses)
        else:
            self.pose.publish_due()

    def publish_pose(self) -> bool:
        """Send the pose now (lock-step runs)."""
        published = self.pose.publish_pose()
        return published is not False


def rover_nodes(
    sim: SimulatorParams,
    wheels_kind: str,
    wheels_params: CanLinkParams | OdriveLinkParams,
    pose_kind: str = "",
    pose_params: CanLinkParams | OdriveLinkParams | None = None,
    pose_connect: str = "",
) -> CanSimNode | OdriveSimNode | SplitSimNode:
    """The simulated rover of ``sim``: its wheels as ``wheels_kind`` ("can": the project's
    protocol, "odrive": two axes) on ``wheels_params``' bus and, with ``pose_kind``, its
    pose on another link as well ("can": the project's pose frames, "odrive": two axes'
    encoder estimates, each on ``pose_params``' bus; "mavlink": an autopilot's estimate on
    ``pose_connect``)."""
    from sim_bridge.can_node import CanSimNode  # noqa: PLC0415 - loads python-can
    from sim_bridge.odrive_node import OdriveSimNode  # noqa: PLC0415

    rover = SimulatedRover(sim.plant, sim.start_pose())
    lock = threading.RLock() if pose_kind else None
    wheels: CanSimNode | OdriveSimNode
    if wheels_kind == "odrive":
        assert isinstance(wheels_params, OdriveLinkParams)
        wheels = OdriveSimNode(rover, wheels_params, wheels_params, sim.odrive, plant_lock=lock)
    else:
        assert isinstance(wheels_params, CanLinkParams)
        wheels = CanSimNode(rover, wheels_params, sim.can, plant_lock=lock)
    if not pose_kind:
        return wheels
    pose: CanSimNode | OdriveSimNode | MavlinkSimVehicle
    if pose_kind == "mavlink":
        from sim_bridge.mavlink_node import MavlinkSimVehicle  # noqa: PLC0415 - pymavlink

        pose = MavlinkSimVehicle(
            rover, pose_connect, sim.mavlink, drives_plant=False, plant_lock=lock
        )
    elif isinstance(pose_params, OdriveLinkParams):
        pose = OdriveSimNode(
            rover, pose_params, pose_params, sim.odrive, drives_plant=False, plant_lock=lock
        )
    else:
        pose = CanSimNode(rover, pose_params, sim.can, drives_plant=False, plant_lock=lock)
    return SplitSimNode(wheels, pose)
