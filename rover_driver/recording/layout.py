"""The Foxglove layout that opens a run ready: generated here from the topic names and the
control row's fields, so it cannot drift from what a run publishes.

``rover_driver/data/foxglove-layout.json`` is this layout as shipped (a test checks the
file equals :func:`layout_json` and that every topic it names is one a run records). Import
it in Foxglove (Layouts → Import from file), then open a log or the live view.

Panels: a 3D view in the world frame (planned path, reference and measured pose, the rover's
frame from ``/tf``); plots of the errors x_e, y_e, θe and of the command v, ω beside what the
controller asked for before the limits, their y axes spanning exactly ± the vehicle's
limits (``[vehicle]``: the shipped file has the defaults; ``rover-driver layout --config``
uses a config's), so a command at its limit runs along the plot's edge; the driver's state
as a timeline; the log.
"""

from __future__ import annotations

from foxglove import layouts as fl

from rover_driver.control.kinematics import VehicleParams
from rover_driver.recording import topics

__all__ = ["LAYOUT_TOPICS", "layout", "layout_json"]

#: every topic the layout names
LAYOUT_TOPICS = (topics.PATH, topics.REFERENCE, topics.POSE, topics.TF, topics.CONTROL, topics.LOG)


def _field(name: str) -> str:
    return f"{topics.CONTROL}.{name}"


def _plot(
    title: str, series: list[tuple[str, str]], y_label: str, limit: float | None = None
) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=_field(name), label=label) for name, label in series],
            y_axis_label=y_label,
            show_legend=True,
            min_y_value=None if limit is None else -limit,
            max_y_value=limit,
        ),
    )


def layout(vehicle: VehicleParams | None = None) -> fl.Layout:
    limits = vehicle or VehicleParams()
    scene = fl.ThreeDeePanel(
        title="rover in the world frame",
        config=fl.ThreeDeeConfig(
            fixed_frame=topics.WORLD_FRAME,
            follow_tf=topics.WORLD_FRAME,
            topics={
                topics.PATH: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                topics.REFERENCE: fl.BaseRendererPoseTopicSettings(
                    visible=True, type="arrow", color="#ff5533"
                ),
                topics.POSE: fl.BaseRendererPoseTopicSettings(
                    visible=True, type="arrow", color="#33aaff"
                ),
            },
        ),
    )
    errors = _plot(
        "tracking errors",
        [("x_e", "x_e [m]"), ("y_e", "y_e [m]"), ("theta_e", "θe [rad]")],
        "m, rad",
    )
    speed = _plot(
        f"speed: sent vs asked (axis: ±{limits.max_speed_mps:g} m/s, the limit)",
        [("v", "v sent [m/s]"), ("v_desired", "v asked [m/s]")],
        "m/s",
        limits.max_speed_mps,
    )
    turn = _plot(
        f"turn rate: sent vs asked (axis: ±{limits.max_yaw_rate_radps:g} rad/s, the limit)",
        [("omega", "ω sent [rad/s]"), ("omega_desired", "ω asked [rad/s]")],
        "rad/s",
        limits.max_yaw_rate_radps,
    )
    state = fl.StateTransitionsPanel(
        title="driver state (failsafes)",
        config=fl.StateTransitionsConfig(
            paths=[fl.StateTransitionsSeries(value=_field("state"), label="state")]
        ),
    )
    log_panel = fl.LogPanel(title="log", config=fl.LogConfig(topic_to_render=topics.LOG))
    plots = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(content=panel) for panel in (errors, speed, turn)],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=plots, proportion=3),
            fl.SplitItem(content=state, proportion=1),
            fl.SplitItem(content=log_panel, proportion=1),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(content=scene, proportion=1), fl.SplitItem(content=right)],
        )
    )


def layout_json(vehicle: VehicleParams | None = None) -> str:
    """The layout as Foxglove imports it (JSON text, ending with a newline)."""
    return layout(vehicle).to_json().rstrip("\n") + "\n"
