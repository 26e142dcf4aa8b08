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

bounded to [``min_scale``, ``max_scale``]; ĝ = 1 until the rover has moved, and within
``SCALE_DEADBAND`` of 1 it is 1 (beyond, moved that much towards 1: pose noise moves the
estimate by tenths of a percent). The controller sends v/ĝ and propagates with ĝ·v.

**No windup.** Both observers compare the measured motion with what the *commands* predict,
so an actuator that does not do what it was told reads as a disturbance or a scale, and
the controller's correction adds to the command: windup. On a rover whose wheels lag
0.15 s and ramp at 1 m/s², the unguarded heading observer drove ω to thousands of rad/s
(RMS 2.4–17.7 m). The guards, each against one way the actuator departs from the model:

* a bound by what the vehicle can physically do: |d̂| ≤ ``max_estimate_radps`` (the cycle
  passes ``disturbance_bound_radps``, 0.5 rad/s: a slope or a pulling wheel; the yaw-rate
  limit alone is unbounded on a vehicle without limits);
* ``frozen`` while the command saturates (a limit cut the last one: what the rover does then
  says nothing about a disturbance) — d̂ (ĝ) held, ḋ̂ bled to 0, θ̂ still following;
* frozen while the command changes (:func:`turn_steady`, :func:`speed_steady`): a lag or a
  ramp makes the rover fall short exactly then, and is over once the command has been
  steady for longer than the actuator takes — 0.2 s for the turn, 1.5 s for the speed (an
  unknown 0.3 m/s² ramp takes seconds to catch up);
* frozen, its estimate dropped, while the mismatch monitor
  (:mod:`rover_driver.control.response_monitor`) measures a response slower than the
  configured one (the cycle's rule).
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


#: the heading observer learns only while the turn-rate command has changed by at most
#: ``STEADY_RADPS`` over the last ``STEADY_WINDOW_S`` (see the module doc)
STEADY_WINDOW_S = 0.2
STEADY_RADPS = 0.5
#: the speed observer likewise: the v command within ``STEADY_MPS`` over ``SPEED_STEADY_S``
#: (long: an acceleration ramp the config does not know takes seconds to catch up)
SPEED_STEADY_S = 1.5
STEADY_MPS = 0.1


def turn_change(history: CommandHistory, t_s: float) -> Real:
    """How much the ω command changed over the ``STEADY_WINDOW_S`` before ``t_s``."""
    change: Real = history.command_at(t_s)[1] - history.command_at(t_s - STEADY_WINDOW_S)[1]
    return change


def speed_change(history: CommandHistory, t_s: float) -> Real:
    """How much the v command changed over the ``SPEED_STEADY_S`` before ``t_s``."""
    change: Real = history.command_at(t_s)[0] - history.command_at(t_s - SPEED_STEADY_S)[0]
    return change


def turn_steady(history: CommandHistory, t_s: float) -> bool:
    """The ω command is steady: the heading observer may learn."""
    return bool(abs(turn_change(history, t_s)) <= STEADY_RADPS)


def speed_steady(history: CommandHistory, t_s: float) -> bool:
    """The v command is steady: the speed observer may learn."""
    return bool(abs(speed_change(history, t_s)) <= STEADY_MPS)


#: ĝ within this of 1 is taken as 1, beyond twice it is the estimate itself, and in
#: between it ramps from one to the other (continuous, and unbiased where it matters): pose
#: noise moves the estimate by a few tenths of a percent, a real scale error is percents
#: (ArduPilot Rover's speed loop settles 2 % high)
SCALE_DEADBAND = 0.01


def speed_scale_step(
    s_mp: Real,
    s_pp: Real,
    scale: Real,
    measured: tuple[Real, Real],
    predicted: tuple[Real, Real],
    forget: Real,
    bounds: tuple[float, float],
    xp: Any = SCALAR,
) -> tuple[Real, Real, Real]:
    """One window of the speed observer (the module's least squares, for one rover or
    many): (S_MP, S_PP, ĝ) after the measured displacement ``measured`` and the one the
    commands predict, ``predicted``; ĝ taken as 1 within ``SCALE_DEADBAND`` of it, as
    estimated beyond twice that, ramped in between; held while S_PP says nothing."""
    (mx, my), (px, py) = measured, predicted
    s_mp = forget * s_mp + mx * px + my * py
    s_pp = forget * s_pp + px * px + py * py
    informed = s_pp > _MIN_DISPLACEMENT_SQ
    g = s_mp / xp.where(informed, s_pp, 1.0)
    excess = g - 1.0
    ramp = (abs(excess) - SCALE_DEADBAND) / SCALE_DEADBAND
    shrunk = 1.0 + excess * xp.where(ramp < 0.0, 0.0, xp.where(ramp > 1.0, 1.0, ramp))
    low, high = bounds
    bounded = xp.where(shrunk < low, low, xp.where(shrunk > high, high, shrunk))
    return s_mp, s_pp, xp.where(informed, bounded, scale)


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
        frozen: bool = False,
    ) -> float:
        """ĝ after the pose (x, y, θ) measured at local time ``t_meas_s``; ``frozen``: ĝ
        is held and the window starts again after this pose (the speed command saturates or
        changes: a ramp the config does not know would read as a scale)."""
        if not (math.isfinite(x + y + theta) and math.isfinite(t_meas_s)):
            return self.scale
        poses = self._poses
        if frozen:
            poses.clear()
            poses.append((t_meas_s, x, y, theta))
            return self.scale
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
        forget = math.exp(-(t_meas_s - t0) / self.time_constant_s)
        self._s_mp, self._s_pp, self.scale = speed_scale_step(
            self._s_mp,
            self._s_pp,
            self.scale,
            (x - x0, y - y0),
            (px, py),
            forget,
            (self.min_scale, self.max_scale),
        )
        return float(self.scale)
