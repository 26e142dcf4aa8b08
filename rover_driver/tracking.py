"""A run as arrays (:class:`TrackingTrace`) and its summary figures (:class:`TrackingSummary`).

Both are made from the tracked :class:`~rover_driver.control.cycle.ControlRow` s of a run,
wherever the rows came from (the offline simulation, the service, a log read back), so a
run is summarised and plotted the same way everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace

import numpy as np
import numpy.typing as npt

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.cycle import ControlRow

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TrackingTrace:
    """One sample per control period (SI units). ``theta`` is the measured heading (wrapped
    to (−π, π] as a vehicle reports it), ``theta_d`` the controller's desired heading
    (continuous in full mode)."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    x_ref: FloatArray
    y_ref: FloatArray
    theta_d: FloatArray
    theta_d_dot: FloatArray
    theta_e: FloatArray
    v: FloatArray
    omega: FloatArray
    #: trajectory times at which a failsafe interrupted tracking (the last tracked ``t``)
    failsafe_t: tuple[float, ...] = ()

    @property
    def position_error_m(self) -> FloatArray:
        return np.hypot(self.x - self.x_ref, self.y - self.y_ref)

    @classmethod
    def from_rows(cls, rows: Iterable[ControlRow]) -> TrackingTrace:
        """The tracked rows the controller accepted as a trace; ``t`` is the trajectory time;
        where a FAILSAFE period followed a tracked one, that row's ``t`` (``failsafe_t``)."""
        values = []
        failsafe_t: list[float] = []
        last_t: float | None = None  # the last tracked row's time, until a failsafe takes it
        for row in rows:
            if row.tracked and row.valid:
                values.append(tuple(getattr(row, name) for name in _TRACE_COLUMNS))
                last_t = row.trajectory_t
            elif row.state == "FAILSAFE" and last_t is not None:
                failsafe_t.append(last_t)
                last_t = None
        columns = np.asarray(values, dtype=np.float64).reshape(-1, len(_TRACE_COLUMNS)).T
        return replace(cls(*columns), failsafe_t=tuple(failsafe_t))


#: the ControlRow field behind each TrackingTrace field, in order
_TRACE_COLUMNS = (
    "trajectory_t",
    "x",
    "y",
    "theta",
    "x_ref",
    "y_ref",
    "theta_d",
    "theta_d_dot",
    "theta_e",
    "v",
    "omega",
)


@dataclass(frozen=True)
class TrackingSummary:
    """The figures ``rover-driver simulate`` prints; keys of its ``--json`` output."""

    rms_error_m: float
    max_error_m: float
    final_error_m: float
    final_heading_error_rad: float
    max_abs_theta_d_rad: float
    max_abs_v_mps: float
    max_abs_omega_radps: float
    duration_s: float
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def summarize(trace: TrackingTrace) -> TrackingSummary:
    """Summary figures of a trace. |θ_d| is taken wrapped to (−π, π], so it reads the same
    in both heading modes; the final heading error is θ − θ_d wrapped."""
    if trace.t.size == 0:
        raise ValueError("cannot summarise an empty trace")
    error = trace.position_error_m
    return TrackingSummary(
        rms_error_m=float(np.sqrt(np.mean(error**2))),
        max_error_m=float(np.max(error)),
        final_error_m=float(error[-1]),
        final_heading_error_rad=float(wrap_to_pi(trace.theta - trace.theta_d, np)[-1]),
        max_abs_theta_d_rad=float(np.max(np.abs(wrap_to_pi(trace.theta_d, np)))),
        max_abs_v_mps=float(np.max(np.abs(trace.v))),
        max_abs_omega_radps=float(np.max(np.abs(trace.omega))),
        duration_s=float(trace.t[-1] - trace.t[0]),
        samples=int(trace.t.size),
    )


def format_summary(summary: TrackingSummary) -> str:
    """The summary as aligned ``name  value unit`` lines for a terminal."""
    rows = [
        ("RMS position error", summary.rms_error_m, "m"),
        ("max position error", summary.max_error_m, "m"),
        ("final position error", summary.final_error_m, "m"),
        ("final heading error", summary.final_heading_error_rad, "rad"),
        ("max |θd|", summary.max_abs_theta_d_rad, "rad"),
        ("max |v|", summary.max_abs_v_mps, "m/s"),
        ("max |ω|", summary.max_abs_omega_radps, "rad/s"),
        ("duration", summary.duration_s, "s"),
    ]
    width = max(len(name) for name, _, _ in rows)
    lines = [f"{name:<{width}}  {value:>12.6g} {unit}" for name, value, unit in rows]
    lines.append(f"{'samples':<{width}}  {summary.samples:>12d}")
    return "\n".join(lines)


class TrackingStats:
    """The :class:`TrackingSummary` figures accumulated one sample at a time, in O(1)
    memory, for runs too long to keep a trace of (the service)."""

    def __init__(self) -> None:
        self.samples = 0
        self._sum_sq = 0.0
        self._max_error = 0.0
        self._final_error = math.nan
        self._final_heading_error = math.nan
        self._max_theta_d = 0.0
        self._max_v = 0.0
        self._max_omega = 0.0
        self._first_t = math.nan
        self._last_t = math.nan

    def add(self, row: ControlRow) -> None:
        """One period; only tracked ones the controller accepted count."""
        if not row.tracked or not row.valid:
            return
        t, theta_d = row.trajectory_t, row.theta_d
        assert t is not None and theta_d is not None and row.theta is not None
        assert row.x is not None and row.y is not None and row.x_ref is not None
        assert row.y_ref is not None
        error_m = math.hypot(row.x - row.x_ref, row.y - row.y_ref)
        if self.samples == 0:
            self._first_t = t
        self.samples += 1
        self._last_t = t
        self._sum_sq += error_m * error_m
        self._max_error = max(self._max_error, error_m)
        self._final_error = error_m
        self._final_heading_error = wrap_to_pi(row.theta - theta_d)
        self._max_theta_d = max(self._max_theta_d, abs(wrap_to_pi(theta_d)))
        self._max_v = max(self._max_v, abs(row.v))
        self._max_omega = max(self._max_omega, abs(row.omega))

    def summary(self) -> TrackingSummary:
        if self.samples == 0:
            raise ValueError("no tracking samples yet")
        return TrackingSummary(
            rms_error_m=math.sqrt(self._sum_sq / self.samples),
            max_error_m=self._max_error,
            final_error_m=self._final_error,
            final_heading_error_rad=self._final_heading_error,
            max_abs_theta_d_rad=self._max_theta_d,
            max_abs_v_mps=self._max_v,
            max_abs_omega_radps=self._max_omega,
            duration_s=self._last_t - self._first_t,
            samples=self.samples,
        )
