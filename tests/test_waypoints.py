"""Waypoint CSV files: what is accepted, and errors that name the file and line."""

from pathlib import Path

import pytest
from rover_driver.app.waypoints import load_waypoints
from rover_driver.errors import TrajectoryError


def _csv(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "route.csv"
    path.write_text(text, encoding="utf-8")
    return path


def test_header_comments_and_blank_lines_are_skipped(tmp_path: Path) -> None:
    path = _csv(tmp_path, "# my route\nt_s, x_m, y_m\n\n0, 0, 0\n2.5, 1, -1\n  5,2,0\n")
    route = load_waypoints(path)
    assert route.times_s == (0.0, 2.5, 5.0)
    assert route.xs_m == (0.0, 1.0, 2.0)
    assert route.ys_m == (0.0, -1.0, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0,0,0\n1,1\n", r"route.csv:2: expected 3 columns"),
        ("0,0,0\n1,x,1\n", r"route.csv:2: not a number"),
        ("0,0,0\n1,nan,1\n", r"route.csv:2: values must be finite"),
        ("0,0,0\n2,1,1\n1,2,2\n", r"route.csv:3: time 1 s does not increase \(previous 2 s\)"),
        ("t,x,y\n0,0,0\n", r"route.csv: a waypoint file needs at least 2 waypoints"),
    ],
)
def test_bad_rows_are_refused_with_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(TrajectoryError, match=message):
        load_waypoints(_csv(tmp_path, text))


def test_unreadable_files_are_trajectory_errors(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match="cannot read waypoint file"):
        load_waypoints(tmp_path / "nope.csv")
    binary = tmp_path / "route.csv"
    binary.write_bytes(b"\xff\xfe\xfa")
    with pytest.raises(TrajectoryError, match="cannot read waypoint file"):
        load_waypoints(binary)
