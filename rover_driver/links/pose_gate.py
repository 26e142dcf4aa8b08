"""Plausibility checks on incoming poses, shared by every link (pure).

A pose is rejected (and counted by reason) when, seen from the last accepted pose, its
measurement time goes backwards (``time_backwards``), jumps ahead by more than
``max_time_jump_s`` beyond the local time that passed (``time_jump``: the vehicle's clock
jumped), or it moved further than the vehicle could meanwhile (``teleport``: faster than
``max_speed_mps`` or turning faster than ``max_yaw_rate_radps``). A rejected pose becomes
a candidate: if the next pose is plausible from the candidate but not from the last
accepted one, the vehicle really was re-based (a reboot, an EKF reset) and the gate
follows it from there. So a single bad packet costs one pose and cannot lock the real
vehicle out, and a real re-base costs one pose.
"""

from __future__ import annotations

import math

from rover_driver.control.angles import wrap_to_pi
from rover_driver.types import Pose2D

#: timestamp jitter allowed when checking how far a pose may have moved (s)
_JITTER_S = 0.05


class PoseGate:
    def __init__(
        self, max_speed_mps: float, max_yaw_rate_radps: float, max_time_jump_s: float
    ) -> None:
        self.max_speed_mps = max_speed_mps
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.max_time_jump_s = max_time_jump_s
        self._last: tuple[Pose2D, float] | None = None
        self._candidate: tuple[Pose2D, float] | None = None

    def check(self, pose: Pose2D, local_s: float) -> str | None:
        """None to accept ``pose`` (received at local time ``local_s``), else the reason."""
        if not pose.is_finite():
            return "non_finite"
        if self._last is None:
            self._last = (pose, local_s)
            return None
        reason = self._implausible(self._last, pose, local_s)
        if reason is None:
            self._last, self._candidate = (pose, local_s), None
            return None
        if (
            self._candidate is not None
            and self._implausible(self._candidate, pose, local_s) is None
        ):
            self._last, self._candidate = (pose, local_s), None  # the vehicle was re-based
            return None
        self._candidate = (pose, local_s)
        return reason

    def _implausible(
        self, reference: tuple[Pose2D, float], pose: Pose2D, local_s: float
    ) -> str | None:
        last, last_local_s = reference
        dt = pose.t - last.t
        if dt < 0.0:
            return "time_backwards"
        if dt - max(local_s - last_local_s, 0.0) > self.max_time_jump_s:
            return "time_jump"
        span = dt + _JITTER_S
        if math.hypot(pose.x - last.x, pose.y - last.y) > self.max_speed_mps * span:
            return "teleport"
        if abs(wrap_to_pi(pose.theta - last.theta)) > self.max_yaw_rate_radps * span:
            return "teleport"
        return None
