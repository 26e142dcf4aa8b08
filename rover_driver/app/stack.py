"""Assembling a run from a :class:`~rover_driver.app.config.Config`: clock, link, trajectory,
the optional in-process simulated rover, and the :class:`~rover_driver.service.Service`.

This is the one place that knows how the pieces fit; ``rover-driver run`` and ``demo`` use
it, and so do the tests.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim_bridge.runner import RealTimeRunner
from sim_bridge.split_node import SplitSimNode, rover_nodes

from rover_driver.app.config import Config, check_link, checked_trajectory_of, config_as_dict
from rover_driver.app.links import configured_link, link_setup
from rover_driver.clock import Clock, LockStepClock, MonotonicClock
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.excitation import ExcitationCycle, ExcitationPlan, ExcitationTrajectory
from rover_driver.errors import RecordingError
from rover_driver.links.base import Link
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import MavlinkLinkParams, peer_connection
from rover_driver.links.odrive import OdriveLinkParams
from rover_driver.links.pose_gate import PoseGate
from rover_driver.recording import topics
from rover_driver.service import Recorder, Service, Status

if TYPE_CHECKING:  # they load their libraries (python-can, mcap) only when a run needs them
    from sim_bridge.can_node import CanSimNode
    from sim_bridge.odrive_node import OdriveSimNode

    from rover_driver.recording.recorder import McapRecorder

log = logging.getLogger(__name__)


class LockStepCanHooks:
    """Gives the in-process CAN rover (its own protocol or ODrive axes) its turn around each
    service period, on the service's own thread: before the period it publishes its pose
    (ODrive: its encoder estimates) and whatever else is due, and the
    link takes the frames off the bus; after it the rover takes the setpoint and advances
    one period. No receive threads, no hand-offs: fast and deterministic."""

    def __init__(self, node: CanSimNode | OdriveSimNode | SplitSimNode, link: Link) -> None:
        self.node = node
        self.link = link

    def before_period(self, now_s: float) -> None:
        del now_s
        self.node.publish_due(poses=False)
        self.node.publish_pose()  # a fault may keep it off the bus: then no pose this period
        self.link.poll()

    def after_period(self, now_s: float, dt_s: float) -> None:
        del now_s
        self.node.poll()
        self.node.advance(dt_s)


@dataclass
class Stack:
    """A ready-to-run service and the simulated rover beside it, if any."""

    service: Service
    clock: Clock
    duration_s: float
    node: CanSimNode | OdriveSimNode | SplitSimNode | None = None
    runner: RealTimeRunner | None = None
    log_path: Path | None = None


#: where the log of a run that never reached TRACKING goes, under the log directory
FAILED_DIR = "failed"


def _set_aside(log_path: Path) -> Path:
    """Move the log of a run that never tracked (no vehicle, a refused start) into
    ``FAILED_DIR`` beside the others: kept for the post-mortem, out of the way of the runs
    (an hour of a service restarting without its vehicle wrote 28 logs among them)."""
    target = log_path.parent / FAILED_DIR / log_path.name
    try:
        target.parent.mkdir(exist_ok=True)
        return log_path.replace(target)
    except OSError as exc:
        log.warning("could not move %s into %s/: %s", log_path, FAILED_DIR, exc)
        return log_path


def _in_process_node(config: Config) -> CanSimNode | OdriveSimNode | SplitSimNode:
    """The simulated rover on the link's in-process bus: speaking the project's CAN
    protocol, or as two ODrive axes; with a pose link, its pose on that link too (the
    project's pose frames or two axes' encoder estimates on a virtual bus, or MAVLink as the
    other end of ``[link.mavlink] connect``)."""
    link = config.link
    pose_params, pose_connect = None, ""
    if isinstance(link.pose_params, MavlinkLinkParams):
        pose_connect = peer_connection(link.pose_params.connect) or ""  # (config checked it)
    elif isinstance(link.pose_params, CanLinkParams | OdriveLinkParams):
        pose_params = link.pose_params
    wheels = link.params
    assert isinstance(wheels, CanLinkParams | OdriveLinkParams)  # (config checked it)
    return rover_nodes(
        config.simulator, link.kind, wheels, link.pose_link, pose_params, pose_connect
    )


def open_recorder(
    config: Config, clock: Clock, link: Link, live: Any = None
) -> McapRecorder | None:
    """The run's MCAP recorder per ``[recording]`` and the live view (None when neither is
    wanted), tapped into the link's wire traffic."""
    from rover_driver.recording.recorder import McapRecorder, log_file_name  # noqa: PLC0415

    params = config.recording
    if not params.enabled and live is None:
        return None
    path = Path(params.directory) / log_file_name(datetime.now(UTC)) if params.enabled else None
    recorder = McapRecorder(
        path,
        params,
        clock=clock.now,
        config=config_as_dict(config),
        source=config.source,
        live=live,
    )  # raises RecordingError when the file cannot be created
    for part in link.parts:  # (a split link: each half on its own topics)
        part.wire_tap = _wire_tap(recorder, part.kind)
    return recorder


