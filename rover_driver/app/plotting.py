"""The paper's four panels (Fig. 3 and 4) for any :class:`~rover_driver.tracking.TrackingTrace`.

(a) the x–y path against the reference, (b) θ against θ_d, (c) the position errors
x_e and y_e, (d) v (left axis, m/s) and ω (right axis, rad/s) over time. A MAVLink run's
frame is LOCAL_NED, so its axes read x = north and y = east (``north_east=True``).
matplotlib is imported lazily with the Agg backend, so importing this module costs
nothing and no display is needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rover_driver.errors import RoverError
from rover_driver.extras import need
from rover_driver.tracking import TrackingTrace


def tracking_figure(
    trace: TrackingTrace,
    title: str = "",
    *,
    north_east: bool = False,
    limits: tuple[float, float] | None = None,
) -> Any:
    """The four-panel matplotlib figure (the caller closes it). ``north_east``: x is north
    and y east (MAVLink's NED frame): the path is drawn as a map, east right and north up.
    ``limits`` (max |v| m/s, max |ω| rad/s) are drawn on the command panel; each failsafe
    (``trace.failsafe_t``) is a vertical line on the time panels."""
    matplotlib = need("matplotlib", "plot", "a figure")  # lazy: ~0.5 s to import
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    path_ax, heading_ax, error_ax, command_ax = axes.ravel()

    across, up = (trace.y, trace.x) if north_east else (trace.x, trace.y)  # a map: east →
    across_ref, up_ref = (trace.y_ref, trace.x_ref) if north_east else (trace.x_ref, trace.y_ref)
    path_ax.plot(across_ref, up_ref, "r--", label="reference")
    path_ax.plot(across, up, "b-", label="rover")
    path_ax.plot(across[:1], up[:1], "bo", label="start")
    x_name, y_name = ("east = y", "north = x") if north_east else ("x", "y")
    path_ax.set(xlabel=f"{x_name} (m)", ylabel=f"{y_name} (m)", title="(a) path")
    path_ax.axis("equal")

    heading_ax.plot(trace.t, trace.theta_d, "r--", label="θd")
    heading_ax.plot(trace.t, np.unwrap(trace.theta), "b-", label="θ")
    heading_ax.set(xlabel="t (s)", ylabel="heading (rad)", title="(b) heading")

    error_ax.plot(trace.t, trace.x - trace.x_ref, label="x_e")
    error_ax.plot(trace.t, trace.y - trace.y_ref, label="y_e")
    error_ax.set(xlabel="t (s)", ylabel="error (m)", title="(c) position error")

    command_ax.plot(trace.t, trace.v, "C0-", label="v")
    command_ax.set(xlabel="t (s)", ylabel="v (m/s)", title="(d) v and ω")
    command_ax.tick_params(axis="y", colors="C0")
    omega_ax = command_ax.twinx()
    omega_ax.plot(trace.t, trace.omega, "C1-", label="ω")
    omega_ax.set_ylabel("ω (rad/s)")
    omega_ax.tick_params(axis="y", colors="C1")

    if limits is not None:
        v_max, omega_max = limits
        for sign in (1.0, -1.0):
            label = "limits" if sign > 0 else None  # one legend entry for the four lines
            command_ax.axhline(sign * v_max, color="C0", linestyle=":", linewidth=1, label=label)
            omega_ax.axhline(sign * omega_max, color="C1", linestyle=":", linewidth=1)
    for i, t_s in enumerate(trace.failsafe_t):
        for ax in (heading_ax, error_ax, command_ax):
            label = "failsafe" if i == 0 else None  # one legend entry per panel
            ax.axvline(t_s, color="k", linestyle="--", linewidth=1, alpha=0.6, label=label)

    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    for ax in (path_ax, heading_ax, error_ax):
        ax.legend(loc="best")
    lines = [  # (matplotlib names unlabelled lines "_child…": not legend entries)
        line
        for line in [*command_ax.get_lines(), *omega_ax.get_lines()]
        if not str(line.get_label()).startswith("_")
    ]
    command_ax.legend(lines, [line.get_label() for line in lines], loc="best")
    if title:
        fig.suptitle(title)
    return fig


def plot_tracking(
    trace: TrackingTrace,
    path: Path,
    title: str = "",
    *,
    north_east: bool = False,
    limits: tuple[float, float] | None = None,
) -> Path:
    """Write the four-panel figure as a PNG to ``path`` (parent folders are created)."""
    fig = tracking_figure(trace, title, north_east=north_east, limits=limits)  # Agg backend
    import matplotlib.pyplot as plt  # noqa: PLC0415

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise RoverError(f"{path}: cannot write plot: {exc}") from exc
    finally:
        plt.close(fig)
    return path
