"""An extended state observer for the matched heading disturbance.

The heading obeys θ̇ = ω + d: the commanded turn rate plus whatever the vehicle adds (a
pulling wheel, a slope, a turn-rate loop that does not quite deliver). With the commands
actually sent (:class:`~rover_driver.control.prediction.CommandHistory`), each new heading
measurement θ_m, Δ seconds after the previous one, updates the estimates (θ̂, d̂) as an α–β
tracker with a known input::

    θ̂⁻ = θ̂ + ∫ω dt + d̂·Δ              (prediction over the commands sent)
    e  = wrap(θ_m − θ̂⁻)
    θ̂  = θ̂⁻ + (1 − p²)·e
    d̂  = d̂ + (1 − p)²/Δ · e             p = exp(−ω_o·Δ)

which places both poles of the estimation error at p: the continuous double pole −ω_o,
whatever the pose rate. The controller subtracts d̂ from ω (the matched disturbance is
cancelled instead of being left to the boundary layer's linear gain) and adds it when it
propagates an old pose. |d̂| is bounded by ``max_estimate_radps``. Pure: times come in.
"""

from __future__ import annotations

import math

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.prediction import CommandHistory


class HeadingDisturbanceObserver:
    def __init__(
        self, bandwidth_radps: float, reset_after_s: float, max_estimate_radps: float
    ) -> None:
        self.bandwidth_radps = bandwidth_radps
        self.reset_after_s = reset_after_s
        self.max_estimate_radps = max_estimate_radps
        self.reset()

    def reset(self) -> None:
        self._theta: float | None = None
        self._t_s = 0.0
        self.estimate_radps = 0.0

    def update(self, theta_meas: float, t_meas_s: float, history: CommandHistory) -> float:
        """d̂ after the heading ``theta_meas`` measured at local time ``t_meas_s``."""
        if not (math.isfinite(theta_meas) and math.isfinite(t_meas_s)):
            return self.estimate_radps
        last = self._theta
        gap_s = t_meas_s - self._t_s
        if last is None or gap_s > self.reset_after_s or gap_s < 0.0:
            self._theta, self._t_s = theta_meas, t_meas_s
            if last is not None:
                self.estimate_radps = 0.0
            return self.estimate_radps
        if gap_s == 0.0:  # the same pose again
            return self.estimate_radps
        d = self.estimate_radps
        predicted = last + history.heading_change(self._t_s, t_meas_s) + d * gap_s
        innovation = wrap_to_pi(theta_meas - predicted)
        p = math.exp(-self.bandwidth_radps * gap_s)
        self._theta = predicted + (1.0 - p * p) * innovation
        self._t_s = t_meas_s
        d += (1.0 - p) ** 2 / gap_s * innovation
        limit = self.max_estimate_radps
        self.estimate_radps = -limit if d < -limit else (limit if d > limit else d)
        return self.estimate_radps