def _wire_tap(recorder: McapRecorder, kind: str) -> Callable[[str, Any], None]:
    """A link's wire tap into the log: ``/<kind>/rx`` and ``/<kind>/tx``."""
    wire = {direction: topics.wire_topic(kind, direction) for direction in ("rx", "tx")}

    def tap(direction: str, record: Any) -> None:
        recorder.wire(wire[direction], record)

    return tap


def _recording(
    config: Config, clock: Clock, link: Link, recorder: Recorder | None, live: Any
) -> tuple[Recorder | None, Path | None, Callable[[], str] | None]:
    """The run's recorder, where its log goes, and how to ask it what went wrong."""
    if recorder is not None:
        given = recorder
        path: Path | None = getattr(given, "path", None)  # an MCAP recorder says where
        return given, path, lambda: str(getattr(given, "error", ""))
    try:
        mcap = open_recorder(config, clock, link, live)
    except RecordingError as exc:  # drive on without a log, and keep saying so
        log.error("%s; running without recording", exc)
        problem = f"off ({exc})"
        return None, None, lambda: problem
    if mcap is None:
        return None, None, None
    return mcap, mcap.path, lambda: mcap.error  # the error is set when the disk fails


@contextlib.contextmanager
def build_stack(
    config: Config,
    *,
    recorder: Recorder | None = None,
    on_status: Callable[[Status], None] | None = None,
    keep_trace: bool = False,
    live: Any = None,
    excitation: ExcitationPlan | None = None,
) -> Iterator[Stack]:
    """The service for ``config``; the in-process simulated rover, if configured, runs
    for as long as the context does (real time on its own thread, or in lock-step). Without
    an explicit ``recorder`` the ``[recording]`` section decides (an MCAP log in ``logs/``
    by default); ``stack.log_path`` says where. ``live`` (a
    :class:`~rover_driver.recording.live.LiveView`) gets every message the file gets; it is
    closed with the stack. ``excitation`` (``identify``): the service drives that plan from
    wherever the rover stands instead of tracking the configured trajectory."""
    check_link(config)
    lockstep = config.service.clock == "lockstep"
    clock: Clock = LockStepClock() if lockstep else MonotonicClock()
    # (lock-step: the hooks drain the bus on the service's thread)
    setup = link_setup(config, clock.now, "poll" if lockstep else "thread")
    link = configured_link(config, setup)
    link.pose_part.pose_gate = PoseGate(config.link.options.gate())
    if excitation is None:
        trajectory, duration_s = checked_trajectory_of(config)
        anchor, cycle_factory = config.trajectory.anchor, ControlCycle
    else:
        trajectory, duration_s = ExcitationTrajectory(excitation), excitation.longest_s
        anchor, cycle_factory = "start_pose", ExcitationCycle
    recorder, log_path, recording_problem = _recording(config, clock, link, recorder, live)
    node = runner = hooks = None
    sim = config.simulator
    if sim.in_process:  # on the link's bus (config checks it is an in-process CAN bus)
        node = _in_process_node(config)
        node.open(poll=lockstep)
        if lockstep:
            hooks = LockStepCanHooks(node, link)
        else:
            runner = RealTimeRunner(node)
    service = Service(
        link,
        trajectory,
        duration_s,
        controller=config.controller,
        vehicle=config.vehicle,
        params=config.service,
        clock=clock,
        anchor=anchor,
        max_start_distance_m=config.trajectory.max_start_distance_m,
        hooks=hooks,
        recorder=recorder,
        on_status=on_status,
        keep_trace=keep_trace,
        recording_problem=recording_problem,
        cycle_factory=cycle_factory,
    )
    stack = Stack(service, clock, duration_s, node, runner, log_path)
    try:
        if runner is not None:
            runner.start()
        yield stack
    finally:
        if live is not None:  # its clients take the close while the rest closes
            live.start_close()
        if runner is not None:
            runner.stop()
        if node is not None:
            node.close()
        link.close()
        if live is not None:
            live.close()
        if log_path is not None and not service.ever_tracked and log_path.exists():
            stack.log_path = _set_aside(log_path)  # whether the run ended or raised
