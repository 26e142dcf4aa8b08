"""Plausibility checks on incoming poses, shared by every link (pure).

A pose is rejected (and counted by reason) when its measurement time goes backwards
(``time_backwards``), jumps ahead by more than ``max_time_jump_s`` beyond the local time
that passed (``time_jump``: the vehicle's clock jumped), or when it moved further than the
vehicle could in the time since the last accepted pose (``teleport``: faster than
``max_speed_mps`` or turning faster than ``max_yaw_rate_radps``). A time jump or a
teleport moves the reference to the rejected pose, so a vehicle whose clock or position
was re-based (a reboot, an EKF reset) is followed again from its next pose; a single bad
packet costs at most two poses.
"""

from __future__ import annotations

import math

from rover_driver.control.angles import wrap_to_pi
from rover_driver.types import Pose2D


class PoseGate:
    def __init__(
        self, max_speed_mps: float, max_yaw_rate_radps: float, max_time_jump_s: float
    ) -> None:
        self.max_speed_mps = max_speed_mps
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.max_time_jump_s = max_time_jump_s
        self._last: Pose2D | None = None
        self._last_local_s = 0.0

    def check(self, pose: Pose2D, local_s: float) -> str | None:
        """None to accept ``pose`` (received at local time ``local_s``), else the reason."""
        if not pose.is_finite():
            return "non_finite"
        last = self._last
        if last is None:
            self._accept(pose, local_s)
            return None
        dt = pose.t - last.t
        if dt < 0.0:
            return "time_backwards"  # a stale or replayed sample: the reference stays
        local_gap = max(local_s - self._last_local_s, 0.0)
        if dt - local_gap > self.max_time_jump_s:
            self._accept(pose, local_s)
            return "time_jump"
        # allow for timestamp jitter: a pose may cover the time since the last one plus 50 ms
        span = dt + 0.05
        distance = math.hypot(pose.x - last.x, pose.y - last.y)
        turn = abs(wrap_to_pi(pose.theta - last.theta))
        if distance > self.max_speed_mps * span or turn > self.max_yaw_rate_radps * span:
            self._accept(pose, local_s)
            return "teleport"
        self._accept(pose, local_s)
        return None

    def _accept(self, pose: Pose2D, local_s: float) -> None:
        self._last = pose
        self._last_local_s = local_s
