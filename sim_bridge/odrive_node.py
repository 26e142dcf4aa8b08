"""The simulated rover's wheels as two ODrive axes on a CAN bus (CANSimple, ODrive's DBC).

Each axis is a node with ODrive's state machine as the driver meets it:

* ``Set_Axis_State``: ``CLOSED_LOOP_CONTROL`` is entered only without an active error (as
  ODrive refuses to arm then); ``IDLE`` lets the wheel coast (here: its target is zero);
* ``Set_Controller_Mode``: the velocity setpoint is followed only in ``VELOCITY_CONTROL``;
  with ``VEL_RAMP`` input it is approached at ``vel_ramp_rate_turns_s2``, with
  ``PASSTHROUGH`` at once; ``Set_Input_Vel`` (turns/s at the motor) is clamped to
  ``vel_limit_turns_per_s``;
* ``Clear_Errors`` clears the errors; ``Estop`` sets ``ESTOP_REQUESTED`` and goes IDLE;
* the watchdog (``watchdog_timeout_s`` > 0): every message to the axis feeds it, as
  ODrive's CANSimple handler does; starving it in closed loop sets
  ``WATCHDOG_TIMER_EXPIRED`` and goes IDLE;
* it sends its ``Heartbeat`` (error, state) and ``Get_Encoder_Estimates`` (position in
  turns, velocity in turns/s, at the motor) at ODrive's default rates.

The plant is the same :class:`~sim_bridge.plant.SimulatedRover` as the other nodes', its
wheels' encoders are its wheel angles; motor turns = wheel turns × ``gear_ratio`` × the
axis's direction sign (``[link.odrive]``, so both ends agree). Time is the simulation's
(``rover.state.t``); a runner drives it in real time or in lock-step.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter
from dataclasses import dataclass

from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_bus import BusParams
from rover_driver.links.can_codec import CanFrame
from rover_driver.links.odrive import OdriveLinkParams, direction_sign, motor_turns, wheel_rad
from rover_driver.links.odrive_codec import (
    AXIS_STATE_CLOSED_LOOP_CONTROL,
    AXIS_STATE_IDLE,
    CONTROL_MODE_VELOCITY,
    INPUT_MODE_VEL_RAMP,
    TO_ODRIVE,
    Command,
    OdriveCodec,
)
from rover_driver.types import WheelSpeeds

from sim_bridge.bus_node import BusNode
from sim_bridge.config import OdriveNodeParams
from sim_bridge.plant import SimulatedRover

log = logging.getLogger(__name__)

#: ODrive's Axis_Error bits (the DBC's value table names them)
WATCHDOG_TIMER_EXPIRED = 0x0100_0000
ESTOP_REQUESTED = 0x0200_0000


@dataclass
class SimAxis:
    """One simulated ODrive axis (motor side: turns, turns/s)."""

    node_id: int
    sign: float
    state: int = AXIS_STATE_IDLE
    error: int = 0
    control_mode: int = 3  # ODrive's default: position control
    input_mode: int = 1  # passthrough
    input_vel: float = 0.0  # the setpoint (turns/s)
    vel_setpoint: float = 0.0  # after the ramp
    fed_s: float = 0.0  # the watchdog's last feed (simulation time)
    #: a reply to Set_Axis_State CLOSED_LOOP_CONTROL that tests may force (an error to set)
    refuse_closed_loop: int = 0
    #: added to Pos_Estimate (turns): an encoder jump (an axis reboot, an index search)
    position_offset_turns: float = 0.0


class OdriveSimNode(BusNode):
    label = "sim ODrive node"

    def __init__(
        self,
        rover: SimulatedRover,
        bus_params: BusParams | None = None,
        axes: OdriveLinkParams | None = None,
        params: OdriveNodeParams | None = None,
        *,
        drives_plant: bool = True,
        plant_lock: threading.RLock | None = None,
    ) -> None:
        super().__init__(bus_params or CanLinkParams())
        self.rover = rover
        #: False: only the rover's pose source (its encoders, while another node drives the
        #: wheels): the plant is left to that node
        self.drives_plant = drives_plant
        self.axes_params = a = axes or OdriveLinkParams()
        self.params = params or OdriveNodeParams()
        self.codec = OdriveCodec(a.dbc_version)
        self.left = SimAxis(a.left_node_id, direction_sign(a.left_direction))
        self.right = SimAxis(a.right_node_id, direction_sign(a.right_direction))
        self.axes = {self.left.node_id: self.left, self.right.node_id: self.right}
        self._lock = threading.Condition(plant_lock)  # (shared with a pose node's)
        self.rejected: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.setpoints_received = 0
        #: heartbeats stop from this simulation time on (tests: a lost ODrive)
        self.silent_from_s = math.inf
        self._next_due = {"heartbeat": 0.0, "encoder": 0.0}

    # --- lifecycle --------------------------------------------------------------------

    def _opened(self) -> None:
        start = self.rover.state.t
        self._next_due = dict.fromkeys(self._next_due, start)
        for axis in self.axes.values():
            axis.fed_s = start

    # --- time steps (called by a runner) ----------------------------------------------

    def advance(self, dt: float) -> None:
        """The watchdogs, the velocity ramps, then the plant by ``dt`` (a pose source only:
        nothing, the node that drives the plant advances it)."""
        if not self.drives_plant:
            return
        with self._lock:
            t = self.rover.state.t
            timeout_s = self.params.watchdog_timeout_s
            for axis in self.axes.values():
                if axis.state != AXIS_STATE_CLOSED_LOOP_CONTROL:
                    axis.vel_setpoint = 0.0
                    continue
                if timeout_s > 0.0 and t - axis.fed_s > timeout_s:
                    self._disarm(axis, WATCHDOG_TIMER_EXPIRED, f"watchdog ({t - axis.fed_s:.3f} s)")
                    continue
                if axis.control_mode != CONTROL_MODE_VELOCITY:
                    axis.vel_setpoint = 0.0  # (position control holds still here)
                elif axis.input_mode == INPUT_MODE_VEL_RAMP:
                    step = self.params.vel_ramp_rate_turns_s2 * dt
                    axis.vel_setpoint += min(max(axis.input_vel - axis.vel_setpoint, -step), step)
                else:
                    axis.vel_setpoint = axis.input_vel
            self.rover.command(
                WheelSpeeds(self._wheel_radps(self.left), self._wheel_radps(self.right))
            )
            self.rover.advance(dt)

    def publish_due(self, poses: bool = True) -> None:
        """Send whatever is due at the current simulation time (``poses=False``: all but the
        encoder estimates, which a lock-step run publishes itself once a period)."""
        t = self.rover.state.t
        if t >= self.silent_from_s:
            return
        schedule = (
            ("heartbeat", self.params.heartbeat_rate_hz, self.publish_heartbeats),
            ("encoder", self.params.encoder_rate_hz, self.publish_pose if poses else _nothing),
        )
        for what, rate_hz, publish in schedule:
            if t + 1e-9 >= self._next_due[what]:
                self._next_due[what] = max(self._next_due[what] + 1.0 / rate_hz, t)
                publish()

    def publish_heartbeats(self) -> None:
        for axis in (self.left, self.right):
            with self._lock:
                signals = {"Axis_Error": axis.error, "Axis_State": axis.state}
            self._transmit(self.codec.encode(axis.node_id, Command.HEARTBEAT, signals))

    def publish_pose(self) -> bool:
        """Send both axes' encoder estimates now (what the driver makes its pose of)."""
        if self.rover.state.t >= self.silent_from_s:
            return False
        self.publish_estimates()
        return True

    def publish_estimates(self) -> None:
        with self._lock:
            angles = self.rover.wheel_angles_rad
            speeds = self.rover.wheels
            readings = [
                (axis, self._motor_turns(axis, angle), self._motor_turns(axis, speed))
                for axis, angle, speed in (
                    (self.left, angles[0], speeds.left),
                    (self.right, angles[1], speeds.right),
                )
            ]
        for axis, position, velocity in readings:
            signals = {
                "Pos_Estimate": position + axis.position_offset_turns,
                "Vel_Estimate": velocity,
            }
            self._transmit(self.codec.encode(axis.node_id, Command.GET_ENCODER_ESTIMATES, signals))

    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` velocity setpoints (one per axis each) have arrived."""
        with self._lock:
            return self._lock.wait_for(lambda: self.setpoints_received >= count, timeout_s)

    def jump_encoder(self, node_id: int, turns: float) -> None:
        """The axis's position estimate jumps by ``turns`` and stays (tests: what an axis
        reboot or an index search does to the encoder count)."""
        with self._lock:
            self.axes[node_id].position_offset_turns += turns

    def set_error(self, node_id: int, error: int) -> None:
        """An axis fault (tests): the error is set and the axis goes IDLE."""
        with self._lock:
            self._disarm(self.axes[node_id], error, "fault injected")

    # --- units --------------------------------------------------------------------------

    def _wheel_radps(self, axis: SimAxis) -> float:
        return wheel_rad(axis.vel_setpoint, axis.sign, self.axes_params.gear_ratio)

    def _motor_turns(self, axis: SimAxis, wheel: float) -> float:
        return motor_turns(wheel, axis.sign, self.axes_params.gear_ratio)

    # --- bus side -----------------------------------------------------------------------

    def _disarm(self, axis: SimAxis, error: int, why: str) -> None:
        axis.error |= error
        axis.state = AXIS_STATE_IDLE
        axis.vel_setpoint = axis.input_vel = 0.0
        log.warning(
            "sim ODrive node %d: %s → IDLE (%s)",
            axis.node_id,
            ", ".join(self.codec.error_names(error)),
            why,
        )

    def _on_frame(self, frame: CanFrame) -> None:
        node = self.codec.node_of(frame)
        if node is not None and node not in self.axes:
            return  # another node's frame (a shared bus), as an ODrive ignores it
        decoded = self.codec.decode(frame)
        with self._lock:
            if isinstance(decoded, str):
                self.rejected[decoded] += 1
                return
            axis = self.axes[decoded.node_id]
            if decoded.command not in TO_ODRIVE:
                return  # an ODrive's own message
            self.received[decoded.command.value] += 1
            axis.fed_s = self.rover.state.t  # any message to the axis feeds its watchdog
            signals = decoded.signals
            if decoded.command is Command.SET_AXIS_STATE:
                self._request_state(axis, int(signals["Axis_Requested_State"]))
            elif decoded.command is Command.SET_CONTROLLER_MODE:
                axis.control_mode = int(signals["Control_Mode"])
                axis.input_mode = int(signals["Input_Mode"])
            elif decoded.command is Command.SET_INPUT_VEL:
                limit = self.params.vel_limit_turns_per_s
                axis.input_vel = min(max(signals["Input_Vel"], -limit), limit)
                self.setpoints_received += 1
                self._lock.notify_all()
            elif decoded.command is Command.CLEAR_ERRORS:
                axis.error = 0
            elif decoded.command is Command.ESTOP:
                self._disarm(axis, ESTOP_REQUESTED, "Estop")

    def _request_state(self, axis: SimAxis, state: int) -> None:
        if state == AXIS_STATE_CLOSED_LOOP_CONTROL:
            if axis.refuse_closed_loop:
                self._disarm(axis, axis.refuse_closed_loop, "closed loop refused")
                return
            if axis.error:
                return  # ODrive will not arm with an active error
            axis.vel_setpoint = 0.0
            axis.state = AXIS_STATE_CLOSED_LOOP_CONTROL
        elif state == AXIS_STATE_IDLE:
            axis.state = AXIS_STATE_IDLE


def _nothing() -> None:
    pass
