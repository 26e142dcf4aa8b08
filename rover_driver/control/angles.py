"""Angle helpers shared by the controller, the plant and the links."""

from __future__ import annotations

import math

_TWO_PI = 2.0 * math.pi


def wrap_to_pi(angle_rad: float) -> float:
    """Wrap an angle to (−π, π]."""
    if -math.pi < angle_rad <= math.pi:  # the common case, and the cheap one
        return angle_rad
    wrapped = math.fmod(angle_rad + math.pi, _TWO_PI)
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - math.pi


def unwrap_near(angle_rad: float, reference_rad: float) -> float:
    """The angle equal to ``angle_rad`` modulo 2π that lies within (−π, π] of the reference.

    Used to keep a heading continuous through any number of turns.
    """
    return reference_rad + wrap_to_pi(angle_rad - reference_rad)
