"""Typed, validated configuration from TOML.

A config file has one table per component; every key has a default, a unit and a range
(declared with :func:`rover_driver.params.param` next to the code that uses it)::

    [controller]            ControllerParams   (gains, heading mode)
    [controller.differentiator]
    [vehicle]               VehicleParams      (geometry, limits)
    [trajectory]            name, duration_s
    [trajectory.<name>]     that trajectory's parameters
    [service]               ServiceParams      (loop rate)
    [link]                  kind
    [link.<kind>]           that transport's parameters (CanLinkParams, ...)
    [simulator]             SimulatorParams    (the simulated rover's start pose)
    [simulator.plant]       PlantParams        (wheels, disturbances, noise, delay)
    [simulator.can]         CanNodeParams      (its CAN node: rates, watchdog)
    [simulator.mavlink]     MavlinkVehicleParams (it as an ArduPilot-Rover-like vehicle)
    [recording]             RecordingParams    (the MCAP log of each run)

Anything wrong fails at start-up with a :class:`ConfigError` naming the file, the key, the
value and what is allowed. Components receive only their own section.

This is the one module that knows every section: the sections' parameter classes live
with the code that uses them, link kinds come from the registry in
:mod:`rover_driver.links.base`, and the simulator's sections from :mod:`sim_bridge.config`.
The link's protocol checks (:func:`check_link`) need the link's own tables (the CAN DBC)
and run when a link is about to be made (``run``, ``link-check``) and in ``check-config``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from sim_bridge.config import SimulatorParams

from rover_driver.app.trajectory_catalog import (
    TRAJECTORY_KINDS,
    build_trajectory,
    check_reference,
    resolve_duration_s,
)
from rover_driver.control.double_loop import ControllerParams, HeadingMode
from rover_driver.control.excitation import IdentifyParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import PaperAperiodic, Trajectory
from rover_driver.errors import ConfigError, OverrideError, TrajectoryError
from rover_driver.links.base import (
    LINK_KINDS,
    POSE_LINK_KINDS,
    SEPARATE_POSE_KINDS,
    LinkNeeds,
    LinkParams,
    params_class,
)
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import MavlinkLinkParams, peer_connection
from rover_driver.links.odrive import OdriveLinkParams
from rover_driver.links.pose_gate import PoseGateParams
from rover_driver.params import (
    apply_overrides,
    did_you_mean,
    layered,
    load_toml,
    param,
    parse_section,
    subtable,
)
from rover_driver.recording.params import RecordingParams
from rover_driver.service import ServiceParams

T = TypeVar("T")

#: the link kind the in-process simulated rover sits on
IN_PROCESS_LINK_KINDS = ("can", "odrive")


@dataclass(frozen=True, slots=True)
class TrajectorySectionParams:
    """The scalar keys of ``[trajectory]``."""

    name: str = param(
        "paper_aperiodic", choices=tuple(TRAJECTORY_KINDS), description="which trajectory"
    )
    duration_s: float = param(
        0.0,
        unit="s",
        ge=0.0,
        le=1e6,
        description="run length; 0: the trajectory's own end (its last waypoint), or 20 s",
    )
    anchor: str = param(
        "absolute",
        choices=("absolute", "start_pose"),
        description="absolute: world frame; start_pose: moved onto the rover's pose at start",
    )
    workspace_m: float = param(
        2000.0,
        unit="m",
        gt=0.0,
        le=1e6,
        description="every reference point must lie within this distance of the origin "
        "(of the start pose with anchor = start_pose)",
    )
    max_start_distance_m: float = param(
        5.0,
        unit="m",
        ge=0.0,
        le=1e6,
        description="anchor = absolute: a rover farther than this from the reference's start "
        "when tracking begins ends the run at once (exit 4) instead of racing to it; 0: off",
    )


@dataclass(frozen=True, slots=True)
class LinkSectionParams:
    """The scalar keys of ``[link]``."""

    kind: str = param(
        "can",
        choices=tuple(LINK_KINDS),
        description="which transport (with pose_link: the one that takes the setpoints)",
    )
    pose_link: str = param(
        "",
        choices=("", *POSE_LINK_KINDS),
        description="the link the pose comes from, beside kind (its [link.<pose_link>] "
        "too); empty: kind's own pose",
    )
    max_pose_speed_mps: float = param(
        20.0,
        unit="m/s",
        gt=0.0,
        le=1000.0,
        description="a pose implying a faster move is rejected (teleport)",
    )
    max_pose_yaw_rate_radps: float = param(
        30.0,
        unit="rad/s",
        gt=0.0,
        le=1000.0,
        description="a pose implying a faster turn is rejected (teleport)",
    )
    max_pose_clock_skew_s: float = param(
        0.25,
        unit="s",
        gt=0.0,
        le=60.0,
        description="a pose whose time strays further than this from the local clock (the "
        "learned offset) is rejected (clock_skew)",
    )
    max_pose_clock_drift: float = param(
        1e-3,
        unit="s/s",
        ge=0.0,
        le=0.1,
        description="how fast the vehicle's clock may drift from the local one",
    )
    rebase_poses: int = param(
        5, ge=2, le=1000, description="consistent rejected poses that re-base the pose check"
    )
    rebase_min_s: float = param(
        0.5, unit="s", ge=0.0, le=60.0, description="... spanning at least this long"
    )

    def gate(self) -> PoseGateParams:
        """The pose gate's parameters."""
        return PoseGateParams(
            self.max_pose_speed_mps,
            self.max_pose_yaw_rate_radps,
            self.max_pose_clock_skew_s,
            self.max_pose_clock_drift,
            self.rebase_poses,
            self.rebase_min_s,
        )


