"""Fit a rover's actuator response to a recording: the maths of ``rover-driver identify``.

One channel (forward speed, or turn rate) at a time, in the model forms the project
already uses (:mod:`rover_driver.control.drivetrain`, :mod:`sim_bridge.ardupilot_response`,
``../shared/data/ardupilot-rover-skid/summary.md``)::

    command → dead time → slew limit (accel while |·| grows, decel while it shrinks)
            → gain → first-order lag τ, or second-order lag (ωn, ζ) → response

:func:`respond` is the model driven by a zero-order hold of commands and sampled at given
times (a fine grid of ``grid_dt_s``; the dead time shifts the output, interpolated, so the
response is continuous in it and a least-squares fit can move it);
:func:`fit_channel` fits it by bounded nonlinear least squares (SciPy's ``least_squares``,
trust-region reflective) from several starts, on the samples a mask selects, so the rest
can score it (:func:`score`: RMS as a share of the recorded range, on data the fit did not
see). Pure: arrays in, numbers out, no clock and no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rover_driver.extras import need

__all__ = [
    "ChannelFit",
    "ChannelModel",
    "Recording",
    "fit_channel",
    "rates_from_poses",
    "respond",
    "score",
]

#: the model's grid step (s): fine against a 40–100 Hz pose stream and a 20 ms loop
GRID_DT_S = 0.002
#: every start of the fit runs this many evaluations on a grid this coarse (s) first
COARSE_GRID_DT_S = 0.005
COARSE_EVALUATIONS = 40
#: a slew limit fitted above this many times the largest slope the record shows was never
#: reached: the response is not slew-limited in it ("no limit seen", ``inf``)
UNSEEN_LIMIT_FACTOR = 3.0
#: bounds of the fitted parameters (SI): wide, so a bound that binds says "not seen"
_BOUNDS = {
    "delay_s": (0.0, 1.0),
    "accel": (0.02, 200.0),
    "decel": (0.02, 200.0),
    "gain": (0.2, 5.0),
    "time_constant_s": (0.0005, 5.0),
    "natural_frequency_radps": (0.5, 300.0),
    "damping": (0.02, 5.0),
}

#: the size of a typical step in each parameter (the least-squares' x_scale)
_SCALES = {
    "delay_s": 0.01,
    "accel": 0.1,
    "decel": 0.1,
    "gain": 0.01,
    "time_constant_s": 0.01,
    "natural_frequency_radps": 1.0,
    "damping": 0.02,
}


@dataclass(frozen=True, slots=True)
class ChannelModel:
    """One channel's response. ``natural_frequency_radps > 0``: second order (ωn, ζ),
    else first order (``time_constant_s``; 0: none). Slew limits ``inf``: none."""

    delay_s: float = 0.0
    accel: float = math.inf  # per s, while |value| grows or changes sign
    decel: float = math.inf  # per s, while |value| shrinks
    gain: float = 1.0
    time_constant_s: float = 0.0
    natural_frequency_radps: float = 0.0
    damping: float = 1.0

    @property
    def second_order(self) -> bool:
        return self.natural_frequency_radps > 0.0

    @property
    def equivalent_delay_s(self) -> float:
        """Dead time plus the lag's low-frequency delay (τ, or 2ζ/ωn): the one delay a
        controller that models only a dead time (``actuator_delay_s``) should be told."""
        if self.second_order:
            return self.delay_s + 2.0 * self.damping / self.natural_frequency_radps
        return self.delay_s + self.time_constant_s


@dataclass(frozen=True)
class Recording:
    """One channel of a recording: the commands as sent (a zero-order hold: ``command_t``
    the send times, s) and the measured response at ``sample_t`` (s, the same clock).

    ``differenced``: the response is not measured at each instant but is the central
    difference of a measured integral (rates from poses, :func:`rates_from_poses`): the
    model is then read through the same difference of its own integral at the same
    times, so it is compared like with like (at a 25–100 Hz pose rate the difference
    leads a response's onset by about half a sample and flattens a ringing loop)."""

    command_t: np.ndarray
    command: np.ndarray
    sample_t: np.ndarray
    response: np.ndarray
    differenced: bool = False

    def __post_init__(self) -> None:
        if len(self.command_t) != len(self.command) or len(self.sample_t) != len(self.response):
            raise ValueError("times and values differ in length")
        if len(self.command_t) == 0 or len(self.sample_t) < 3:
            raise ValueError("a recording needs commands and at least 3 samples")
        for name in ("command_t", "command", "sample_t", "response"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} has non-finite values")
        if np.any(np.diff(self.command_t) < 0.0) or np.any(np.diff(self.sample_t) <= 0.0):
            raise ValueError("times must increase")


def _held_means(rec: Recording, grid_t: np.ndarray) -> np.ndarray:
    """The mean of the command hold over each grid step [grid_t[k], grid_t[k + 1]): the
    command itself within one held value, else from its running integral (zero before the
    first command, the last one held after it). A command that repeats the one before it
    changes nothing: merged first, so a step that straddles only a repeat is held exactly
    (commands sent off the grid would otherwise make every step its own slew run)."""
    changes = np.concatenate([[True], np.diff(rec.command) != 0.0])
    t, command = rec.command_t[changes], rec.command[changes]
    end = max(float(grid_t[-1]), float(t[-1])) + 1.0
    knots = np.concatenate([t, [end]])
    integral = np.concatenate([[0.0], np.cumsum(command * np.diff(knots))])
    means = np.diff(np.interp(grid_t, knots, integral, left=0.0)) / np.diff(grid_t)
    # exact within one held command (no rounding: the slew limit works run by run)
    first = np.searchsorted(t, grid_t[:-1], side="right") - 1
    last = np.searchsorted(t, grid_t[1:], side="left") - 1
    held = np.where(first >= 0, command[np.maximum(first, 0)], 0.0)
    return np.where(first == last, held, means)


def _slew(
    target: np.ndarray, accel: float, decel: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """A continuous slew limit along a sequence of held targets, one per step of ``dt``:
    the ramp's mean over each step, and its value at each step's end. It moves at most
    ``accel`` per s while |value| grows (or its sign changes), ``decel`` while it shrinks;
    as ArduPilot's attitude control.

    Run by run of equal targets: within one the rate is fixed (moving towards a target of
    larger magnitude, or across zero towards it, grows all the way; towards a smaller one
    of the same sign shrinks all the way), so each run is one vectorised ramp. A lag is
    driven by the mean: a ramp taken whole at each step's start leads by half a step (a
    millisecond of dead time on a 2 ms grid)."""
    out, ends = np.empty_like(target), np.empty_like(target)
    edges = np.concatenate([[0], np.flatnonzero(np.diff(target)) + 1, [len(target)]])
    current = 0.0  # the ramp's value at the run's start
    for i, j in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
        goal = float(target[i])
        gap = abs(goal - current)
        rate = accel if (abs(goal) > abs(current) or current * goal < 0.0) else decel
        if gap == 0.0 or math.isinf(rate):
            out[i:j] = ends[i:j] = goal
            current = goal
            continue
        reach_s = gap / rate
        # ∫₀ᵀ min(rate·s, gap) ds at each step's end, T = k·dt
        end_s = dt * np.arange(0, j - i + 1)
        area = np.where(end_s <= reach_s, 0.5 * rate * end_s**2, gap * end_s - 0.5 * gap * reach_s)
        sign = math.copysign(1.0, goal - current)
        out[i:j] = current + sign * np.diff(area) / dt
        ends[i:j] = current + sign * np.minimum(rate * end_s[1:], gap)
        current = float(ends[j - 1])
    return out, ends


def _lag(model: ChannelModel, limited: np.ndarray, ends: np.ndarray, dt: float) -> np.ndarray:
    """The linear lag's response at the grid points to ``limited`` held over each step
    (exact zero-order-hold discretisation), starting at rest; with no lag, the input's
    value at each step's end (``ends``)."""
    signal = need("scipy.signal", "identify", "rover-driver identify")
    x = model.gain * limited
    if model.second_order:
        wn, zeta = model.natural_frequency_radps, model.damping
        num, den, _ = signal.cont2discrete(([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]), dt)
        y = signal.lfilter(np.ravel(num), den, x)
    elif model.time_constant_s > 0.0:
        a = math.exp(-dt / model.time_constant_s)
        y = signal.lfilter([0.0, 1.0 - a], [1.0, -a], x)
    else:
        y = np.concatenate([[0.0], model.gain * ends[:-1]])
    return np.asarray(y, dtype=float)


def respond(rec: Recording, model: ChannelModel, grid_dt_s: float = GRID_DT_S) -> np.ndarray:
    """The model's response to ``rec``'s commands at ``rec.sample_t``, from rest.

    The slew limit and the lag are time-invariant, so the dead time commutes with them: the
    undelayed response is computed on the grid and read ``delay_s`` late (interpolated), so
    the response moves smoothly with the dead time (delaying the input instead hides a
    fraction of a grid step behind the slew limit's first step)."""
    start = min(float(rec.command_t[0]), float(rec.sample_t[0]))
    steps = math.ceil((float(rec.sample_t[-1]) - start) / grid_dt_s) + 2
    grid_t = start + grid_dt_s * np.arange(steps + 1)
    held = _held_means(rec, grid_t)  # one per step
    limited, ends = _slew(held, model.accel, model.decel, grid_dt_s)
    y = _lag(model, limited, ends, grid_dt_s)  # y[k]: at grid_t[k] (after k - 1 steps' inputs)
    at_grid = np.concatenate([y, [y[-1]]])
    read_t = rec.sample_t - model.delay_s
    if not rec.differenced:
        response: np.ndarray = np.interp(read_t, grid_t, at_grid, left=0.0)
        return response
    # the integral of the (piecewise linear) response, read late, then differenced as the
    # recording was
    integral = np.concatenate([[0.0], np.cumsum(0.5 * grid_dt_s * (at_grid[1:] + at_grid[:-1]))])
    return np.asarray(np.gradient(np.interp(read_t, grid_t, integral, left=0.0), rec.sample_t))


def score(rec: Recording, model: ChannelModel, mask: np.ndarray | None = None) -> float:
    """RMS of (model − recorded) on the masked samples as a share of their range."""
    keep = np.ones(len(rec.sample_t), bool) if mask is None else mask
    error = respond(rec, model)[keep] - rec.response[keep]
    span = float(np.ptp(rec.response[keep])) if keep.sum() > 1 else 0.0
    rms = float(np.sqrt(np.mean(error**2)))
    return rms / span if span > 0.0 else math.inf


@dataclass(frozen=True)
class ChannelFit:
    """A fitted channel: the model, its RMS (signal units) and share of the range on the
    samples it was fitted on, and whether each slew limit was seen at all."""

    model: ChannelModel
    rms: float
    share: float
    accel_seen: bool
    decel_seen: bool
    evaluations: int


_FIRST_ORDER = ("delay_s", "accel", "decel", "gain", "time_constant_s")
_SECOND_ORDER = ("delay_s", "accel", "decel", "gain", "natural_frequency_radps", "damping")


def _starts(second_order: bool, slope: float) -> list[dict[str, float]]:
    limit = max(slope, 0.05)
    base = {"accel": limit, "decel": limit, "gain": 1.0}
    delays = (0.0, 0.05, 0.15)
    if second_order:
        lags = [
            {"natural_frequency_radps": w, "damping": z}
            for w, z in ((30.0, 0.2), (8.0, 0.8), (3.0, 1.0))
        ]
    else:
        lags = [{"time_constant_s": tau} for tau in (0.02, 0.15, 0.6)]
    return [{**base, "delay_s": d, **lag} for d in delays for lag in lags]


def fit_channel(
    parts: Sequence[tuple[Recording, np.ndarray | None]],
    *,
    second_order: bool,
    fixed: dict[str, float] | None = None,
    starts: Sequence[dict[str, float]] | None = None,
) -> ChannelFit:
    """The model of the recordings ``parts`` (each with the mask of the samples to fit on;
    None: all) in the given form, by least squares from several starts, the best kept.
    ``fixed`` holds parameters out of the fit (say ``{"gain": 1.0}``)."""
    optimize = need("scipy.optimize", "identify", "rover-driver identify")
    masked = [
        (rec, np.ones(len(rec.sample_t), bool) if mask is None else np.asarray(mask, bool))
        for rec, mask in parts
    ]
    masked = [_up_to_last(rec, keep) for rec, keep in masked if keep.any()]
    if sum(int(keep.sum()) for _, keep in masked) < 3:
        raise ValueError("fewer than 3 samples to fit on")
    fixed = dict(fixed or {})
    names = [n for n in (_SECOND_ORDER if second_order else _FIRST_ORDER) if n not in fixed]
    lower = np.array([_BOUNDS[n][0] for n in names])
    upper = np.array([_BOUNDS[n][1] for n in names])
    scale = np.array([_SCALES[n] for n in names])
    slope = max(_max_slope(rec, keep) for rec, keep in masked)
    evaluations = 0

    def model_of(x: np.ndarray) -> ChannelModel:
        return ChannelModel(**{**fixed, **dict(zip(names, x.tolist(), strict=True))})

    def errors(model: ChannelModel, grid_dt_s: float = GRID_DT_S) -> np.ndarray:
        return np.concatenate(
            [(respond(rec, model, grid_dt_s) - rec.response)[keep] for rec, keep in masked]
        )

    def solve(
        x0: np.ndarray, grid_dt_s: float, max_nfev: int, tol: float = 1e-8
    ) -> tuple[float, np.ndarray]:
        nonlocal evaluations

        def residuals(x: np.ndarray) -> Any:
            return errors(model_of(x), grid_dt_s)

        result = optimize.least_squares(
            residuals,
            x0,
            bounds=(lower, upper),
            x_scale=scale,
            diff_step=1e-3,
            max_nfev=max_nfev,
            ftol=tol,
            xtol=tol,
            gtol=tol,
        )
        evaluations += int(result.nfev)
        return float(result.cost), result.x

    # every start briefly on a coarse grid, then the best one to the end on the fine grid
    best: tuple[float, np.ndarray] | None = None
    for start in starts or _starts(second_order, slope):
        x0 = np.clip([start.get(n, 1.0) for n in names], lower * 1.0001, upper * 0.9999)
        trial = solve(x0, COARSE_GRID_DT_S, COARSE_EVALUATIONS)
        if best is None or trial[0] < best[0]:
            best = trial
    assert best is not None
    best = solve(np.clip(best[1], lower * 1.0001, upper * 0.9999), GRID_DT_S, 400, 1e-12)
    assert best is not None
    model = model_of(best[1])
    seen_limit = UNSEEN_LIMIT_FACTOR * max(slope, 1e-9)
    accel_seen, decel_seen = model.accel <= seen_limit, model.decel <= seen_limit
    model = replace(
        model,
        accel=model.accel if accel_seen else math.inf,
        decel=model.decel if decel_seen else math.inf,
    )
    error = errors(model)
    rms = float(np.sqrt(np.mean(error**2)))
    span = float(np.ptp(np.concatenate([rec.response[keep] for rec, keep in masked])))
    return ChannelFit(
        model, rms, rms / span if span else math.inf, accel_seen, decel_seen, evaluations
    )


def _up_to_last(rec: Recording, keep: np.ndarray) -> tuple[Recording, np.ndarray]:
    """``rec`` without the samples after the last one kept: the model need not run on."""
    # a differenced response keeps the sample after: the last one's difference is central
    n = min(int(np.flatnonzero(keep)[-1]) + 1 + int(rec.differenced), len(keep))
    if n == len(keep):
        return rec, keep
    return replace(rec, sample_t=rec.sample_t[:n], response=rec.response[:n]), keep[:n]


def _max_slope(rec: Recording, keep: np.ndarray) -> float:
    """The largest |d response / dt| over 5 samples (central) where ``keep`` holds."""
    t, y = rec.sample_t, rec.response
    if len(t) < 6:
        return float(np.max(np.abs(np.diff(y) / np.diff(t))))
    slopes = np.abs((y[5:] - y[:-5]) / (t[5:] - t[:-5]))
    inside = keep[5:] & keep[:-5]
    return float(np.max(slopes[inside])) if inside.any() else float(np.max(slopes))


def rates_from_poses(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Forward speed and turn rate at each pose from central differences of the poses
    (one-sided at the ends): ``((Δx cos θ + Δy sin θ) / Δt, Δθ (unwrapped) / Δt)``."""
    if len(t) < 3:
        raise ValueError("at least 3 poses")
    heading = np.unwrap(theta)
    speed = (np.gradient(x, t) * np.cos(heading)) + (np.gradient(y, t) * np.sin(heading))
    return speed, np.gradient(heading, t)
