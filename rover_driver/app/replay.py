"""Offline replay: a log's recorded periods through the control cycle again.

Each recorded period is re-run through :class:`~rover_driver.control.cycle.ControlCycle`
exactly as the service ran it: the recorded pose, the recorded reference (as the
trajectory), the recorded loop time; the cycle restarts where tracking started or resumed,
and periods that did not track brake as they did. With the recorded config the recomputed
commands equal the recorded ones bit for bit (the cycle is the same code, the log's JSON
floats round-trip exactly), so a changed config shows exactly what a controller change
would have commanded on that run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rover_driver.control.cycle import ControlCycle, ControlRow
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.errors import RecordingError
from rover_driver.tracking import TrackingStats, TrackingSummary
from rover_driver.types import Reference


@dataclass(frozen=True)
class ReplayResult:
    periods: int
    tracked: int
    max_abs_dv_mps: float
    max_abs_domega_radps: float
    differing_periods: int  # commands that differ by more than ``tolerance``
    tolerance: float
    summary: TrackingSummary | None  # of the recomputed run (the recorded poses, new commands)
    rows: list[ControlRow]  # the recomputed periods

    @property
    def identical(self) -> bool:
        return self.differing_periods == 0


class RecordedReferences:
    """The references a log recorded, as a trajectory: ``sample(t)`` is the reference the
    service sampled at trajectory time ``t``."""

    end_time_s = float("inf")

    def __init__(self, rows: Sequence[ControlRow]) -> None:
        self._by_t: dict[float, Reference] = {}
        for row in rows:
            for reference in (row.reference, row.lead_reference):
                if reference is not None:
                    self._by_t[reference.t] = reference

    def sample(self, t: float) -> Reference:
        try:
            return self._by_t[t]
        except KeyError:
            raise RecordingError(f"the log has no reference at trajectory time {t!r}") from None


def replay_rows(
    rows: Sequence[ControlRow],
    controller_params: ControllerParams,
    vehicle: VehicleParams,
    rate_hz: float,
    tolerance: float = 0.0,
) -> ReplayResult:
    """Re-run ``rows``; commands that differ from the recorded ones by more than
    ``tolerance`` (default: any difference at all) are counted."""
    cycle = ControlCycle(RecordedReferences(rows), controller_params, vehicle, 1.0 / rate_hz)
    stats = TrackingStats()
    replayed: list[ControlRow] = []
    previous_state = ""
    max_dv = max_domega = 0.0
    differing = tracked = 0
    for row in rows:
        pose = row.pose
        if row.tracked and pose is not None and row.trajectory_t is not None:
            if previous_state != "TRACKING":
                cycle.restart()  # tracking started or resumed in this period
            new = cycle.track(
                row.t, pose, row.pose_age_s, row.trajectory_t, row.loop_dt_s, row.state
            )
            tracked += 1 if new.valid else 0
        else:
            new = cycle.hold(row.t, row.state, pose, row.pose_age_s, row.loop_dt_s)
        stats.add(new)
        replayed.append(new)
        dv, domega = abs(new.v - row.v), abs(new.omega - row.omega)
        max_dv, max_domega = max(max_dv, dv), max(max_domega, domega)
        if dv > tolerance or domega > tolerance:
            differing += 1
        previous_state = row.state
    return ReplayResult(
        periods=len(rows),
        tracked=tracked,
        max_abs_dv_mps=max_dv,
        max_abs_domega_radps=max_domega,
        differing_periods=differing,
        tolerance=tolerance,
        summary=stats.summary() if stats.samples else None,
        rows=replayed,
    )
