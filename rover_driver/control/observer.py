"""Extended state observers for the heading disturbance and the speed scale.

The heading obeys θ̇ = ω + d: the commanded turn rate plus whatever the vehicle adds (a
pulling wheel, a slope, a turn-rate loop that does not quite deliver), d drifting. With the
commands actually sent (:class:`~rover_driver.control.prediction.CommandHistory`), each new
heading measurement θ_m, Δ seconds after the previous one, updates the estimates (θ̂, d̂,
ḋ̂) as an α–β–γ tracker with a known input (:func:`heading_observer_step`)::

    θ̂⁻ = θ̂ + ∫ω dt + (d̂ + ḋ̂·Δ/2)·Δ     (prediction over the commands sent)
    d̂⁻ = d̂ + ḋ̂·Δ
    e  = wrap(θ_m − θ̂⁻)
    θ̂  = θ̂⁻ + (1 − p³)·e
    d̂  = d̂⁻ + 1.5·(1 − p)²·(1 + p)/Δ · e
    ḋ̂  = ḋ̂ + 2·(1 − p)³/Δ² · e           p = exp(−ω_o·Δ)

which places all three poles of the estimation error at p: the continuous triple pole −ω_o,
whatever the pose rate. The controller subtracts d̂ (extrapolated with ḋ̂) from ω (the
matched disturbance is cancelled instead of being left to the boundary layer's linear
gain) and adds it when it propagates an old pose. |d̂| is bounded by
``max_estimate_radps``. Pure: times come in.

:class:`SpeedScaleObserver` does the same for the forward speed, where the error is a scale
(an autopilot whose speed loop settles 2 % high, a wheel radius 2 % off, tyre slip): the
vehicle moves g·v for a command v. Over a window of about ``SPEED_BASELINE_S`` it compares
the measured displacement M with the displacement P the commands predict (the exact
unicycle, with d̂), and keeps the least-squares gain with exponential forgetting::

    S_MP ← λ·S_MP + M·P,   S_PP ← λ·S_PP + P·P,   ĝ = S_MP / S_PP     λ = exp(−Δ/τ)

bounded to [``min_scale``, ``max_scale``]; ĝ = 1 until the rover has moved. The controller
sends v/ĝ and propagates with ĝ·v.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.prediction import CommandHistory
from rover_driver.control.xp import SCALAR, Real

#: the speed observer compares displacements over about this long (s): long enough that
#: pose noise is small against the distance, short enough that the path is one arc
SPEED_BASELINE_S = 0.5
#: below this commanded displacement (m²) a window says nothing about the speed's scale
_MIN_DISPLACEMENT_SQ = 1e-4


def heading_observer_step(
    theta_hat: Real,
    d_hat: Real,
    rate: Real,
    turned: Real,
    theta_meas: Real,
    gap_s: float,
    bandwidth_radps: float,
    xp: Any = SCALAR,
) -> tuple[Real, Real, Real]:
    """One α–β–γ update (the module's formulas) for one rover or many: (θ̂, d̂, ḋ̂), d̂
    not yet bounded. ``turned`` is ∫ω dt of the commands over the ``gap_s`` since the last
    measurement."""
    predicted = theta_hat + turned + (d_hat + 0.5 * rate * gap_s) * gap_s
    d_hat = d_hat + rate * gap_s
    innovation = wrap_to_pi(theta_meas - predicted, xp)
    p = math.exp(-bandwidth_radps * gap_s)
    q = 1.0 - p
    return (
        predicted + (1.0 - p * p * p) * innovation,
        d_hat + 1.5 * q * q * (1.0 + p) / gap_s * innovation,
        rate + 2.0 * q * q * q / (gap_s * gap_s) * innovation,
    )


def _within(value: float, limit: float) -> float:
    return -limit if value < -limit else (limit if value > limit else value)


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
        self.rate_radps2 = 0.0  # ḋ̂

    def at(self, t_s: float) -> float:
        """d̂ extrapolated to local time ``t_s`` with ḋ̂, within the bound."""
        d = self.estimate_radps + self.rate_radps2 * (t_s - self._t_s)
        return _within(d, self.max_estimate_radps)

    def update(
        self,
        theta_meas: float,
        t_meas_s: float,
        history: CommandHistory,
        frozen: bool = False,
    ) -> float:
        """d̂ after the heading ``theta_meas`` measured at local time ``t_meas_s``;
        ``frozen``: θ̂ follows the measurement, d̂ is held and ḋ̂ bled to 0 (the command
        saturates: what the rover does then says nothing about a disturbance)."""
        if not (math.isfinite(theta_meas) and math.isfinite(t_meas_s)):
            return self.estimate_radps
        last = self._theta
        gap_s = t_meas_s - self._t_s
        if last is None or gap_s > self.reset_after_s or gap_s < -self.reset_after_s:
            self._theta, self._t_s = theta_meas, t_meas_s
            if last is not None:
                self.estimate_radps = self.rate_radps2 = 0.0
            return self.estimate_radps
        if gap_s < 0.0:  # the link mapped this pose earlier than the last one (a faster
            # delivery corrected its clock offset): start again from it, keeping d̂
            self._theta, self._t_s = theta_meas, t_meas_s
            return self.estimate_radps
        if gap_s == 0.0:  # the same pose again
            return self.estimate_radps
        turned = history.heading_change(self._t_s, t_meas_s)
        self._theta, d, rate = heading_observer_step(
            last,
            self.estimate_radps,
            self.rate_radps2,
            turned,
            theta_meas,
            gap_s,
            self.bandwidth_radps,
        )
        self._t_s = t_meas_s
        if frozen:
            self.rate_radps2 = 0.0
            return self.estimate_radps
        self.rate_radps2 = rate
        self.estimate_radps = _within(d, self.max_estimate_radps)
        return self.estimate_radps


class SpeedScaleObserver:
    def __init__(
        self,
        time_constant_s: float,
        reset_after_s: float,
        min_scale: float = 0.5,
        max_scale: float = 2.0,
    ) -> None:
        self.time_constant_s = time_constant_s
        self.reset_after_s = reset_after_s
        self.min_scale = min_scale
        self.max_scale = max_scale
        self.reset()

    def reset(self) -> None:
        self._poses: deque[tuple[float, float, float, float]] = deque()  # (t, x, y, θ)
        self._s_mp = 0.0
        self._s_pp = 0.0
        self.scale = 1.0

    def update(
        self,
        x: float,
        y: float,
        theta: float,
        t_meas_s: float,
        history: CommandHistory,
        omega_bias_radps: float,
    ) -> float:
        """ĝ after the pose (x, y, θ) measured at local time ``t_meas_s``."""
        if not (math.isfinite(x + y + theta) and math.isfinite(t_meas_s)):
            return self.scale
        poses = self._poses
        if poses and not (0.0 < t_meas_s - poses[-1][0] <= self.reset_after_s):
            if t_meas_s == poses[-1][0]:
                return self.scale  # the same pose again
            poses.clear()  # a gap or a clock step: start a new window (ĝ is kept)
        poses.append((t_meas_s, x, y, theta))
        if t_meas_s - poses[0][0] < SPEED_BASELINE_S:
            return self.scale
        while len(poses) > 2 and t_meas_s - poses[1][0] >= SPEED_BASELINE_S:
            poses.popleft()
        t0, x0, y0, theta0 = poses.popleft()  # the next window starts at the next pose
        px, py, _ = history.propagate(0.0, 0.0, theta0, t0, t_meas_s, omega_bias_radps)
        mx, my = x - x0, y - y0
        forget = math.exp(-(t_meas_s - t0) / self.time_constant_s)
        self._s_mp = forget * self._s_mp + mx * px + my * py
        self._s_pp = forget * self._s_pp + px * px + py * py
        if self._s_pp > _MIN_DISPLACEMENT_SQ:
            g = self._s_mp / self._s_pp
            self.scale = min(max(g, self.min_scale), self.max_scale)
        return self.scale
