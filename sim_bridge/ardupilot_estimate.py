"""What ArduPilot reports of the motion: its heading is off, its yaw rate late.

Pure maths, no clock and no I/O: the simulated vehicle (:mod:`sim_bridge.mavlink_node`)
records the motion after each loop and reports through here; the calibration and the
closed-loop benchmark read the same. Both facts are from the recording of the real
autopilot with its simulator's ground truth (``../shared/data/ardupilot-rover-skid/``),
so the closed-loop runs (``../shared/data/ardupilot-sitl-closed-loop/``) stay data no fit
used:

* **ATTITUDE's yaw reads above the heading the rover drives**, by 0.014–0.022 rad over the
  recorded sequences (mean of a, b, c, f, h: 0.018 rad, about 1°; its spread within a
  sequence is 0.0002–0.002 rad). The position follows the true motion. The closed-loop
  runs show the same from their own stream: the direction the reported positions move in
  is 0.017–0.025 rad below the reported yaw. A driver that steers the reported heading
  onto the path drives 1° beside it and corrects from the position: without the offset
  the simulated circle tracked at 0.1 mm where the real one tracks at 16 mm.
* **ATTITUDE's yawspeed lags the heading** (``summary.md`` section 7: 49 ms against the
  truth). The turn-rate model is therefore the *truth* fit, which moves the heading; the
  reported rate is that, ``turn_rate_lag_s`` late (40 ms: the smallest error of the
  reported rate over the recorded turn sequences through this vehicle's 50 Hz loop).
  Fitting the model to the reported rate instead put those 40–49 ms into the heading: the
  simulated figure-eight oscillated where the real one does not, 5× its RMS.
"""

from __future__ import annotations

from collections import deque

__all__ = ["ReportedMotion"]


class ReportedMotion:
    """The yaw rate of the last loops, read back late (:meth:`record` after each loop),
    and the heading as reported (:meth:`heading`)."""

    def __init__(self, heading_offset_rad: float, turn_rate_lag_s: float) -> None:
        self.heading_offset_rad = heading_offset_rad
        self.turn_rate_lag_s = turn_rate_lag_s
        self._keep_s = turn_rate_lag_s + 0.1
        self._history: deque[tuple[float, float]] = deque()  # (t, ω)

    def record(self, t: float, turn_rate: float) -> None:
        self._history.append((t, turn_rate))
        while len(self._history) > 2 and self._history[1][0] < t - self._keep_s:
            self._history.popleft()

    def heading(self, theta: float) -> float:
        """The yaw the vehicle reports when it heads ``theta``."""
        return theta + self.heading_offset_rad

    def turn_rate(self, t: float, turn_rate: float) -> float:
        """The yaw rate it reports at ``t`` (``turn_rate``: the rate now, used before there
        is a history): the rate of ``turn_rate_lag_s`` ago, interpolated between loops."""
        history = self._history
        if not history:
            return turn_rate
        at = t - self.turn_rate_lag_s
        if at <= history[0][0]:
            return history[0][1]
        for k in range(1, len(history)):
            t1, w1 = history[k]
            if t1 >= at:
                t0, w0 = history[k - 1]
                share = (at - t0) / (t1 - t0) if t1 > t0 else 1.0
                return w0 + share * (w1 - w0)
        return history[-1][1]
