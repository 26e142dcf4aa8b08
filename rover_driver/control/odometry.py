"""Wheel odometry: the pose from the wheels' angles, integrated exactly (pure).

As ros2_control's diff_drive controller does, each update takes both wheels' angles
(rad, from the motor controllers' encoder estimates) and turns the change since the last
update into the arc the axle's midpoint drove::

    Δs_l = r·Δφ_l,   Δs_r = r·Δφ_r
    Δs   = (Δs_r + Δs_l) / 2          (distance along the arc)
    Δθ   = (Δs_r − Δs_l) / b          (b: track width)

and advances the pose along that arc with the exact unicycle
(:func:`rover_driver.control.unicycle.advance` with v = Δs, ω = Δθ over one unit of time):
exact for wheels that turned at constant speeds between two updates, whatever the update
rate. What odometry cannot see — wheel slip, a wheel radius or track width that is not
quite the configured one, the body pushed sideways — it integrates as error: the heading
error grows with the distance driven and the position error faster (docs/odrive.md, "Wheel
odometry").
"""

from __future__ import annotations

import math

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.unicycle import advance
from rover_driver.types import Pose2D


class WheelOdometry:
    def __init__(
        self,
        wheel_radius_m: float,
        track_width_m: float,
        start: Pose2D | None = None,
    ) -> None:
        self.wheel_radius_m = wheel_radius_m
        self.track_width_m = track_width_m
        start = start or Pose2D(0.0, 0.0, 0.0, 0.0)
        self._x, self._y, self._theta = start.x, start.y, start.theta
        self._last: tuple[float, float] | None = None

    def update(self, t: float, left_rad: float, right_rad: float) -> Pose2D | None:
        """The pose at ``t`` after the wheels reached these angles; None for the first
        reading (it only sets the reference) or a non-finite one (ignored)."""
        if not (math.isfinite(left_rad) and math.isfinite(right_rad) and math.isfinite(t)):
            return None
        last, self._last = self._last, (left_rad, right_rad)
        if last is None:
            return None
        r = self.wheel_radius_m
        ds_left, ds_right = r * (left_rad - last[0]), r * (right_rad - last[1])
        distance = 0.5 * (ds_right + ds_left)
        turn = (ds_right - ds_left) / self.track_width_m
        self._x, self._y, self._theta = advance(self._x, self._y, self._theta, distance, turn, 1.0)
        return Pose2D(t, self._x, self._y, wrap_to_pi(self._theta))