@dataclass(frozen=True)
class TrajectoryConfig:
    """``[trajectory]``: which trajectory, its parameters, and how long to run it."""

    name: str = "paper_aperiodic"
    duration_s: float = 0.0  # 0: the trajectory's own end, or 20 s for endless shapes
    params: object = field(default_factory=PaperAperiodic)
    anchor: str = "absolute"
    workspace_m: float = 2000.0
    max_start_distance_m: float = 5.0


@dataclass(frozen=True)
class LinkConfig:
    """``[link]``: which transport, and its parameters from ``[link.<kind>]``; with
    ``pose_link``, the pose link's from ``[link.<pose_link>]`` (a split link)."""

    kind: str = "can"
    params: LinkParams = field(default_factory=CanLinkParams)
    options: LinkSectionParams = field(default_factory=LinkSectionParams)
    pose_link: str = ""  # "": the pose comes from ``kind`` itself
    pose_params: LinkParams | None = None

    @property
    def split(self) -> bool:
        """The pose and the setpoints go over two different links."""
        return bool(self.pose_link)

    @property
    def name(self) -> str:
        """How messages name it: ``odrive``, or ``odrive, pose from mavlink``."""
        return f"{self.kind}, pose from {self.pose_link}" if self.split else self.kind

    @property
    def pose_kind(self) -> str:
        """The kind the pose comes from."""
        return self.pose_link or self.kind

    @property
    def pose_link_params(self) -> LinkParams:
        """The parameters of the link the pose comes from."""
        return self.pose_params if self.pose_params is not None else self.params

    def all_params(self) -> list[tuple[str, LinkParams]]:
        """(kind, parameters) of each link the config makes: the pose source first."""
        if self.pose_params is not None:
            return [(self.pose_link, self.pose_params), (self.kind, self.params)]
        return [(self.kind, self.params)]


