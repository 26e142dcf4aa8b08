"""The simulated rover on a CAN bus, speaking the driver's own protocol (same codec).

It publishes the pose (both halves, same counter, with the measurement time), the wheel
feedback and its status at configured rates; it applies every valid wheel setpoint it
receives (after the plant's command delay) and, as a motor controller's watchdog does,
stops the wheels when no valid setpoint has arrived for ``setpoint_timeout_s``.

Time is the simulation's (``rover.state.t``): the node is driven by a runner
(:mod:`sim_bridge.runner`) in real time or in lock-step.

With ``drives_plant = False`` it is only the rover's pose source (the project's pose frames
beside wheels on ODrive, :mod:`sim_bridge.split_node`): it publishes as before but neither
moves the plant nor takes setpoints.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import random
import threading
import time
from collections import Counter

from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_codec import (
    DRIVER_FRAMES,
    MEAS_TIME_WRAP_US,
    CanFrame,
    CounterCheck,
    CounterSource,
    FrameKind,
    Rejection,
    RoverCanCodec,
    VehicleState,
)
from rover_driver.types import DriverState, WheelSpeeds

from sim_bridge.bus_node import BusNode
from sim_bridge.config import CanNodeParams
from sim_bridge.plant import SimulatedRover

log = logging.getLogger(__name__)


class CanSimNode(BusNode):
    label = "sim CAN node"

    def __init__(
        self,
        rover: SimulatedRover,
        bus_params: CanLinkParams | None = None,
        params: CanNodeParams | None = None,
        *,
        drives_plant: bool = True,
        plant_lock: threading.RLock | None = None,
    ) -> None:
        super().__init__(bus_params or CanLinkParams())
        self.bus_params: CanLinkParams
        self.rover = rover
        self.params = params or CanNodeParams()
        self.codec = RoverCanCodec(self.bus_params.ids)
        #: False: only the rover's pose source (its wheels are another node's): no setpoints,
        #: no watchdog, the plant left to the node that drives it, other nodes' frames ignored
        self.drives_plant = drives_plant
        self._own_ids = frozenset(self.codec.frame_ids().values())
        self._lock = threading.Condition(plant_lock)  # (shared with the node driving the plant)
        self._counters_in = CounterCheck(
            self.bus_params.max_counter_delta, self.bus_params.counter_resync_s
        )
        self._counters_out = CounterSource()
        self.rejected: Counter[str] = Counter()
        self.setpoints_received = 0
        self.setpoints_ignored = 0
        self.last_setpoint: WheelSpeeds | None = None
        self.driver_state: DriverState | None = None
        self.watchdog_tripped = False
        #: status flags the vehicle reports on top of its own (tests and fault injection set
        #: them: "EmergencyStop", "MotorFault", "LocalisationLost"); any of them stops the
        #: wheels and makes the node ignore setpoints, as a real motor controller would
        self.reported_flags: set[str] = set()
        #: a state reported instead of the node's own (e.g. VehicleState.FAULT)
        self.reported_state: VehicleState | None = None
        faults = self.params.faults
        #: fault injection (also settable by tests): no pose is published in [start, end)
        self.pose_dropout: tuple[float, float] = (
            (faults.pose_dropout_start_s, faults.pose_dropout_start_s + faults.pose_dropout_s)
            if faults.pose_dropout_start_s >= 0.0
            else (math.inf, math.inf)
        )
        #: no status frame from this time on; nothing at all (a dead bus) from silent_from_s
        self.status_stop_s = faults.status_stop_s if faults.status_stop_s >= 0.0 else math.inf
        self.silent_from_s = faults.silent_from_s if faults.silent_from_s >= 0.0 else math.inf
        self.corrupt_probability = faults.corrupt_probability
        self._fault_rng = random.Random(faults.seed)
        self.faults_injected: Counter[str] = Counter()
        self._last_setpoint_t: float | None = None
        self._next_due = {"pose": 0.0, "feedback": 0.0, "status": 0.0}
        low, high = self.codec.signal_range(FrameKind.WHEEL_FEEDBACK, "Left")
        self._feedback_limit = min(-low, high)

    # --- lifecycle --------------------------------------------------------------------

    def _opened(self) -> None:
        start = self.rover.state.t
        self._next_due = dict.fromkeys(self._next_due, start)

    # --- time steps (called by a runner) ----------------------------------------------

    def advance(self, dt: float) -> None:
        """Advance the plant by ``dt`` and apply the watchdog (a pose source only: nothing,
        the node that drives the plant advances it)."""
        if not self.drives_plant:
            return
        with self._lock:
            self.rover.advance(dt)
            t = self.rover.state.t
            silence_s = 0.0 if self._last_setpoint_t is None else t - self._last_setpoint_t
            if silence_s > self.params.setpoint_timeout_s and not self.watchdog_tripped:
                self.watchdog_tripped = True
                self.rover.stop()
                log.warning("sim CAN node: no setpoint for %.3f s, wheels stopped", silence_s)

    def publish_due(self, poses: bool = True) -> None:
        """Send whatever is due at the current simulation time (``poses=False``: all but
        the pose, which a lock-step run publishes itself once a period)."""
        t = self.rover.state.t
        schedule = (
            ("pose", self.params.pose_rate_hz, self.publish_pose if poses else _nothing),
            ("feedback", self.params.feedback_rate_hz, self.publish_feedback),
            ("status", self.params.status_rate_hz, self.publish_status),
        )
        for what, rate_hz, publish in schedule:
            if t + 1e-9 >= self._next_due[what]:
                self._next_due[what] = max(self._next_due[what] + 1.0 / rate_hz, t)
                publish()

    def publish_pose(self) -> bool:
        """Send the pose now; False (nothing sent) while poses are dropped on purpose."""
        with self._lock:
            start, end = self.pose_dropout
            if start <= self.rover.state.t < end:
                self.faults_injected["pose_dropped"] += 1
                return False
            pose = self.rover.measure()
        counter = self._counters_out.next(FrameKind.POSE_POSITION)
        self._counters_out.next(FrameKind.POSE_HEADING)
        meas_us = round(pose.t * 1e6) % MEAS_TIME_WRAP_US
        position = self._send(
            self.codec.encode(FrameKind.POSE_POSITION, {"X": pose.x, "Y": pose.y}, counter)
        )
        heading = self._send(
            self.codec.encode(
                FrameKind.POSE_HEADING, {"Heading": pose.theta, "MeasTime": meas_us}, counter
            )
        )
        return position and heading

    def publish_feedback(self) -> None:
        with self._lock:
            wheels = self.rover.wheels
        counter = self._counters_out.next(FrameKind.WHEEL_FEEDBACK)
        limit = self._feedback_limit  # the DBC's range
        signals = {"Left": _clip(wheels.left, limit), "Right": _clip(wheels.right, limit)}
        self._send(self.codec.encode(FrameKind.WHEEL_FEEDBACK, signals, counter))

    def publish_status(self) -> None:
        if self.rover.state.t >= self.status_stop_s:
            return
        with self._lock:
            if self.reported_state is not None:
                state = self.reported_state
            elif self.watchdog_tripped or self.reported_flags:
                state = VehicleState.STOPPED
            elif self._last_setpoint_t is None:
                state = VehicleState.READY
            else:
                state = VehicleState.DRIVING
            signals: dict[str, float] = {
                "State": int(state),
                "SetpointTimeout": int(self.watchdog_tripped),
                "WheelLimit": int(self.rover.wheels_saturated),
                **{flag: 0 for flag in ("MotorFault", "EmergencyStop", "LocalisationLost")},
                **dict.fromkeys(self.reported_flags, 1),
            }
        counter = self._counters_out.next(FrameKind.VEHICLE_STATUS)
        self._send(self.codec.encode(FrameKind.VEHICLE_STATUS, signals, counter))

    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` valid setpoints have arrived in all (lock-step runs)."""
        with self._lock:
            return self._lock.wait_for(lambda: self.setpoints_received >= count, timeout_s)

    # --- bus side ---------------------------------------------------------------------

    def _send(self, frame: CanFrame) -> bool:
        """Send a frame; False when a fault kept it from arriving intact."""
        if self._bus is None:
            return False
        intact = True
        if self.rover.state.t >= self.silent_from_s:
            self.faults_injected["silent"] += 1
            return False
        if self.corrupt_probability and self._fault_rng.random() < self.corrupt_probability:
            data = bytearray(frame.data)
            bit = self._fault_rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << (bit % 8)
            frame = dataclasses.replace(frame, data=bytes(data))
            self.faults_injected["corrupt"] += 1
            intact = False
        return self._transmit(frame) and intact

    def _on_frame(self, frame: CanFrame) -> None:
        if not self.drives_plant and frame.arbitration_id not in self._own_ids:
            return  # the wheels' node shares the bus: its traffic is not ours
        decoded = self.codec.decode(frame, accept=DRIVER_FRAMES)
        with self._lock:
            if isinstance(decoded, Rejection):
                self.rejected[decoded.value] += 1
                return
            rejection = self._counters_in.check(decoded.kind, decoded.counter, time.monotonic())
            if rejection is not None:
                self.rejected[rejection.value] += 1
                return
            if decoded.kind is FrameKind.WHEEL_SETPOINT:
                wheels = WheelSpeeds(decoded.signals["Left"], decoded.signals["Right"])
                if not self.drives_plant:
                    self.setpoints_ignored += 1  # the wheels are another node's
                    return
                if self.reported_flags or self.reported_state is VehicleState.FAULT:
                    self.rover.stop()  # stopped by its own fault: setpoints do nothing
                    self.setpoints_ignored += 1
                    return
                self.rover.command(wheels)
                self.last_setpoint = wheels
                self._last_setpoint_t = self.rover.state.t
                self.watchdog_tripped = False
                self.setpoints_received += 1
                self._lock.notify_all()
            elif decoded.kind is FrameKind.DRIVER_HEARTBEAT:
                try:
                    self.driver_state = DriverState(int(decoded.signals["State"]))
                except ValueError:
                    self.rejected[Rejection.OUT_OF_RANGE.value] += 1


def _nothing() -> None:
    pass


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)
