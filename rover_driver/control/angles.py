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
    :mod:`rover_driver.control.xp`). Angles already inside come back unchanged, bit for bit.

    One formula, fmod(a + π, 2π) lifted into (0, 2π] less π, written for floats (branches:
    the controller calls it every period) and for arrays (``where``); the tests check that
    both give the same bits."""
    if xp is SCALAR:
        a: float = angle_rad
        if -_PI < a <= _PI:  # the common case, and the cheap one
            return angle_rad
        wrapped = math.fmod(a + _PI, _TWO_PI)
        if wrapped <= 0.0:
            wrapped += _TWO_PI
        result: Real = wrapped - _PI
        return result
    inside = (angle_rad > -_PI) & (angle_rad <= _PI)
    lifted = xp.fmod(angle_rad + _PI, _TWO_PI)
    lifted = xp.where(lifted <= 0.0, lifted + _TWO_PI, lifted) - _PI
    return xp.where(inside, angle_rad, lifted)