@dataclass(frozen=True)
class Config:
    controller: ControllerParams = field(default_factory=ControllerParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    service: ServiceParams = field(default_factory=ServiceParams)
    simulator: SimulatorParams = field(default_factory=SimulatorParams)
    recording: RecordingParams = field(default_factory=RecordingParams)
    identify: IdentifyParams = field(default_factory=IdentifyParams)
    link: LinkConfig = field(default_factory=LinkConfig)
    source: str = "<defaults>"
    base_dir: Path = field(default_factory=Path.cwd)


SECTIONS: dict[str, type] = {
    "controller": ControllerParams,
    "vehicle": VehicleParams,
    "service": ServiceParams,
    "simulator": SimulatorParams,
    "recording": RecordingParams,
    "identify": IdentifyParams,
}


def load_config(
    path: Path | str | None,
    overrides: Sequence[str] = (),
    labels: Mapping[str, str] | None = None,
    layers: Sequence[Path | str] = (),
) -> Config:
    """Read, override (``section.key=value``) and validate a config file (None: defaults).

    ``layers`` are more TOML files on top of it, in order (a fragment of ``identify -o``:
    its tables merge into the file's key by key). An error that an override causes names
    the override (``labels`` maps each to the flag the user typed, e.g. ``--rate 5``), not
    the file. Relative paths in the config are relative to the first file's folder."""
    if path is None:
        table: dict[str, Any] = {}
        source, base_dir = "<defaults>", Path.cwd()
    else:
        path = Path(path)
        table, source, base_dir = load_toml(path), str(path), path.resolve().parent
    for layer in layers:
        table = layered(table, load_toml(Path(layer)))
        source = f"{source} + {layer}"
    try:
        return parse_config(apply_overrides(table, overrides, source), source, base_dir)
    except ConfigError:
        if overrides:
            _blame_override(table, overrides, source, base_dir, labels or {})
        raise


def _blame_override(
    table: Mapping[str, Any],
    overrides: Sequence[str],
    source: str,
    base_dir: Path,
    labels: Mapping[str, str],
) -> None:
    """Re-raise the error as the first override's whose addition makes the config invalid,
    an :class:`OverrideError` (returns when the file is invalid without any)."""
    try:
        parse_config(table, source, base_dir)
    except ConfigError:
        return  # the file itself is at fault: its error stands
    for count, item in enumerate(overrides, start=1):
        label = labels.get(item, f"--set {item}")
        try:
            parse_config(apply_overrides(table, overrides[:count], label), label, base_dir)
        except ConfigError as exc:
            raise OverrideError(str(exc)) from None


def parse_config(table: Mapping[str, Any], source: str, base_dir: Path) -> Config:
    """Validate a parsed TOML table into a :class:`Config`."""
    allowed = (*SECTIONS, "trajectory", "link")
    for key in table:
        if key not in allowed:
            raise ConfigError(
                f"{source}: unknown section [{key}]{did_you_mean(key, allowed)}; allowed: "
                + ", ".join(allowed)
            )
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        section = subtable(table, name, source)
        # paper mode starts from the paper's own gains, not from full mode's defaults
        paper = cls is ControllerParams and section.get("mode") == HeadingMode.PAPER.value
        base = ControllerParams.paper() if paper else None
        sections[name] = parse_section(cls, section, source, name, base=base)
    trajectory, trajectory_params = _parse_kinds(
        subtable(table, "trajectory", source),
        source,
        "trajectory",
        options_cls=TrajectorySectionParams,
        selector="name",
        kinds=TRAJECTORY_KINDS,
    )
    link_table = subtable(table, "link", source)
    link, link_params = _parse_kinds(
        link_table,
        source,
        "link",
        options_cls=LinkSectionParams,
        selector="kind",
        kinds={kind: params_class(kind) for kind in LINK_KINDS},
    )
    pose_link = "" if link.pose_link == link.kind else link.pose_link  # (the same link)
    pose_params: object = None
    if pose_link:
        pose_params = parse_section(
            params_class(pose_link),
            subtable(link_table, pose_link, source),
            source,
            f"link.{pose_link}",
        )
    if sections["simulator"].in_process:
        link_params, pose_params = (
            _in_process_bus(p) if isinstance(p, CanLinkParams | OdriveLinkParams) else p
            for p in (link_params, pose_params)
        )
    config = Config(
        trajectory=TrajectoryConfig(
            trajectory.name,
            trajectory.duration_s,
            trajectory_params,
            trajectory.anchor,
            trajectory.workspace_m,
            trajectory.max_start_distance_m,
        ),
        link=LinkConfig(link.kind, link_params, link, pose_link, pose_params),  # type: ignore[arg-type]
        source=source,
        base_dir=base_dir,
        **sections,
    )
    check_combination(config)
    return config


def check_combination(config: Config) -> None:
    """Rules that span sections; each error names the keys involved."""
    where = config.source
    service, sim, link = config.service, config.simulator, config.link
    if service.trigger == "pose" and service.clock == "lockstep":
        raise ConfigError(
            f"{where}: [service] trigger = 'pose' needs clock = 'realtime' (lock-step periods "
            "are driven by the simulated clock)"
        )
    if service.clock == "lockstep" and not sim.in_process:
        raise ConfigError(
            f"{where}: [service] clock = 'lockstep' needs [simulator] in_process = true "
            "(simulated time only exists with the simulated rover in the same process)"
        )
    if link.split and link.kind not in SEPARATE_POSE_KINDS:
        raise ConfigError(
            f"{where}: [link] pose_link = {link.pose_link!r} beside kind = {link.kind!r}: "
            f"an autopilot drives on its own estimate's pose (feed the external pose to it "
            f"instead); a separate pose source works with kind = "
            + " or ".join(repr(k) for k in SEPARATE_POSE_KINDS)
        )
    if sim.in_process:
        _check_in_process(config)
    _check_vehicle_can_do_it(config)
    pose_rate_hz = _pose_rate_hz(config)
    if pose_rate_hz is not None and service.clock == "realtime":
        shortest_s = 2.0 / pose_rate_hz
        if service.pose_timeout_s < shortest_s:
            raise ConfigError(
                f"{where}: [service] pose_timeout_s = {service.pose_timeout_s:g}: must be >= "
                f"{shortest_s:g} (s), two pose periods at {pose_rate_hz:g} Hz, or every "
                "late pose is a failsafe"
            )


def _check_in_process(config: Config) -> None:
    """The in-process simulated rover can play this link: the wheels on a virtual CAN bus;
    a pose source on a virtual bus too, or on a MAVLink network connection it can be the
    other end of (real time only: the MAVLink link receives on its own thread)."""
    where, link = config.source, config.link
    if not (link.kind in IN_PROCESS_LINK_KINDS and link.params.in_process_bus):
        raise ConfigError(
            f"{where}: [simulator] in_process = true needs [link] kind = 'can' or 'odrive' "
            f"with [link.{link.kind}] interface = 'virtual'; for MAVLink run `sim-bridge "
            "mavlink` instead"
        )
    if not link.split:
        return
    pose = link.pose_params
    if isinstance(pose, MavlinkLinkParams):
        if peer_connection(pose.connect) is None:
            raise ConfigError(
                f"{where}: [simulator] in_process = true with [link] pose_link = 'mavlink' "
                f"needs [link.mavlink] connect on the network (udpin:/udpout:/tcp:/tcpin: "
                f"HOST:PORT) for the simulated vehicle to answer, not {pose.connect!r}"
            )
        if config.service.clock == "lockstep":
            raise ConfigError(
                f"{where}: [service] clock = 'lockstep' with [link] pose_link = 'mavlink': "
                "the MAVLink link receives on its own thread; use clock = 'realtime'"
            )
    elif pose is not None and not pose.in_process_bus:
        raise ConfigError(
            f"{where}: [simulator] in_process = true needs [link.{link.pose_link}] "
            "interface = 'virtual' too (the simulated rover publishes its pose there)"
        )


def _pose_rate_hz(config: Config) -> float | None:
    """The rate poses are expected at: the in-process simulated rover's, or the rate the
    pose link asks the vehicle for (None: the vehicle's own)."""
    sim, link = config.simulator, config.link
    kind = link.pose_kind
    if sim.in_process and kind == "can":
        return sim.can.pose_rate_hz
    if sim.in_process and kind == "odrive":
        return sim.odrive.encoder_rate_hz
    return link.pose_link_params.expected_pose_rate_hz


def _in_process_bus(
    params: CanLinkParams | OdriveLinkParams,
) -> CanLinkParams | OdriveLinkParams:
    """The in-process simulated rover sits on a virtual bus: an interface and channel left
    empty become ``virtual`` / ``rover``, so python-can's own config does not pull the
    link elsewhere (one that names another interface is refused by check_combination)."""
    if params.interface:
        return params
    return dataclasses.replace(params, interface="virtual", channel=params.channel or "rover")


def vehicle_problem(config: Config) -> str:
    """Why no vehicle can ever answer on this config's link ("" when one can): a bus that
    only reaches this process with no simulated rover in it."""
    if config.simulator.in_process:
        return ""
    virtual = [kind for kind, params in config.link.all_params() if params.in_process_bus]
    if virtual:
        return (
            f"{config.source}: [link.{virtual[0]}] is python-can's 'virtual' bus, which only "
            "reaches buses of this same process, and [simulator] in_process = false: nothing "
            "can answer. Set [simulator] in_process = true for the simulated rover in this "
            "process; for `sim-bridge can` in another process use a real bus or vcan0 "
            "(interface = 'socketcan'), or python-can's network interface on 127.0.0.1 "
            "(python-can-remote) where SocketCAN is missing"
        )
    return ""


def checked_trajectory_of(config: Config) -> tuple[Trajectory, float]:
    """The config's trajectory and run length, its reference finite and inside the
    workspace (``run``, ``demo`` and ``check-config``)."""
    section = config.trajectory
    trajectory = build_trajectory(section.params, config.base_dir)
    duration_s = resolve_duration_s(section.duration_s, trajectory)
    try:
        check_reference(trajectory, duration_s, section.workspace_m)
    except TrajectoryError as exc:
        raise TrajectoryError(f"{config.source}: [trajectory] {exc}") from None
    return trajectory, duration_s


def link_needs(config: Config) -> LinkNeeds:
    """What the service will ask of the link."""
    return LinkNeeds(config.service.rate_hz, config.vehicle.max_wheel_speed_radps)


def check_link(config: Config) -> None:
    """The link's own protocol checks (bandwidth, the ranges its protocol carries) against
    what the service will ask of it; the first problem is a ConfigError."""
    from rover_driver.links.can_bus import bus_problem  # noqa: PLC0415 - loads python-can

    needs = link_needs(config)
    for kind, params in config.link.all_params():
        pose_only = kind == config.link.pose_link  # it carries no setpoint
        problems = params.problems(LinkNeeds(0.0, 0.0) if pose_only else needs)
        if problems:
            raise ConfigError(f"{config.source}: {problems[0]}")
        if isinstance(params, CanLinkParams | OdriveLinkParams):  # a python-can bus
            problem = bus_problem(params, f"[link.{kind}]")
            if problem is not None:
                raise ConfigError(f"{config.source}: {problem}")


def _parse_kinds(
    table: Mapping[str, Any],
    source: str,
    section: str,
    *,
    options_cls: type[T],
    selector: str,
    kinds: Mapping[str, type],
) -> tuple[T, object]:
    """A section that selects one of several kinds (``[trajectory] name``, ``[link] kind``)
    and holds each kind's parameters in a ``[section.<kind>]`` table. Every such table
    present is validated, so a typo in one that is not selected today still fails now."""
    scalars = {k: v for k, v in table.items() if not (k in kinds and isinstance(v, dict))}
    for key, value in scalars.items():
        if isinstance(value, dict):
            raise ConfigError(
                f"{source}: [{section}.{key}] is not a known table"
                f"{did_you_mean(key, kinds)}; allowed: "
                + ", ".join(f"[{section}.{k}]" for k in kinds)
            )
    options = parse_section(options_cls, scalars, source, section)
    selected = getattr(options, selector)
    params: dict[str, object] = {
        kind: parse_section(cls, subtable(table, kind, source), source, f"{section}.{kind}")
        for kind, cls in kinds.items()
        if kind in table or kind == selected
    }
    return options, params[selected]


def config_as_dict(config: Config) -> dict[str, Any]:
    """The config as plain data (for the log's metadata and for replay)."""
    data = dataclasses.asdict(config)
    data["base_dir"] = str(config.base_dir)
    data["trajectory"]["params_type"] = type(config.trajectory.params).__name__
    data["link"]["params_type"] = type(config.link.params).__name__
    if config.link.pose_params is not None:
        data["link"]["pose_params_type"] = type(config.link.pose_params).__name__
    return data


def _check_vehicle_can_do_it(config: Config) -> None:
    """Limits above what the wheels can physically make are refused."""
    v, where = config.vehicle, config.source
    top_speed = v.wheel_radius_m * v.max_wheel_speed_radps
    if v.max_speed_mps > top_speed * (1 + 1e-9):
        raise ConfigError(
            f"{where}: [vehicle] max_speed_mps = {v.max_speed_mps:g}: must be <= {top_speed:g}"
            f" (m/s), what wheels of {v.wheel_radius_m:g} m at {v.max_wheel_speed_radps:g}"
            " rad/s can make"
        )
    top_turn = 2.0 * v.wheel_radius_m * v.max_wheel_speed_radps / v.track_width_m
    if v.max_yaw_rate_radps > top_turn * (1 + 1e-9):
        raise ConfigError(
            f"{where}: [vehicle] max_yaw_rate_radps = {v.max_yaw_rate_radps:g}: must be <= "
            f"{top_turn:g} (rad/s), spinning on the spot at the wheels' top speed"
        )
