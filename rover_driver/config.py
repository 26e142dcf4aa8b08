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
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from sim_bridge.can_node import CanNodeParams
from sim_bridge.mavlink_node import MavlinkVehicleParams
from sim_bridge.plant import PlantParams

from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.errors import ConfigError
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.params import coordinate, describe_bounds, param
from rover_driver.recording.recorder import RecordingParams
from rover_driver.service import ServiceParams
from rover_driver.trajectory_catalog import TRAJECTORY_KINDS
from rover_driver.types import Pose2D

T = TypeVar("T")

#: the transports' parameter classes by kind: the keys of [link.<kind>]
LINK_PARAMS: dict[str, type] = {"can": CanLinkParams, "mavlink": MavlinkLinkParams}


@dataclass(frozen=True, slots=True)
class SimulatorParams:
    """``[simulator]``: the simulated rover (in-process or ``sim-bridge``)."""

    initial_x_m: float = coordinate(0.0, description="start pose of the simulated rover, x")
    initial_y_m: float = coordinate(0.0, description="start pose of the simulated rover, y")
    initial_theta_rad: float = param(
        0.0, unit="rad", ge=-math.pi, le=math.pi, description="start heading of the simulated rover"
    )
    in_process: bool = param(
        False, description="rover-driver run starts the simulated rover on its own virtual CAN bus"
    )
    plant: PlantParams = param(default_factory=PlantParams, description="the simulated rover")
    can: CanNodeParams = param(default_factory=CanNodeParams, description="its CAN node")
    mavlink: MavlinkVehicleParams = param(
        default_factory=MavlinkVehicleParams, description="it as a MAVLink vehicle"
    )

    def start_pose(self) -> Pose2D:
        return Pose2D(0.0, self.initial_x_m, self.initial_y_m, self.initial_theta_rad)


@dataclass(frozen=True, slots=True)
class TrajectoryOptions:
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


@dataclass(frozen=True, slots=True)
class LinkOptions:
    """The scalar keys of ``[link]``."""

    kind: str = param("can", choices=tuple(LINK_PARAMS), description="which transport")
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
    max_pose_time_jump_s: float = param(
        5.0,
        unit="s",
        gt=0.0,
        le=3600.0,
        description="a pose time jumping further ahead than the local clock is rejected",
    )


@dataclass(frozen=True)
class TrajectoryConfig:
    """``[trajectory]``: which trajectory, its parameters, and how long to run it."""

    name: str = "paper_aperiodic"
    duration_s: float = 0.0  # 0: the trajectory's own end, or 20 s for endless shapes
    params: object = field(default_factory=PaperAperiodic)
    anchor: str = "absolute"


@dataclass(frozen=True)
class LinkConfig:
    """``[link]``: which transport, and its parameters from ``[link.<kind>]``."""

    kind: str = "can"
    params: object = field(default_factory=CanLinkParams)
    options: LinkOptions = field(default_factory=LinkOptions)


