"""The literal registry of trajectories selectable by name in ``[trajectory] name``.

Each kind maps to its parameter dataclass; its fields are the keys of the
``[trajectory.<name>]`` table. Shapes are their own parameters (the dataclass *is* the
trajectory); ``waypoints`` names a file that is read when the trajectory is built.
"""

from __future__ import annotations

import math
from pathlib import Path

from rover_driver.app.waypoints import WaypointFileParams, load_waypoints
from rover_driver.control.trajectories import (
    Circle,
    EndVelocity,
    FigureEight,
    Line,
    PaperAperiodic,
    PaperPeriodic,
    Trajectory,
)
from rover_driver.errors import TrajectoryError

TRAJECTORY_KINDS: dict[str, type] = {
    "paper_aperiodic": PaperAperiodic,
    "paper_periodic": PaperPeriodic,
    "line": Line,
    "circle": Circle,
    "figure_eight": FigureEight,
    "waypoints": WaypointFileParams,
}

#: the length of a run on an endless shape when ``duration_s`` is left at 0 (auto)
DEFAULT_DURATION_S = 20.0


def build_trajectory(params: object, base_dir: Path) -> Trajectory:
    """The trajectory for validated parameters (an instance of a ``TRAJECTORY_KINDS`` type)."""
    if isinstance(params, WaypointFileParams):
        if not params.file:
            raise TrajectoryError("[trajectory.waypoints] file: a waypoint CSV must be given")
        path = Path(params.file)
        if not path.is_absolute():
            path = base_dir / path
        return load_waypoints(path, EndVelocity(params.end_velocity))
    if isinstance(params, tuple(TRAJECTORY_KINDS.values())):
        trajectory: Trajectory = params  # type: ignore[assignment]
        return trajectory
    raise TrajectoryError(f"not trajectory parameters: {params!r}")


def resolve_duration_s(duration_s: float, trajectory: Trajectory) -> float:
    """``duration_s`` if set (> 0), else the trajectory's own end, else 20 s."""
    if duration_s > 0.0:
        return duration_s
    end = trajectory.end_time_s
    return end if math.isfinite(end) and end > 0.0 else DEFAULT_DURATION_S


#: reference samples per second of trajectory checked against the workspace
_CHECK_RATE_HZ = 20.0
_MAX_CHECKED = 100_001


def check_reference(trajectory: Trajectory, duration_s: float, workspace_m: float) -> None:
    """Refuse a reference the controller could never follow: a sample (every 0.05 s, and
    the end) that is not finite or lies further than ``workspace_m`` from the origin.
    Raises TrajectoryError naming the time and the value."""
    count = min(math.ceil(duration_s * _CHECK_RATE_HZ), _MAX_CHECKED - 1)
    for k in range(count + 1):
        t = duration_s * k / count if count else 0.0
        reference = trajectory.sample(t)
        if not reference.is_finite():
            raise TrajectoryError(f"the reference at t = {t:g} s is not finite: {reference}")
        distance = math.hypot(reference.x, reference.y)
        if distance > workspace_m:
            raise TrajectoryError(
                f"the reference at t = {t:g} s is ({reference.x:.6g}, {reference.y:.6g}) m, "
                f"{distance:.6g} m from the origin: outside [trajectory] workspace_m = "
                f"{workspace_m:g}"
            )
