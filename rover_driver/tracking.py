"""A run as arrays (:class:`TrackingTrace`) and its summary figures (:class:`TrackingSummary`).

Shared by the offline simulation, and by the log tools once they read MCAP files, so a
run is summarised and plotted the same way wherever it came from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from rover_driver.control.double_loop import ControlOutput
from rover_driver.types import Pose2D, Reference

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

    @property
    def position_error_m(self) -> FloatArray:
        return np.hypot(self.x - self.x_ref, self.y - self.y_ref)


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


def wrap_to_pi_array(angles: FloatArray) -> FloatArray:
    wrapped: FloatArray = np.mod(angles + math.pi, 2.0 * math.pi) - math.pi
    wrapped[wrapped == -math.pi] = math.pi
    return wrapped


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
        final_heading_error_rad=float(wrap_to_pi_array(trace.theta - trace.theta_d)[-1]),
        max_abs_theta_d_rad=float(np.max(np.abs(wrap_to_pi_array(trace.theta_d)))),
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

    def add(
        self,
        t: float,
        error_m: float,
        heading_error_rad: float,
        theta_d: float,
        v: float,
        omega: float,
    ) -> None:
        if self.samples == 0:
            self._first_t = t
        self.samples += 1
        self._last_t = t
        self._sum_sq += error_m * error_m
        self._max_error = max(self._max_error, error_m)
        self._final_error = error_m
        self._final_heading_error = heading_error_rad
        self._max_theta_d = max(self._max_theta_d, abs(math.remainder(theta_d, 2.0 * math.pi)))
        self._max_v = max(self._max_v, abs(v))
        self._max_omega = max(self._max_omega, abs(omega))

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


class TraceBuilder:
    """Collects one row per control period and builds the :class:`TrackingTrace`."""

    def __init__(self) -> None:
        self._rows: list[tuple[float, ...]] = []

    def add(
        self,
        t: float,
        pose: Pose2D,
        reference: Reference,
        output: ControlOutput,
        v: float,
        omega: float,
    ) -> None:
        """One period at trajectory time ``t``: the measured pose and what came of it."""
        self._rows.append(
            (
                t,
                pose.x,
                pose.y,
                pose.theta,
                reference.x,
                reference.y,
                output.theta_d,
                output.theta_d_dot,
                output.theta_e,
                v,
                omega,
            )
        )

    def __len__(self) -> int:
        return len(self._rows)

    def build(self) -> TrackingTrace:
        columns = np.asarray(self._rows, dtype=np.float64).reshape(-1, 11).T
        return TrackingTrace(*columns)
