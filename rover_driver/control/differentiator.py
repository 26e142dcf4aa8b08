"""The paper's linear second-order differentiator (eq. 23), discretised exactly.

Continuous time, input n(t)::

    ẋ1 = x2
    ẋ2 = −2R²(x1 − n) − R·x2        y = x2 ≈ ṅ

The poles are −R/2 ± j·R·√7/2 for every R > 0 (damping 1/(2√2), natural frequency √2·R),
so the transition matrix Φ(dt) = e^{A·dt} has the closed form used below. With the input
held constant over a step (zero-order hold) the update

    e  = x1 − n
    e' = Φ11·e + Φ12·x2,   x2' = Φ21·e + Φ22·x2,   x1' = n + e'

is the *exact* solution of eq. 23 over the step, so it is stable at every dt (forward
Euler is stable only for R·dt < 1/2, i.e. above 200 Hz with R = 100).

Two outputs are offered:

* ``zoh``: y = x2 at the end of the step. Exact for the continuous system driven by a
  staircase, but at low rates (R·dt ≳ 1) x2 has mostly decayed again by the end of each
  step, so a ramp's slope reads low (≈ 0.3 of it at R = 100, 50 Hz).
* ``interval_average`` (default): y = (x1' − x1)/dt, the mean of x2 over the step of the
  same exact solution. For a ramp it equals the slope at every rate once the transient has
  gone; at R·dt ≫ 1 it tends to the backward difference, at R·dt ≪ 1 to x2.

``forward_euler`` is kept only so benchmarks and tests can show why it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from rover_driver.control.xp import SCALAR, Real
from rover_driver.params import param


class Discretisation(StrEnum):
    ZOH = "zoh"
    INTERVAL_AVERAGE = "interval_average"
    FORWARD_EULER = "forward_euler"


class InitialState(StrEnum):
    ZERO = "zero"  # the paper: x1(0) = x2(0) = 0
    FIRST_INPUT = "first_input"  # x1(0) = n(0), x2(0) = 0: no start-up spike
    AUTO = "auto"  # chosen by the controller's mode (paper → zero, full → first_input)


@dataclass(frozen=True, slots=True)
class DifferentiatorParams:
    bandwidth_R: float = param(  # noqa: N815 - R is the paper's name
        100.0,
        unit="1/s",
        gt=0.0,
        le=10_000.0,
        description="R of eq. 23; poles at −R/2 ± j·R·√7/2",
    )
    initial_state: str = param(
        InitialState.AUTO.value,
        choices=tuple(s.value for s in InitialState),
        description="zero (the paper), first_input (no start-up spike), auto (by mode)",
    )
    discretisation: str = param(
        Discretisation.INTERVAL_AVERAGE.value,
        choices=(Discretisation.ZOH.value, Discretisation.INTERVAL_AVERAGE.value),
        description="exact zero-order hold with x2 output, or its interval-average derivative",
    )


@dataclass(frozen=True, slots=True)
class Transition:
    """Φ(dt) = e^{A·dt} of eq. 23 (floats, or arrays of one entry per rover)."""

    phi11: Real
    phi12: Real
    phi21: Real
    phi22: Real

    def step(self, x1: Real, x2: Real, signal: Real) -> tuple[Real, Real]:
        """(x1', x2') after one step with ``signal`` held: e = x1 − n,
        x1' = n + Φ11·e + Φ12·x2, x2' = Φ21·e + Φ22·x2 (the exact solution of eq. 23)."""
        p: Any = self
        error: Any = x1 - signal
        return signal + p.phi11 * error + p.phi12 * x2, p.phi21 * error + p.phi22 * x2


def transition(bandwidth_R: Real, dt: float, xp: Any = SCALAR) -> Transition:
    """Closed-form e^{A·dt} for A = [[0, 1], [−2R², −R]]:
    e^{At} = e^{σt}·(cos(ω_d t)·I + sin(ω_d t)/ω_d·(A − σI)), σ = −R/2, ω_d = R√7/2.
    ``xp``: numpy for an array of R (see :mod:`rover_driver.control.xp`)."""
    R: Any = bandwidth_R
    sigma = -0.5 * R
    omega_d = 0.5 * math.sqrt(7.0) * R
    decay = xp.exp(sigma * dt)
    c = xp.cos(omega_d * dt)
    s_over_w = xp.sin(omega_d * dt) / omega_d
    a = 2.0 * R * R
    half_b = 0.5 * R
    return Transition(
        phi11=decay * (c + half_b * s_over_w),
        phi12=decay * s_over_w,
        phi21=-a * decay * s_over_w,
        phi22=decay * (c - half_b * s_over_w),
    )


class LinearDifferentiator:
    """Estimates the derivative of a sampled signal; call :meth:`update` once per step."""

    __slots__ = (
        "_R",
        "_cached_dt",
        "_discretisation",
        "_initial_state",
        "_phi",
        "_started",
        "derivative",
        "x1",
        "x2",
    )

    def __init__(
        self,
        bandwidth_R: float = 100.0,
        *,
        initial_state: InitialState = InitialState.FIRST_INPUT,
        discretisation: Discretisation = Discretisation.INTERVAL_AVERAGE,
    ) -> None:
        if not (math.isfinite(bandwidth_R) and bandwidth_R > 0.0):
            raise ValueError(f"bandwidth_R must be finite and > 0, got {bandwidth_R!r}")
        if initial_state is InitialState.AUTO:
            raise ValueError("initial_state 'auto' must be resolved by the caller")
        self._R = bandwidth_R
        self._initial_state = initial_state
        self._discretisation = discretisation
        self._cached_dt = -1.0
        self._phi: Transition = transition(bandwidth_R, 0.0)
        self.reset()

    def reset(self, value: float | None = None) -> None:
        """Forget the past. With ``value``, start tracking it at rest (x1 = value, x2 = 0);
        without, the next input initialises the state as ``initial_state`` says."""
        self.x2 = 0.0
        self.derivative = 0.0
        if value is None:
            self.x1 = 0.0
            self._started = False
        else:
            self.x1 = value
            self._started = True

    def update(self, signal: float, dt: float) -> float:
        """Feed the input sampled now, held for the coming ``dt`` seconds; returns dn/dt.

        ``dt <= 0`` (or non-finite) leaves the state alone and returns the last estimate.
        """
        if not self._started:
            self._started = True
            if self._initial_state is InitialState.FIRST_INPUT:
                self.x1 = signal
        if not (dt > 0.0 and math.isfinite(dt)):
            return self.derivative
        if self._discretisation is Discretisation.FORWARD_EULER:
            x1 = self.x1
            self.x1 = x1 + dt * self.x2
            self.x2 = self.x2 + dt * (-2.0 * self._R * self._R * (x1 - signal) - self._R * self.x2)
            self.derivative = self.x2
            return self.derivative
        if dt != self._cached_dt:
            self._phi = transition(self._R, dt)
            self._cached_dt = dt
        x1_old = self.x1
        self.x1, self.x2 = self._phi.step(x1_old, self.x2, signal)
        if self._discretisation is Discretisation.ZOH:
            self.derivative = self.x2
        else:
            self.derivative = (self.x1 - x1_old) / dt
        return float(self.derivative)  # (the transition's step is typed for arrays too)
