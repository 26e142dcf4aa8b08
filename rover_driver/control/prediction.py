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

from collections import deque

from rover_driver.control.unicycle import advance

#: commands older than this before the newest are forgotten (s): no pose is that old
HISTORY_S = 2.0


class CommandHistory:
    """The commands sent, each with the local time (s) from which it was held."""

    def __init__(self) -> None:
        self._commands: deque[tuple[float, float, float]] = deque()  # (t_s, v, ω)

    def clear(self) -> None:
        self._commands.clear()

    def append(self, t_s: float, v: float, omega: float) -> None:
        commands = self._commands
        if commands and t_s < commands[-1][0]:  # a clock that went back: start again
            commands.clear()
        commands.append((t_s, v, omega))
        while len(commands) > 1 and commands[1][0] < t_s - HISTORY_S:
            commands.popleft()

    def segments(self, from_s: float, to_s: float) -> list[tuple[float, float, float]]:
        """(duration_s, v, ω) of each held command over [from_s, to_s), oldest first;
        before the oldest command the rover stood still."""
        out: list[tuple[float, float, float]] = []
        if not to_s > from_s:
            return out
        commands = self._commands
        t, v, omega = from_s, 0.0, 0.0
        for start_s, cmd_v, cmd_omega in commands:
            if start_s <= t:
                v, omega = cmd_v, cmd_omega
                continue
            if start_s >= to_s:
                break
            out.append((start_s - t, v, omega))
            t, v, omega = start_s, cmd_v, cmd_omega
        out.append((to_s - t, v, omega))
        return out

    def heading_change(self, from_s: float, to_s: float) -> float:
        """∫ ω dt of the commands over [from_s, to_s)."""
        return sum(duration * omega for duration, _, omega in self.segments(from_s, to_s))

    def propagate(
        self,
        x: float,
        y: float,
        theta: float,
        from_s: float,
        to_s: float,
        omega_bias_radps: float = 0.0,
        speed_scale: float = 1.0,
    ) -> tuple[float, float, float]:
        """The pose at ``to_s`` of a rover at (x, y, θ) at ``from_s`` driven by the commands
        (v times ``speed_scale``, ω plus ``omega_bias_radps``)."""
        for duration, v, omega in self.segments(from_s, to_s):
            x, y, theta = advance(x, y, theta, v * speed_scale, omega + omega_bias_radps, duration)
        return x, y, theta
