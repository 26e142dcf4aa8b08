"""The paper's four panels (Fig. 3 and 4) for any :class:`~rover_driver.tracking.TrackingTrace`.

(a) the x–y path against the reference, (b) θ against θ_d, (c) the position errors
x_e and y_e, (d) v and ω over time. matplotlib is imported lazily with the Agg backend,
so importing this module costs nothing and no display is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rover_driver.errors import RoverError
from rover_driver.tracking import TrackingTrace


def plot_tracking(trace: TrackingTrace, path: Path, title: str = "") -> Path:
    """Write the four-panel figure as a PNG to ``path`` (parent folders are created)."""
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib costs ~0.5 s to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    path_ax, heading_ax, error_ax, command_ax = axes.ravel()

    path_ax.plot(trace.x_ref, trace.y_ref, "r--", label="reference")
    path_ax.plot(trace.x, trace.y, "b-", label="rover")
    path_ax.plot(trace.x[:1], trace.y[:1], "bo", label="start")
    path_ax.set(xlabel="x (m)", ylabel="y (m)", title="(a) path")
    path_ax.axis("equal")

    heading_ax.plot(trace.t, trace.theta_d, "r--", label="θd")
    heading_ax.plot(trace.t, np.unwrap(trace.theta), "b-", label="θ")
    heading_ax.set(xlabel="t (s)", ylabel="heading (rad)", title="(b) heading")

    error_ax.plot(trace.t, trace.x - trace.x_ref, label="x_e")
    error_ax.plot(trace.t, trace.y - trace.y_ref, label="y_e")
    error_ax.set(xlabel="t (s)", ylabel="error (m)", title="(c) position error")

    command_ax.plot(trace.t, trace.v, label="v (m/s)")
    command_ax.plot(trace.t, trace.omega, label="ω (rad/s)")
    command_ax.set(xlabel="t (s)", ylabel="command", title="(d) v and ω")

    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    if title:
        fig.suptitle(title)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise RoverError(f"{path}: cannot write plot: {exc}") from exc
    finally:
        plt.close(fig)
    return path
