"""The pose filter: measured poses smoothed with the motion the commands predict.

Pose noise (GPS/EKF jitter, a centimetre and half a degree) reaches ω through the heading
loop's gain and the outer loop's θ_d = atan2(u2, u1): step-to-step ω noise that wears
motors and tyres. A filter that simply averaged the poses would lag the rover; this one
predicts each pose from the previous estimate with the commands actually sent
(:meth:`~rover_driver.control.prediction.CommandHistory.propagate`, with the heading
disturbance and speed scale the observers estimate) and moves the prediction a fixed
share of the way to the measurement::

    (x̂, ŷ, θ̂)⁻ = propagate((x̂, ŷ, θ̂), from t_prev to t, commands, d̂, ĝ)
    x̂ = x̂⁻ + a·(x_m − x̂⁻),  ŷ likewise,  θ̂ = θ̂⁻ + a·wrap(θ_m − θ̂⁻)
    a = 1 − exp(−Δ / τ_f)                                (τ_f = ``time_constant_s``)

a steady-state Kalman filter of the unicycle with its gain fixed by one time constant, so
the same config works from 5 Hz to 1 kHz poses. It only *smooths*: where the model is right
the estimate follows the rover without lag; where it is wrong (a drivetrain that lags, a
slip) the estimate's error is bounded by the model's error over about τ_f, which is why
τ_f is short (0.05 s). A gap longer than ``reset_after_s``, a clock that went back or a
non-finite measurement starts it again from the measurement. Pure: times come in.
"""

from __future__ import annotations

import math

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.prediction import CommandHistory


class PoseFilter:
    def __init__(
        self, position_time_constant_s: float, heading_time_constant_s: float, reset_after_s: float
    ) -> None:
        self.position_time_constant_s = position_time_constant_s
        self.heading_time_constant_s = heading_time_constant_s
        self.reset_after_s = reset_after_s
        self.reset()

    def reset(self) -> None:
        self._state: tuple[float, float, float, float] | None = None  # (t, x̂, ŷ, θ̂)

    def update(
        self,
        x: float,
        y: float,
        theta: float,
        t_meas_s: float,
        history: CommandHistory,
        omega_bias_radps: float = 0.0,
        speed_scale: float = 1.0,
    ) -> tuple[float, float, float]:
        """(x̂, ŷ, θ̂) at ``t_meas_s`` after the measured (x, y, θ); θ̂ wrapped like θ."""
        state = self._state
        if not math.isfinite(x + y + theta + t_meas_s):
            return x, y, theta
        gap_s = math.inf if state is None else t_meas_s - state[0]
        if not 0.0 < gap_s <= self.reset_after_s:
            if gap_s == 0.0 and state is not None:  # the same pose again
                return state[1], state[2], state[3]
            self._state = (t_meas_s, x, y, theta)
            return x, y, theta
        assert state is not None
        px, py, ptheta = history.propagate(
            state[1], state[2], state[3], state[0], t_meas_s, omega_bias_radps, speed_scale
        )
        a = 1.0 - math.exp(-gap_s / self.position_time_constant_s)
        b = 1.0 - math.exp(-gap_s / self.heading_time_constant_s)
        fx = px + a * (x - px)
        fy = py + a * (y - py)
        ftheta = wrap_to_pi(ptheta + b * wrap_to_pi(theta - ptheta))
        self._state = (t_meas_s, fx, fy, ftheta)
        return fx, fy, ftheta
