"""Pose-age compensation: the commands already sent, and the pose they lead to.

A pose is old when the controller gets it: the link's latency, the stream's jitter, the
wait for the next control period. Meanwhile the rover has been driving with the commands
the driver sent (after the limiter). :class:`CommandHistory` keeps those commands with the
local time each took effect, and :meth:`CommandHistory.propagate` integrates the exact
unicycle (:func:`rover_driver.control.unicycle.advance`) over them, so a pose measured at
``from_s`` becomes the pose expected at ``to_s``::

    (x, y, θ)(to) = advance over each command segment [t_i, t_i+1) ∩ [from, to)
                    with (v_i, ω_i + d̂)

d̂ being the heading disturbance the observer (:mod:`rover_driver.control.observer`) has
estimated; past the newest command the newest one is assumed held. Pure: times come in.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from operator import itemgetter
from typing import Any

from rover_driver.control.unicycle import advance
from rover_driver.control.xp import SCALAR, Real

#: commands older than this before the newest are forgotten (s): no pose is that old
HISTORY_S = 2.0
_SENT_AT = itemgetter(0)


class CommandHistory:
    """The commands sent, each with the local time (s) from which it was held.

    The commands are floats (one rover) or numpy arrays (the batch simulator's rovers, all
    sent at the same times, with ``xp=numpy``); commands older than ``history_s`` before the
    newest are forgotten, except the one in force then."""

    def __init__(self, history_s: float = HISTORY_S, xp: Any = SCALAR) -> None:
        self._commands: deque[tuple[float, Any, Any]] = deque()  # (t_s, v, ω)
        self._history_s = history_s
        self._xp = xp

    def clear(self) -> None:
        self._commands.clear()

    def append(self, t_s: float, v: Any, omega: Any) -> None:
        commands = self._commands
        if commands and t_s < commands[-1][0]:  # a clock that went back: start again
            commands.clear()
        commands.append((t_s, v, omega))
        while len(commands) > 1 and commands[1][0] < t_s - self._history_s:
            commands.popleft()

    def command_at(self, t_s: float) -> tuple[Any, Any]:
        """The (v, ω) command in force at ``t_s`` ((0, 0) before the first: at rest)."""
        commands = self._commands
        index = bisect_right(commands, t_s, key=_SENT_AT) - 1  # the last sent by t_s
        return (0.0, 0.0) if index < 0 else commands[index][1:]

    def segments(self, from_s: float, to_s: float) -> list[tuple[float, Any, Any]]:
        """(duration_s, v, ω) of each held command over [from_s, to_s), oldest first;
        before the oldest command the rover stood still."""
        out: list[tuple[float, Any, Any]] = []
        if not to_s > from_s:
            return out
        commands = self._commands
        first = bisect_right(commands, from_s, key=_SENT_AT) - 1  # the one in force then
        t, v, omega = (from_s, 0.0, 0.0) if first < 0 else (from_s, *commands[first][1:])
        for index in range(first + 1, len(commands)):
            start_s, cmd_v, cmd_omega = commands[index]
            if start_s <= t:  # sent at the same time as the one before: it is the one held
                v, omega = cmd_v, cmd_omega
                continue
            if start_s >= to_s:
                break
            out.append((start_s - t, v, omega))
            t, v, omega = start_s, cmd_v, cmd_omega
        out.append((to_s - t, v, omega))
        return out

    def heading_change(self, from_s: float, to_s: float) -> Any:
        """∫ ω dt of the commands over [from_s, to_s)."""
        return sum(duration * omega for duration, _, omega in self.segments(from_s, to_s))

    def propagate(
        self,
        x: Real,
        y: Real,
        theta: Real,
        from_s: float,
        to_s: float,
        omega_bias_radps: Real = 0.0,
        speed_scale: Real = 1.0,
    ) -> tuple[Real, Real, Real]:
        """The pose at ``to_s`` of a rover at (x, y, θ) at ``from_s`` driven by the commands
        (v times ``speed_scale``, ω plus ``omega_bias_radps``)."""
        for duration, v, omega in self.segments(from_s, to_s):
            x, y, theta = advance(
                x, y, theta, v * speed_scale, omega + omega_bias_radps, duration, self._xp
            )
        return x, y, theta