@dataclass(frozen=True)
class Config:
    controller: ControllerParams = field(default_factory=ControllerParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    service: ServiceParams = field(default_factory=ServiceParams)
    simulator: SimulatorParams = field(default_factory=SimulatorParams)
    recording: RecordingParams = field(default_factory=RecordingParams)
    link: LinkConfig = field(default_factory=LinkConfig)
    source: str = "<defaults>"
    base_dir: Path = field(default_factory=Path.cwd)


SECTIONS: dict[str, type] = {
    "controller": ControllerParams,
    "vehicle": VehicleParams,
    "service": ServiceParams,
    "simulator": SimulatorParams,
    "recording": RecordingParams,
}


def load_config(path: Path | str | None, overrides: Sequence[str] = ()) -> Config:
    """Read, override (``section.key=value``) and validate a config file (None: defaults)."""
    if path is None:
        return parse_config(apply_overrides({}, overrides, "<defaults>"), "<defaults>", Path.cwd())
    path = Path(path)
    try:
        with path.open("rb") as handle:
            table = tomllib.load(handle)
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: config file not found") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file: {exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    table = apply_overrides(table, overrides, str(path))
    return parse_config(table, str(path), path.resolve().parent)


def apply_overrides(
    table: Mapping[str, Any], overrides: Sequence[str], source: str
) -> dict[str, Any]:
    """A copy of ``table`` with ``dotted.key=value`` overrides; values are TOML, and a bare
    word that is not TOML is taken as a string (``trajectory.name=circle``)."""
    result: dict[str, Any] = _deep_copy(table)
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = [p.strip() for p in key.strip().split(".")]
        if not sep or len(parts) < 2 or not all(parts):
            raise ConfigError(f"override {item!r}: expected section.key=value")
        try:
            value = tomllib.loads(f"value = {text.strip()}")["value"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        node = result
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{source}: override {item!r}: {part} is not a table")
            node = child
        node[parts[-1]] = value
    return result


def parse_config(table: Mapping[str, Any], source: str, base_dir: Path) -> Config:
    """Validate a parsed TOML table into a :class:`Config`."""
    allowed = (*SECTIONS, "trajectory", "link")
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown section [{key}]; allowed: {', '.join(allowed)}")
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        sections[name] = parse_section(cls, _table(table, name, source), source, name)
    trajectory, trajectory_params = _parse_kinds(
        _table(table, "trajectory", source),
        source,
        "trajectory",
        options_cls=TrajectoryOptions,
        selector="name",
        kinds=TRAJECTORY_KINDS,
    )
    link, link_params = _parse_kinds(
        _table(table, "link", source),
        source,
        "link",
        options_cls=LinkOptions,
        selector="kind",
        kinds=LINK_PARAMS,
    )
    config = Config(
        trajectory=TrajectoryConfig(
            trajectory.name, trajectory.duration_s, trajectory_params, trajectory.anchor
        ),
        link=LinkConfig(link.kind, link_params, link),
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
    if sim.in_process:
        params = link.params
        if not (isinstance(params, CanLinkParams) and params.interface == "virtual"):
            raise ConfigError(
                f"{where}: [simulator] in_process = true needs [link] kind = 'can' with "
                "[link.can] interface = 'virtual'; for MAVLink run `sim-bridge mavlink` instead"
            )
        pose_rate_hz = sim.can.pose_rate_hz
    elif isinstance(link.params, MavlinkLinkParams):
        pose_rate_hz = link.params.pose_rate_hz
    else:
        pose_rate_hz = None
    if isinstance(link.params, CanLinkParams) and config.vehicle.max_wheel_speed_radps > 300.0:
        raise ConfigError(
            f"{where}: [vehicle] max_wheel_speed_radps = {config.vehicle.max_wheel_speed_radps:g}:"
            " must be <= 300 (rad/s) on CAN, the most the protocol carries"
        )
    _check_vehicle_can_do_it(config)
    _check_link_can_carry_it(config)
    if pose_rate_hz is not None and service.clock == "realtime":
        shortest_s = 2.0 / pose_rate_hz
        if service.pose_timeout_s < shortest_s:
            raise ConfigError(
                f"{where}: [service] pose_timeout_s = {service.pose_timeout_s:g}: must be >= "
                f"{shortest_s:g} (s), two pose periods at {pose_rate_hz:g} Hz, or every "
                "late pose is a failsafe"
            )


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
                f"{source}: [{section}.{key}] is not a known table; allowed: "
                + ", ".join(f"[{section}.{k}]" for k in kinds)
            )
    options = parse_section(options_cls, scalars, source, section)
    selected = getattr(options, selector)
    params: dict[str, object] = {
        kind: parse_section(cls, _table(table, kind, source), source, f"{section}.{kind}")
        for kind, cls in kinds.items()
        if kind in table or kind == selected
    }
    return options, params[selected]


def parse_section(cls: type[T], table: Mapping[str, Any], source: str, section: str) -> T:
    """Build the parameter dataclass ``cls`` from a TOML table, checking every key's type,
    range and choices against its :func:`~rover_driver.params.param` schema."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    for key in table:
        if key not in fields:
            allowed = ", ".join(fields) or "(no keys)"
            raise ConfigError(f"{source}: [{section}] unknown key {key!r}; allowed: {allowed}")
    values: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in table:
            continue
        kind = hints[name]
        raw = table[name]
        where = f"{source}: [{section}] {name} = {raw!r}"
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            subsection = f"{section}.{name}"
            nested = _table(table, name, source, where=f"[{section}] {name}")
            values[name] = parse_section(kind, nested, source, subsection)
            continue
        values[name] = _check_value(kind, raw, f, where)
    return cls(**values)


def _check_value(kind: Any, raw: Any, f: dataclasses.Field[Any], where: str) -> Any:
    meta = f.metadata
    if kind is bool:
        if not isinstance(raw, bool):
            raise ConfigError(f"{where}: must be true or false")
        return raw
    if kind is float or kind is int:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ConfigError(f"{where}: must be a number, {describe_bounds(f)}")
        if kind is int and not isinstance(raw, int):
            raise ConfigError(f"{where}: must be a whole number, {describe_bounds(f)}")
        number = float(raw)
        if not math.isfinite(number) or not _within(number, meta):
            raise ConfigError(f"{where}: must be {describe_bounds(f)}")
        return int(raw) if kind is int else number
    if kind is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{where}: must be a string, {describe_bounds(f)}")
        if meta.get("choices") and raw not in meta["choices"]:
            raise ConfigError(f"{where}: must be {describe_bounds(f)}")
        return raw
    raise ConfigError(f"{where}: unsupported parameter type {kind!r}")  # a programming error


def _within(number: float, meta: Mapping[str, Any]) -> bool:
    ge, gt, le, lt = (meta.get(key) for key in ("ge", "gt", "le", "lt"))
    return (
        (ge is None or number >= ge)
        and (gt is None or number > gt)
        and (le is None or number <= le)
        and (lt is None or number < lt)
    )


def _table(
    table: Mapping[str, Any], key: str, source: str, *, where: str | None = None
) -> Mapping[str, Any]:
    value = table.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {where or key} = {value!r}: must be a table")
    return value


def _deep_copy(table: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in table.items()}


def config_as_dict(config: Config) -> dict[str, Any]:
    """The config as plain data (for the log's metadata and for replay)."""
    data = dataclasses.asdict(config)
    data["base_dir"] = str(config.base_dir)
    data["trajectory"]["params_type"] = type(config.trajectory.params).__name__
    data["link"]["params_type"] = type(config.link.params).__name__
    return data


#: bits of a classic CAN frame with 8 data bytes, including stuffing (worst case ≈ 135)
_CAN_FRAME_BITS = 135
#: bytes of a MAVLink 2 SET_POSITION_TARGET_LOCAL_NED on the wire (51 payload + 12 framing)
_MAVLINK_SETPOINT_BYTES = 63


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


def _check_link_can_carry_it(config: Config) -> None:
    """A loop rate the link's bandwidth cannot carry is refused."""
    params, rate, where = config.link.params, config.service.rate_hz, config.source
    if isinstance(params, CanLinkParams) and params.bitrate > 0:
        capacity = params.bitrate / _CAN_FRAME_BITS
        # per period: a setpoint from us and, from the vehicle, a pose (two frames); plus
        # feedback, status and our heartbeat at up to 60 frames/s
        needed = 3.0 * rate + 60.0
        if needed > 0.7 * capacity:
            raise ConfigError(
                f"{where}: [service] rate_hz = {rate:g}: needs about {needed:.0f} CAN frames/s,"
                f" more than 70 % of what [link.can] bitrate = {params.bitrate} carries"
                f" (≈ {capacity:.0f} frames/s)"
            )
    if isinstance(params, MavlinkLinkParams) and not params.connect.startswith(("udp", "tcp")):
        needed_bps = rate * _MAVLINK_SETPOINT_BYTES * 10 + 200  # 8N1; heartbeat and commands
        if needed_bps > 0.8 * params.baud:
            raise ConfigError(
                f"{where}: [service] rate_hz = {rate:g}: setpoints need about "
                f"{needed_bps:.0f} bit/s, more than 80 % of [link.mavlink] baud = {params.baud}"
            )
