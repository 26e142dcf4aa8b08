"""The model-mismatch monitor: does the rover turn the way its commands say it should?

The cycle's model of the rover is the unicycle driven by the commands it sent, after
``actuator_delay_s`` and with no lag. A real drivetrain lags and ramps (ODrive's
``vel_ramp_rate``, ArduPilot's ATC_STR_ACC_MAX, any ESC) and the config may not say so.
Fed that rover, a controller tuned for the model turns too hard, and its heading
disturbance observer reads the shortfall as a disturbance and adds it to ω: windup, and
on the default before this module, divergence (RMS 2.4–17.7 m). This monitor measures the
rover's turn response instead of trusting the config.

Every ``SAMPLE_S`` it compares the heading change the rover made, Δθ_m, with the change
each candidate response model predicts from the commands sent (:class:`~rover_driver.
control.prediction.CommandHistory`): dead time d, then a turn ramp a (the rate moves
towards the command by at most a·dt: an acceleration limit), then a first-order lag τ, on
a grid (``DELAYS_S`` × (none, ``RAMPS_RADPS2``) × ``LAGS_S``, the configured model first)::

    Δθ_c = ∫ ω_c dt,   ω_c = lag_τ(ramp_a(ω_sent(t − d)))   (exact per held command)
    r_c  = wrap(Δθ_m) − Δθ_c                                 (rad)

and keeps, with forgetting λ = exp(−Δ/``WINDOW_S``), the least-squares misfit of each
candidate after the best heading disturbance that is constant or drifts linearly over the
window (a slope, a pulling wheel, a slowly varying disturbance: they add (c + c'·t)·Δ to
every sample and must not count as a lag), |c| within the heading observer's bound (a
ramp's step response is the configured model plus a disturbance that starts at the whole
step and drifts down: unbounded, it hid a 1 rad/s² ramp for a second)::

    J_c = S_rr − gᵀ M⁻¹ g,   g = [Σλ r·a, Σλ r·b],  M = [[Σλ a², Σλ a·b], [Σλ a·b, Σλ b²]]
    a = Δ,  b = Δ·(t_mid − t_now)

Pose noise costs every candidate alike, so only differences of misfit per sample count,
against ``MISMATCH_RMS_RAD``², each sustained ``SUSTAIN_S`` before the verdict changes:

* *mismatch*: the best candidate beats the configured model (its delay, τ = 0); the best
  is the rover's measured response;
* *match*: no candidate beats the configured model and it beats the median candidate
  (there was excitation: the commands changed enough to tell the models apart);
* in a mismatch, *match* again once the configured model beats the one measured;
* the measured candidate moves to a slower best only if that beats it by the same margin
  (in closed loop, once the gain is cut for the measured response, a slower candidate fits
  about as well: without this a 0.3 s lag walked up to 0.45 s and the aperiodic's RMS went
  from 44 to 76 mm);
* samples longer than ``SPARSE_SAMPLE_S`` (poses sparser than 10 Hz) need proportionally
  more: each turns further, and so does whatever the models leave out (at 5 Hz under the
  suite's heading disturbance an ideal rover read as a 0.45 s lag);
* a candidate with a ramp is taken over the best without one only if it beats it by
  ``RAMP_EVIDENCE`` × the evidence and itself fits within ``RAMP_FIT`` of it, and kept
  while it fits about as well (:meth:`ResponseMonitor._best`).

Without excitation (a steady command: every candidate predicts the same) the verdict
stands; it starts *unknown*. While a mismatch lasts the cycle (:mod:`rover_driver.control.
cycle`) freezes the heading observer (and drops the estimate it wound up), reports it ("the
rover responds slower than configured: measured delay ≈ d s, lag ≈ τ s") and keeps the
heading loop's gain below ``HEADING_RESPONSE_RATIO`` / T, T = d + τ, and below half the
critical gain of the measured response (:func:`fallback_gain_scale`; without that half, a
rover whose dead time dominates kept a limit cycle), and with it the position loop's
(:func:`~rover_driver.control.double_loop.cascade_position_scale`); behind a measured ramp
it also ramps the limiter's and the stopping bound's turn at it and keeps the gains within
it (:func:`~rover_driver.control.double_loop.turn_accel_gain_scale`).
:class:`DivergenceWatch` turns a tracking error that keeps growing into a failsafe, and
:class:`FollowWatch` one that the fallback keeps bounded but never brings in. Pure: times
come in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.prediction import CommandHistory
from rover_driver.control.xp import SCALAR, Real

Array = npt.NDArray[np.float64]
Index = npt.NDArray[np.intp]
Mask = npt.NDArray[np.bool_]

#: the monitor compares heading changes over intervals at least this long (s)
SAMPLE_S = 0.05
#: its memory (s): the misfits forget with this time constant
WINDOW_S = 0.6
#: one model must beat another by this much RMS per sample (rad) to count as evidence
MISMATCH_RMS_RAD = 0.008
#: ... per sample up to this long (s); longer samples (sparse poses) need more in proportion
SPARSE_SAMPLE_S = 0.1
#: ... for this long (s) before the verdict changes
SUSTAIN_S = 0.5
#: the candidate responses: dead times and first-order lags (s)
DELAYS_S = (0.0, 0.04, 0.08, 0.12)
LAGS_S = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.45)
#: ... and turn-acceleration limits (rad/s², after the dead time, no lag): a drivetrain that
#: ramps its turn rate (ArduPilot's ATC_STR_ACC_MAX, ODrive's vel_ramp_rate), steps of √2
RAMPS_RADPS2 = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)
#: a ramp replaces a lag only if it explains the heading this many times better (RMS, over
#: the evidence threshold) than the best lag: a rover that lags and whose wheel rims ramp
#: (the lagging CAN rover accelerating after its start) reads as a ramp by 2.6×, and the
#: ramp fallback then spiralled down (the limiter's ramp behind the lag read as an ever
#: slower ramp); a turn ramp alone (the envelope's 1 rad/s²) by 3.9–4.2×
RAMP_EVIDENCE = 3.0
#: ... and only if it explains the heading itself within this fraction of the evidence
#: threshold (RMS): a turn ramp alone fits within 0.002 rad, the lagging CAN rover's rim
#: ramp (shared with the speed as it accelerates) no better than 0.0045
RAMP_FIT = 0.5
#: the fallback keeps the heading loop's linear gain below this / T (T the measured
#: response time, s): the loop then crosses over near the actuator's own bandwidth instead
#: of ringing against its lag and dead time (2 measured best over the envelope, 1 and 0.7
#: reduced the gain more than the lag asked)
HEADING_RESPONSE_RATIO = 2.0
#: ... and below the critical gain of the measured response (dead time, lag) over this: a
#: gain margin of 2 (6 dB), as a servo loop is tuned
HEADING_GAIN_MARGIN = 2.0


#: the monitor's verdicts: no evidence yet, the configured model confirmed, a mismatch
UNKNOWN, MATCH, MISMATCH = "unknown", "match", "mismatch"


@dataclass(frozen=True, slots=True)
class Response:
    """A response model of the turn rate: dead time, then a first-order lag (s) or a
    turn-acceleration limit (rad/s², inf: none)."""

    delay_s: float
    lag_s: float
    ramp_radps2: float = math.inf

    @property
    def time_s(self) -> float:
        """T = d + τ: how long after a command the rover has mostly done it."""
        return self.delay_s + self.lag_s


def candidate_grid(configured_delay_s: float) -> tuple[Array, Array, Array]:
    """(delays, lags, ramps) of every candidate: the configured model (its delay, no lag,
    no ramp) first, then every dead time × turn ramp (none first) × lag."""
    grid = [(d, lag, a) for d in DELAYS_S for a in (math.inf, *RAMPS_RADPS2) for lag in LAGS_S]
    delays, lags, ramps = zip(*[(configured_delay_s, 0.0, math.inf), *grid], strict=True)
    return np.asarray(delays), np.asarray(lags), np.asarray(ramps)


def response_turns(
    slewed: Array, lagged: Array, omega: Array, duration_s: Any, ramps: Array, lags: Array
) -> tuple[Array, Array, Array]:
    """(∫ response dt, the ramp's state and the response at the end) of candidates that
    ramp towards a command ``omega`` held ``duration_s`` at most ``ramps`` (rad/s², inf: at
    once) from ``slewed``, behind first-order lags ``lags`` (s, 0: none) from ``lagged``:
    exact. The ramp moves δ = ±min(|ω − s|, a·D) in t_r = |δ|/a, then holds; the lag's
    response to a straight ramp u = s + (δ/t_r)·t is y = u − (δ/t_r)·τ + (y₀ − s +
    (δ/t_r)·τ)·e^{−t/τ}, to a level u the exponential approach."""
    gap = omega - slewed
    with np.errstate(invalid="ignore"):  # no ramp (inf) over 0 s: no rise
        reach = np.where(duration_s > 0.0, ramps * duration_s, 0.0)
    rise = np.minimum(np.abs(gap), reach)
    ramp_s = rise / ramps  # 0 where there is no ramp (a = inf)
    delta = np.copysign(rise, gap)
    level = slewed + delta
    ramping = ramp_s > 0.0
    lagging = lags > 0.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # the ramp phase, [0, t_r)
        k_tau = np.where(ramping & lagging, delta * lags / ramp_s, 0.0)  # (δ/t_r)·τ
        decay_r = np.where(lagging, np.exp(-ramp_s / lags), 0.0)
        start = lagged - slewed + k_tau
        ramp_lagged = slewed + delta - k_tau + start * decay_r
        ramp_turn = np.where(
            lagging,
            slewed * ramp_s + 0.5 * delta * ramp_s - delta * lags + start * lags * (1.0 - decay_r),
            (slewed + 0.5 * delta) * ramp_s,
        )
        after_ramp = np.where(ramping, np.where(lagging, ramp_lagged, level), lagged)
        turn = np.where(ramping, ramp_turn, 0.0)
        # the level phase, [t_r, D)
        hold_s = duration_s - ramp_s
        decay_h = np.where(lagging, np.exp(-hold_s / lags), 0.0)
        change = (after_ramp - level) * (1.0 - decay_h)
        turn = turn + level * hold_s + np.where(lagging, change * lags, 0.0)
        end = np.where(lagging, after_ramp - change, level)
    return turn, level, end


def predicted_turns(
    history: CommandHistory,
    from_s: float,
    to_s: float,
    response: tuple[Array, Array, Array],
    states: tuple[Array, Array],
) -> tuple[Array, tuple[Array, Array]]:
    """(Δθ of each rover's candidates over [from_s, to_s), their (ramp, response) states at
    to_s), shape (rovers, candidates): each candidate's delayed command through its ramp
    and lag (``response`` = (delays, lags, ramps)), exact per held command (a float, or one
    per rover), from the ``states`` at from_s.

    Every candidate at once, one held command after another: the k-th command a
    candidate's delayed window holds (its dead time shifts the window, so candidates of
    different dead times hold different commands, and some hold fewer: the rest of theirs
    last 0 s, which changes nothing)."""
    delays, lags, ramps = response
    slewed, lagged = states
    groups = [
        (delays == delay, history.segments(from_s - delay, to_s - delay))
        for delay in np.unique(delays).tolist()
    ]
    turned = np.zeros_like(lagged)
    for k in range(max(len(segments) for _, segments in groups)):
        duration = np.zeros(len(delays))
        omega = np.zeros_like(lagged)
        for which, segments in groups:
            if k < len(segments):
                held_s, _, held_omega = segments[k]
                duration[which] = held_s
                omega[:, which] = np.asarray(held_omega, dtype=float).reshape(-1, 1)
        part, slewed, lagged = response_turns(slewed, lagged, omega, duration, ramps, lags)
        turned += part
    return turned, (slewed, lagged)


_UNKNOWN, _MATCH, _MISMATCH = 0, 1, 2  # the verdicts as the arrays hold them
_VERDICTS = (UNKNOWN, MATCH, MISMATCH)


class ResponseMonitor:
    """The monitor (see the module doc) of ``rovers`` rovers at once, all measured at the
    same times (the batch simulator's); :meth:`update` once per pose. The cycle's one rover
    reads :attr:`mismatch`, :attr:`confirmed` and :attr:`measured`; the batch the arrays
    ``mismatches``, ``verdicts`` and :meth:`measured_response_s`."""

    def __init__(
        self,
        configured_delay_s: float,
        rovers: int = 1,
        disturbance_bound_radps: float = math.inf,
    ) -> None:
        self._delays, self._lags, self._ramps = candidate_grid(configured_delay_s)
        self.disturbance_bound_radps = disturbance_bound_radps
        self.configured = Response(configured_delay_s, 0.0)
        self.rovers = rovers
        self.reset()

    def reset(self) -> None:
        shape = (self.rovers, len(self._lags))
        self._lagged = np.zeros(shape)  # each candidate's turn rate (its lag's output)
        self._slewed = np.zeros(shape)  # ... and its ramp's state (the lag's input)
        self._s_rr = np.zeros(shape)
        self._s_ra = np.zeros(shape)  # Σ r·a, a = Δ: a constant disturbance
        self._s_rb = np.zeros(shape)  # Σ r·b, b = Δ·(t − now): one that drifts linearly
        self._s_aa = self._s_ab = self._s_bb = 0.0
        self._samples = 0.0  # Σλ: the forgetting sum of samples
        self._start: tuple[float, Array] | None = None  # (t, θ) of the interval's start
        self._since_s = np.full(self.rovers, np.nan)  # when a new verdict began (nan: none)
        self._measured_index = np.zeros(self.rovers, dtype=np.intp)  # 0: the configured
        self._shown = np.zeros(self.rovers, dtype=np.intp)  # the candidate :attr:`measured`
        self.excess_rms_rad = np.zeros(self.rovers)
        self.verdicts = np.full(self.rovers, _UNKNOWN)
        self.mismatches = np.zeros(self.rovers, dtype=bool)

    @property
    def mismatch(self) -> bool:
        return bool(self.mismatches[0])

    @property
    def confirmed(self) -> bool:
        """The configured model has been confirmed by the rover's response."""
        return bool(self.verdicts[0] == _MATCH)

    @property
    def verdict(self) -> str:
        return _VERDICTS[int(self.verdicts[0])]

    @property
    def measured(self) -> Response:
        """The response measured (the configured one unless the best beats it)."""
        i = int(self._shown[0])
        return Response(float(self._delays[i]), float(self._lags[i]), float(self._ramps[i]))

    def measured_response_s(self) -> tuple[Array, Array]:
        """(d, τ) of each rover's measured response."""
        delays: Array = self._delays[self._shown]
        lags: Array = self._lags[self._shown]
        return delays, lags

    def measured_ramps_radps2(self) -> Array:
        """Each rover's measured turn-acceleration limit (rad/s², inf: none measured)."""
        ramps: Array = self._ramps[self._shown]
        return ramps

    def measured_rates_radps(self) -> Array:
        """Each rover's turn rate at the last pose as its measured response has it (rad/s)."""
        rates: Array = self._lagged[np.arange(self.rovers), self._shown]
        return rates

    def update(self, theta_meas: Any, t_meas_s: float, history: CommandHistory) -> bool:
        """Take the heading ``theta_meas`` (one per rover) measured at local time
        ``t_meas_s``; True while the (first) rover's response departs from the configured
        model (:attr:`measured` says how)."""
        start = self._start
        if start is not None and 0.0 <= t_meas_s - start[0] < SAMPLE_S:
            return self.mismatch  # too soon to judge: nothing to do (most periods)
        theta = np.asarray(theta_meas, dtype=float).reshape(self.rovers)
        if not (np.all(np.isfinite(theta)) and math.isfinite(t_meas_s)):
            return self.mismatch
        if start is None or not 0.0 <= t_meas_s - start[0] <= WINDOW_S:
            self._start = (t_meas_s, theta)  # the first pose, or a gap: start again
            return self.mismatch
        turns, (self._slewed, self._lagged) = predicted_turns(
            history,
            start[0],
            t_meas_s,
            (self._delays, self._lags, self._ramps),
            (self._slewed, self._lagged),
        )
        self._start = (t_meas_s, theta)
        residual = wrap_to_pi(theta - start[1], np)[:, None] - turns
        self._judge(self._misfit(residual, t_meas_s - start[0]), t_meas_s)
        return self.mismatch

    def _misfit(self, residual: Array, gap_s: float) -> Array:
        """Each candidate's misfit per sample after this sample's residuals (module doc)."""
        # the regressors' time origin moves to now (b = a·(t − now) for every past sample)
        self._s_rb = self._s_rb - gap_s * self._s_ra
        self._s_bb = self._s_bb - 2.0 * gap_s * self._s_ab + gap_s * gap_s * self._s_aa
        self._s_ab = self._s_ab - gap_s * self._s_aa
        forget = math.exp(-gap_s / WINDOW_S)
        a, b = gap_s, -0.5 * gap_s * gap_s  # this sample: Δ, and Δ·(its middle − now)
        self._s_rr = forget * self._s_rr + residual * residual
        self._s_ra = forget * self._s_ra + residual * a
        self._s_rb = forget * self._s_rb + residual * b
        self._s_aa = forget * self._s_aa + a * a
        self._s_ab = forget * self._s_ab + a * b
        self._s_bb = forget * self._s_bb + b * b
        self._samples = forget * self._samples + 1.0
        s_aa, s_ab, s_bb, s_ra, s_rb = self._s_aa, self._s_ab, self._s_bb, self._s_ra, self._s_rb
        bound = self.disturbance_bound_radps
        det = s_aa * s_bb - s_ab * s_ab
        if det > 1e-18 * s_aa * s_bb:  # the disturbance c + c'·(t − now), |c| ≤ bound
            c = np.clip((s_bb * s_ra - s_ab * s_rb) / det, -bound, bound)
            drift = (s_rb - s_ab * c) / s_bb  # the best drift for that c
        else:  # one sample so far: only the constant
            c, drift = np.clip(s_ra / s_aa, -bound, bound), np.zeros_like(s_ra)
        fitted = (
            2.0 * (c * s_ra + drift * s_rb)
            - c * c * s_aa
            - 2.0 * c * drift * s_ab
            - drift * drift * s_bb
        )
        misfit: Array = (self._s_rr - fitted) / self._samples
        return misfit

    def _judge(self, misfit: Array, t_meas_s: float) -> None:
        """The verdicts after the misfits (the module doc's rules), rover by rover."""
        rows = np.arange(self.rovers)
        configured = misfit[:, 0]
        # a longer sample turns further, and so does any rate the models leave out: evidence
        # per sample scales with its length once poses come sparser than SPARSE_SAMPLE_S
        spread = max(1.0, self._s_aa / self._samples / (SPARSE_SAMPLE_S * SPARSE_SAMPLE_S))
        threshold = MISMATCH_RMS_RAD * MISMATCH_RMS_RAD * spread
        best = self._best(misfit, threshold)
        excess = np.maximum(configured - misfit[rows, best], 0.0)
        self.excess_rms_rad = np.sqrt(excess)
        differs = excess > threshold
        # a slower best replaces the measured one only if it beats it as clearly: in closed
        # loop a slower candidate fits about as well once the gain is cut for the measured
        # one, and would walk the estimate up the grid (a 0.3 s lag read as 0.45 s)
        current = misfit[rows, self._measured_index]
        better = (
            (self._measured_index == 0)
            | self._no_slower(best, self._measured_index)
            | (current - misfit[rows, best] > threshold)
        )
        self._measured_index = np.where(differs & better, best, self._measured_index)
        over = misfit[rows, self._measured_index] - configured > threshold
        excited = np.median(misfit, axis=1) - configured > threshold
        new = np.where(
            self.mismatches,
            np.where(over, _MATCH, _MISMATCH),
            np.where(differs, _MISMATCH, np.where(excited, _MATCH, self.verdicts)),
        )
        same = new == self.verdicts
        waiting = np.isnan(self._since_s)
        flip = ~same & ~waiting & (t_meas_s - self._since_s >= SUSTAIN_S)
        self.verdicts = np.where(flip, new, self.verdicts)
        self._since_s = np.where(same | flip, np.nan, np.where(waiting, t_meas_s, self._since_s))
        self.mismatches = self.verdicts == _MISMATCH
        self._shown = np.where(self.mismatches | differs, self._measured_index, 0)

    def _best(self, misfit: Array, threshold: float) -> Index:
        """Each rover's best candidate of the kind it has (without a ramp, or with one; the
        configured model has none). A ramp is taken only if it beats the best without by
        ``RAMP_EVIDENCE`` × the evidence and itself fits within ``RAMP_FIT`` of it; once
        taken it stays while it fits about as well (within the evidence). A rover that lags
        and ramps fits either about as well, and each change of kind moves the limiter, the
        gains and the heading observer."""
        rows = np.arange(self.rovers)
        ramp = np.isfinite(self._ramps)
        best_lag = np.argmin(np.where(ramp, np.inf, misfit), axis=1)
        best_ramp = np.argmin(np.where(ramp, misfit, np.inf), axis=1)
        lag_fit, ramp_fit = misfit[rows, best_lag], misfit[rows, best_ramp]
        ramping = ramp[self._measured_index]
        lead = lag_fit - ramp_fit  # how much better the best ramp fits
        clear = RAMP_EVIDENCE * RAMP_EVIDENCE * threshold
        explains = ramp_fit < RAMP_FIT * RAMP_FIT * threshold
        to_ramp = np.where(ramping, lead >= -threshold, (lead > clear) & explains)
        best: Index = np.where(to_ramp, best_ramp, best_lag)
        return best

    def _no_slower(self, new: Index, old: Index) -> Mask:
        """Candidates ``new`` of the same kind as ``old`` (both without a ramp, or both with
        one) and no slower: d + τ no longer, the ramp no lower."""
        time_s, a = self._delays + self._lags, self._ramps
        same_kind = np.isfinite(a[new]) == np.isfinite(a[old])
        no_slower: Mask = same_kind & (time_s[new] <= time_s[old]) & (a[new] >= a[old])
        return no_slower

    def report(self) -> str:
        m = self.measured
        if m.ramp_radps2 < math.inf:
            behind = f", behind a lag ≈ {m.lag_s:.2f} s" if m.lag_s > 0.0 else ""
            return (
                "the rover turns slower than configured: its turn rate ramps at ≈ "
                f"{m.ramp_radps2:.1f} rad/s² after a dead time ≈ {m.delay_s:.2f} s{behind} "
                f"(configured actuator_delay_s = {self.configured.delay_s:g} s, no ramp) — the "
                "fallback turns within it and slows both loops to it (docs/your-rover.md)"
            )
        faster = m.time_s < self.configured.delay_s  # (the configured delay overestimates it)
        return (
            f"the rover responds {'faster' if faster else 'slower'} than configured: measured "
            f"delay ≈ {m.delay_s:.2f} s, "
            f"lag ≈ {m.lag_s:.2f} s (configured actuator_delay_s = {self.configured.delay_s:g} "
            f"s, no lag) — set [controller] actuator_delay_s to about {m.delay_s + m.lag_s:.2f} "
            "s, their sum (docs/your-rover.md)"
        )


def critical_heading_gain(delay_s: Real, lag_s: Real, xp: Any = SCALAR) -> Real:
    """The gain K at which the heading loop θ̇ = K·(θ_d − θ) behind dead time d and a
    first-order lag τ starts to oscillate (its gain margin 1): the open loop
    K·e^{−sd} / (s·(τs + 1)) reaches −180° at ω_c, ω_c·d + atan(ω_c·τ) = π/2, where its gain
    is K / (ω_c·√(1 + (ω_c·τ)²)); so K_c = ω_c·√(1 + (ω_c·τ)²) (∞ without dead time: a
    lag alone never turns the phase that far). ω_c by bisection on (0, π/(2d)], where the
    left side grows from 0 past π/2; ``_BISECTIONS`` halvings. For one rover (floats) or
    many (``xp=numpy``)."""
    if xp is SCALAR:
        if delay_s <= 0.0:
            return math.inf
        low, high = 0.0, 0.5 * math.pi / delay_s
        for _ in range(_BISECTIONS):
            mid = 0.5 * (low + high)
            if mid * delay_s + math.atan(mid * lag_s) < 0.5 * math.pi:
                low = mid
            else:
                high = mid
        omega = 0.5 * (low + high)
        return omega * math.sqrt(1.0 + (omega * lag_s) ** 2)
    d = np.asarray(delay_s, dtype=float)
    tau = np.asarray(lag_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lows: Array = np.zeros_like(d)
        highs: Array = np.where(d > 0.0, 0.5 * math.pi / d, 1.0)
        for _ in range(_BISECTIONS):
            mids = 0.5 * (lows + highs)
            below = mids * d + np.arctan(mids * tau) < 0.5 * math.pi
            lows, highs = np.where(below, mids, lows), np.where(below, highs, mids)
        omegas = 0.5 * (lows + highs)
        return np.where(d > 0.0, omegas * np.sqrt(1.0 + (omegas * tau) ** 2), np.inf)


#: halvings of the bisection for ω_c: (π/2d)·2⁻⁴⁰, far below any meaning
_BISECTIONS = 40


def fallback_gain_scale(heading_gain: Real, delay_s: Real, lag_s: Real, xp: Any = SCALAR) -> Real:
    """The factor (≤ 1) on k3 and η3 that keeps the heading loop's linear gain K = k3 + η3/φ
    below ``HEADING_RESPONSE_RATIO`` / T (T = d + τ, the measured response time) and below
    the critical gain of the measured response over ``HEADING_GAIN_MARGIN``, for one rover
    (floats) or many (``xp=numpy``). The first bounds a lagging rover; the second a rover
    whose dead time dominates, where K = 2/T is already at its critical gain (d 0.12 s,
    τ 0.1 s: K_c = 9.6 against 2/T = 9.1; a pure 0.12 s delay: 13.1 against 16.7)."""
    time_s = delay_s + lag_s
    critical = critical_heading_gain(delay_s, lag_s, xp)
    if xp is SCALAR:
        if time_s <= 0.0 or heading_gain <= 0.0:
            return 1.0
        allowed = min(HEADING_RESPONSE_RATIO / time_s, critical / HEADING_GAIN_MARGIN)
        return min(1.0, allowed / heading_gain)
    with np.errstate(divide="ignore", invalid="ignore"):
        allowed = np.minimum(HEADING_RESPONSE_RATIO / time_s, critical / HEADING_GAIN_MARGIN)
        scale = np.minimum(1.0, allowed / heading_gain)
    return np.where((time_s > 0.0) & (heading_gain > 0.0), scale, 1.0)


#: the divergence watch compares the error with its value this long before (s)
DIVERGENCE_WINDOW_S = 3.0
#: ... and calls it growing past this factor
DIVERGENCE_GROWTH = 1.25


class DivergenceWatch:
    """A tracking error that keeps growing: above ``error_m`` ``DIVERGENCE_WINDOW_S`` ago and
    more than ``DIVERGENCE_GROWTH`` × that now (a rover that starts far behind a moving
    reference and catches up is not diverging while the gap first opens). The cycle reports it
    (``row.diverging``) and the service makes it a failsafe: a rover that cannot follow
    (whatever the fallback does) stops instead of running away. ``error_m = 0``: off."""

    def __init__(self, error_m: float) -> None:
        self.error_m = error_m
        self.reset()

    def reset(self) -> None:
        self._past: list[tuple[float, float]] = []  # (t, error), oldest first, thinned
        self.diverging = False

    def update(self, t_s: float, error_m: float) -> bool:
        if self.error_m <= 0.0 or not (math.isfinite(t_s) and math.isfinite(error_m)):
            return self.diverging
        past = self._past
        if past and t_s < past[-1][0]:
            past.clear()
        if not past or t_s - past[-1][0] >= 0.1 * DIVERGENCE_WINDOW_S:
            past.append((t_s, error_m))
        while len(past) > 1 and t_s - past[1][0] >= DIVERGENCE_WINDOW_S:
            past.pop(0)
        then_s, then_m = past[0]
        self.diverging = (
            then_m > self.error_m  # above the bound a whole window ago (not a start transient)
            and t_s - then_s >= DIVERGENCE_WINDOW_S
            and error_m > DIVERGENCE_GROWTH * then_m
        )
        return self.diverging


#: the follow watch averages the error over this long (s) ...
FOLLOW_WINDOW_S = 10.0


class FollowWatch:
    """A fallback that does not follow: while the mismatch monitor's fallback runs, a mean
    position error over the last ``FOLLOW_WINDOW_S`` above ``error_m`` whose second half is
    no smaller than its first (not converging) is a failsafe, as a growing one is
    (:class:`DivergenceWatch`). Behind the worst drivetrain of the envelope the ramp
    fallback keeps the error bounded, 0.35–0.54 m RMS, oscillating: no growth to see, and
    the rover never follows. A rover the fallback brings back (a far start, a transient)
    shrinks its error and is left alone. ``error_m = 0``: off. Pure: times come in."""

    def __init__(self, error_m: float) -> None:
        self.error_m = error_m
        self.reset()

    def reset(self) -> None:
        self._errors: deque[tuple[float, float]] = deque()  # (t, error) in the fallback
        self.stalled = False
        self.mean_m = 0.0

    def update(self, t_s: float, error_m: float, in_fallback: bool) -> bool:
        """True once the fallback has not followed for a whole window (it stays True)."""
        if self.stalled or self.error_m <= 0.0:
            return self.stalled
        errors = self._errors
        if not in_fallback or not (math.isfinite(t_s) and math.isfinite(error_m)):
            errors.clear()  # the window starts with the fallback
            return False
        if errors and t_s <= errors[-1][0]:
            errors.clear()
        errors.append((t_s, error_m))
        while t_s - errors[0][0] > FOLLOW_WINDOW_S:
            errors.popleft()
        if t_s - errors[0][0] < FOLLOW_WINDOW_S:
            return False
        middle_s = t_s - 0.5 * FOLLOW_WINDOW_S
        first = [e for t, e in errors if t < middle_s]
        second = [e for t, e in errors if t >= middle_s]
        self.mean_m = (sum(first) + sum(second)) / len(errors)
        shrinking = sum(second) / len(second) < sum(first) / len(first)
        self.stalled = self.mean_m > self.error_m and not shrinking
        return self.stalled
