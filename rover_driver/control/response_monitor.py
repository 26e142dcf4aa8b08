"""The model-mismatch monitor: does the rover turn the way its commands say it should?

The cycle's model of the rover is the unicycle driven by the commands it sent, after
``actuator_delay_s`` and with no lag. A real drivetrain lags and ramps (ODrive's
``vel_ramp_rate``, ArduPilot's ATC_STR_ACC_MAX, any ESC) and the config may not say so.
Fed that rover, a controller tuned for the model turns too hard and its heading
disturbance observer reads the shortfall as a disturbance and adds it to ω — windup, and
on today's rovers divergence. This monitor measures the rover's turn response instead of
trusting the config.

Every ``SAMPLE_S`` (0.1 s: long enough that pose noise differenced over it is small) it
compares the heading change the rover made, Δθ_m, with the change each candidate response
model predicts from the commands sent (:class:`~rover_driver.control.prediction.
CommandHistory`): dead time d, then a first-order lag τ, on a grid (``DELAYS_S`` ×
``LAGS_S``)::

    Δθ_c = ∫ ω_c dt,   ω_c = lag_τ(ω_sent(t − d))       (exact per held command)
    r_c  = wrap(Δθ_m) − Δθ_c                             (rad)

and keeps, with forgetting λ = exp(−Δ/``WINDOW_S``), the least-squares misfit of each
candidate after the best heading disturbance that is constant or drifts linearly over the
window (a slope, a pulling wheel, the slowly varying disturbance the observer cancels:
they add (c + c'·t)·Δ to every sample and must not count as a lag)::

    J_c = S_rr − gᵀ M⁻¹ g,   g = [Σλ r·a, Σλ r·b],  M = [[Σλ a², Σλ a·b], [Σλ a·b, Σλ b²]]
    a = Δ,  b = Δ·(t_mid − t_now)

The best candidate is the rover's measured response. A *mismatch* is a best candidate
that explains the heading better than the configured model (d = ``actuator_delay_s``,
τ = 0) by more than ``MISMATCH_RMS_RAD`` per sample (so pose noise, which costs every
candidate alike, does not count), for ``SUSTAIN_S``. It clears after as long without.

The cycle reports the mismatch ("the rover responds slower than configured: delay ≈ d s,
lag ≈ τ s") and, while it lasts, runs the robust fallback: the heading disturbance
observer dropped and frozen (it would read the lag as a disturbance and wind up), the
heading gain below ``HEADING_RESPONSE_RATIO`` / T (:func:`fallback_gain_scale`), T = d + τ
the measured response time. Pure: times come in; scalars (one rover) or arrays
(``xp=numpy``) for the candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.prediction import CommandHistory

Array = npt.NDArray[np.float64]

#: the monitor compares heading changes over intervals at least this long (s)
SAMPLE_S = 0.1
#: its memory (s): the misfits forget with this time constant
WINDOW_S = 1.5
#: a best candidate must beat the configured model by this much RMS per sample (rad)
MISMATCH_RMS_RAD = 0.004
#: ... for this long (s) before it is a mismatch; it clears after as long without
SUSTAIN_S = 0.5
#: the candidate responses: dead times and first-order lags (s)
DELAYS_S = (0.0, 0.04, 0.08, 0.12)
LAGS_S = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.45)
#: the fallback keeps the heading loop's linear gain below this / T (T the measured
#: response time, s): a loop that crosses over below the actuator's own bandwidth keeps
#: about 45° of phase margin against its lag and dead time
HEADING_RESPONSE_RATIO = 1.0


@dataclass(frozen=True, slots=True)
class Response:
    """A response model: dead time and first-order lag of the turn rate (s)."""

    delay_s: float
    lag_s: float

    @property
    def time_s(self) -> float:
        """T = d + τ: how long after a command the rover has mostly done it."""
        return self.delay_s + self.lag_s


def candidate_grid(configured_delay_s: float) -> tuple[Array, Array]:
    """(delays, lags) of every candidate, the configured model (its delay, τ = 0) first."""
    delays = [configured_delay_s] + [d for d in DELAYS_S for _ in LAGS_S]
    lags = [0.0] + [lag for _ in DELAYS_S for lag in LAGS_S]
    return np.asarray(delays), np.asarray(lags)


def predicted_turns(
    history: CommandHistory,
    from_s: float,
    to_s: float,
    delays: Array,
    lags: Array,
    lagged: Array,
) -> tuple[Array, Array]:
    """(Δθ of each candidate over [from_s, to_s), the lag states at to_s): the exact
    first-order response of each candidate's delayed command, from the lag states
    ``lagged`` at from_s."""
    turns = np.zeros_like(lags)
    state = lagged.copy()
    with np.errstate(divide="ignore"):
        inverse = np.where(lags > 0.0, 1.0 / lags, np.inf)
    for delay in np.unique(delays):
        which = delays == delay
        f, inv, tau = state[which], inverse[which], lags[which]
        turned = np.zeros_like(f)
        for duration, _, omega in history.segments(from_s - delay, to_s - delay):
            decay = np.exp(-duration * inv)  # 0 for τ = 0: the command at once
            turned += omega * duration + (f - omega) * tau * (1.0 - decay)
            f = omega + (f - omega) * decay
        turns[which], state[which] = turned, f
    return turns, state


class ResponseMonitor:
    """The monitor of one rover (see the module doc); :meth:`update` once per pose."""

    def __init__(self, configured_delay_s: float) -> None:
        self._delays, self._lags = candidate_grid(configured_delay_s)
        self.configured = Response(configured_delay_s, 0.0)
        self.reset()

    def reset(self) -> None:
        n = len(self._lags)
        self._lagged = np.zeros(n)
        self._s_rr = np.zeros(n)
        self._s_ra = np.zeros(n)  # Σ r·a, a = Δ: a constant disturbance
        self._s_rb = np.zeros(n)  # Σ r·b, b = Δ·(t − now): one that drifts linearly
        self._s_aa = self._s_ab = self._s_bb = 0.0
        self._samples = 0.0  # Σλ: the forgetting sum of samples
        self._start: tuple[float, float] | None = None  # (t, θ) of the interval's start
        self._since_s: float | None = None  # when the best began to differ (or agree)
        self.measured = self.configured
        self.excess_rms_rad = 0.0
        self.mismatch = False

    def update(self, theta_meas: float, t_meas_s: float, history: CommandHistory) -> bool:
        """Take the heading ``theta_meas`` measured at local time ``t_meas_s``; True while
        the rover's response departs from the configured model (:attr:`measured` says
        how)."""
        if not (math.isfinite(theta_meas) and math.isfinite(t_meas_s)):
            return self.mismatch
        start = self._start
        if start is None or not 0.0 <= t_meas_s - start[0] <= WINDOW_S:
            self._start = (t_meas_s, theta_meas)  # the first pose, or a gap: start again
            return self.mismatch
        gap_s = t_meas_s - start[0]
        if gap_s < SAMPLE_S:
            return self.mismatch
        turns, self._lagged = predicted_turns(
            history, start[0], t_meas_s, self._delays, self._lags, self._lagged
        )
        residual = wrap_to_pi(theta_meas - start[1]) - turns
        # the regressors' time origin moves to now (b = a·(t − now) for every past sample)
        h = gap_s
        self._s_rb = self._s_rb - h * self._s_ra
        self._s_bb = self._s_bb - 2.0 * h * self._s_ab + h * h * self._s_aa
        self._s_ab = self._s_ab - h * self._s_aa
        forget = math.exp(-gap_s / WINDOW_S)
        a, b = gap_s, -0.5 * gap_s * gap_s  # this sample: Δ, and Δ·(its middle − now)
        self._s_rr = forget * self._s_rr + residual * residual
        self._s_ra = forget * self._s_ra + residual * a
        self._s_rb = forget * self._s_rb + residual * b
        self._s_aa = forget * self._s_aa + a * a
        self._s_ab = forget * self._s_ab + a * b
        self._s_bb = forget * self._s_bb + b * b
        self._samples = forget * self._samples + 1.0
        self._start = (t_meas_s, theta_meas)
        # the misfit after the best disturbance c + c'·(t − now): S_rr − gᵀM⁻¹g
        det = self._s_aa * self._s_bb - self._s_ab * self._s_ab
        if det > 1e-18 * self._s_aa * self._s_bb:
            fitted = (
                self._s_bb * self._s_ra * self._s_ra
                - 2.0 * self._s_ab * self._s_ra * self._s_rb
                + self._s_aa * self._s_rb * self._s_rb
            ) / det
        else:  # one sample so far: only the constant
            fitted = self._s_ra * self._s_ra / self._s_aa
        misfit = self._s_rr - fitted
        best = int(np.argmin(misfit))
        excess = max(float(misfit[0] - misfit[best]), 0.0) / self._samples
        self.excess_rms_rad = math.sqrt(excess)
        differs = self.excess_rms_rad > MISMATCH_RMS_RAD
        if differs != self.mismatch:
            if self._since_s is None:
                self._since_s = t_meas_s
            elif t_meas_s - self._since_s >= SUSTAIN_S:
                self.mismatch, self._since_s = differs, None
        else:
            self._since_s = None
        if differs:
            self.measured = Response(float(self._delays[best]), float(self._lags[best]))
        elif not self.mismatch:
            self.measured = self.configured
        return self.mismatch

    def report(self) -> str:
        m = self.measured
        return (
            f"the rover responds slower than configured: measured delay ≈ {m.delay_s:.2f} s, "
            f"lag ≈ {m.lag_s:.2f} s (configured actuator_delay_s = {self.configured.delay_s:g} "
            "s, no lag) — run `rover-driver identify` or set [controller] actuator_delay_s"
        )


def fallback_gain_scale(heading_gain: float, response: Response) -> float:
    """The factor (≤ 1) on k3 and η3 that keeps the heading loop's linear gain K = k3 + η3/φ
    below ``HEADING_RESPONSE_RATIO`` / T."""
    if response.time_s <= 0.0 or heading_gain <= 0.0:
        return 1.0
    return min(1.0, HEADING_RESPONSE_RATIO / response.time_s / heading_gain)


#: the divergence watch compares the error with its value this long before (s)
DIVERGENCE_WINDOW_S = 3.0
#: ... and calls it growing past this factor
DIVERGENCE_GROWTH = 1.25


class DivergenceWatch:
    """A tracking error that keeps growing: above ``error_m`` and more than
    ``DIVERGENCE_GROWTH`` × what it was ``DIVERGENCE_WINDOW_S`` before. The cycle reports it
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
            error_m > self.error_m
            and t_s - then_s >= DIVERGENCE_WINDOW_S
            and error_m > DIVERGENCE_GROWTH * then_m
        )
        return self.diverging
