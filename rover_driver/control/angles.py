"""The one angle wrap of the project: to (−π, π], for floats or numpy arrays.

Every heading that is reported, compared or logged wraps with :func:`wrap_to_pi` (one
boundary convention: −π maps to +π). Hot paths may test the common case inline
(``-π < a <= π``) and call it only outside, which is the same convention.
"""

from __future__ import annotations

import math
from typing import Any

from rover_driver.control.xp import SCALAR, Real

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_to_pi(angle_rad: Real, xp: Any = SCALAR) -> Real:
    """``angle_rad`` wrapped to (−π, π]; ``xp``: numpy for arrays (see
    :mod:`rover_driver.control.xp`). Angles already inside come back unchanged, bit for bit."""
    a: Any = angle_rad
    inside = (a > -_PI) & (a <= _PI)
    if xp is SCALAR and inside:  # the common case, and the cheap one
        return angle_rad
    wrapped = xp.fmod(a + _PI, _TWO_PI)
    wrapped = xp.where(wrapped <= 0.0, wrapped + _TWO_PI, wrapped) - _PI
    result: Real = xp.where(inside, a, wrapped)
    return result
