"""Writing a formula once for one rover (floats) and for N rovers (numpy arrays).

The formulas that both the scalar code and the vectorised batch simulator need (the angle
wrap, the differentiator's transition matrix, the exact unicycle step) take an ``xp``
argument, as array-API code does: ``numpy`` for arrays, or :data:`SCALAR` for plain
floats. :data:`SCALAR` has the few functions they use under numpy's names, built on
:mod:`math`, so the float path stays fast and never touches numpy.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

#: a float, or a numpy array of them: what the ``xp`` formulas take and return
Real = Any


def _where(condition: Any, if_true: Any, if_false: Any) -> Any:
    return if_true if condition else if_false


#: ``math`` under numpy's names, for formulas evaluated on plain floats
SCALAR: Any = SimpleNamespace(
    sin=math.sin,
    cos=math.cos,
    exp=math.exp,
    sqrt=math.sqrt,
    fmod=math.fmod,
    abs=abs,
    where=_where,
    sign=lambda x: math.copysign(1.0, x) if x else 0.0,
)
