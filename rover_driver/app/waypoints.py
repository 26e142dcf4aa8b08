"""Time-stamped waypoint files: CSV rows of ``t, x, y`` (s, m, m) → :class:`WaypointPath`.

Format: one waypoint per row, comma separated; an optional header row
(``t,x,y`` or ``t_s,x_m,y_m``); blank lines and lines starting with ``#`` are ignored.
Times must increase strictly. Example::

    # t_s, x_m, y_m
    0, 0, 0
    5, 2, 0
    10, 2, 2
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from rover_driver.control.trajectories import EndVelocity, WaypointPath
from rover_driver.errors import TrajectoryError
from rover_driver.params import param

_HEADERS = ({"t", "x", "y"}, {"t_s", "x_m", "y_m"})


@dataclass(frozen=True, slots=True)
class WaypointFileParams:
    """Parameters of the ``waypoints`` trajectory: which file, and how its ends behave."""

    file: str = param("", description="CSV of t, x, y; relative paths from the config file")
    end_velocity: str = param(
        EndVelocity.ZERO.value,
        choices=tuple(e.value for e in EndVelocity),
        description="zero: start and stop at rest; natural: free end speeds",
    )


def load_waypoints(path: Path, end_velocity: EndVelocity = EndVelocity.ZERO) -> WaypointPath:
    """Read and validate a waypoint CSV; every problem names the file and line."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot read waypoint file: {exc}") from exc
    times: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    for line_no, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [cell.strip() for cell in row]
        if not cells or all(not c for c in cells) or cells[0].startswith("#"):
            continue
        if not times and {c.lower() for c in cells} in _HEADERS:
            continue
        if len(cells) != 3:
            raise TrajectoryError(f"{path}:{line_no}: expected 3 columns (t, x, y), got {row!r}")
        try:
            t, x, y = (float(c) for c in cells)
        except ValueError as exc:
            raise TrajectoryError(f"{path}:{line_no}: not a number in {row!r}") from exc
        if not all(math.isfinite(v) for v in (t, x, y)):
            raise TrajectoryError(f"{path}:{line_no}: values must be finite, got {row!r}")
        if times and not t > times[-1]:
            raise TrajectoryError(
                f"{path}:{line_no}: time {t:g} s does not increase (previous {times[-1]:g} s)"
            )
        times.append(t)
        xs.append(x)
        ys.append(y)
    if len(times) < 2:
        raise TrajectoryError(f"{path}: a waypoint file needs at least 2 waypoints")
    return WaypointPath(tuple(times), tuple(xs), tuple(ys), end_velocity)
