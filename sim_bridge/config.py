"""The simulated rover's parameters, and how ``sim-bridge`` loads them from a config file.

The simulator reads the same TOML file as the driver but only its own sections:
``[simulator]`` (start pose, ``in_process``) with ``[simulator.plant]``, ``[simulator.can]``
(its CAN node, ``[simulator.can.faults]``), ``[simulator.odrive]`` (its wheels as two
ODrive axes) and ``[simulator.mavlink]`` (it as an ArduPilot-Rover-like vehicle), and
``[link.can]`` / ``[link.odrive]`` for the bus, ids and axes, so both ends of a bus
agree, and ``[link] pose_link`` / ``[link.mavlink] connect`` for where the driver takes
its pose from (a split link). Other sections are the driver's and are not read here.
Importing this module loads no bus library.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rover_driver.errors import ConfigError
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.odrive import OdriveLinkParams
from rover_driver.params import (
    apply_overrides,
    coordinate,
    load_toml,
    param,
    parse_section,
    subtable,
)
from rover_driver.types import Pose2D

from sim_bridge.ardupilot_response import ResponseParams
from sim_bridge.plant import PlantParams

#: the Rover modes the simulated vehicle supports
SUPPORTED_MODES = ("MANUAL", "HOLD", "GUIDED")
#: custom mode while ArduPilot initialises (before "ArduPilot Ready")
INITIALISING_MODE = 16


@dataclass(frozen=True, slots=True)
class FaultParams:
    """``[simulator.can.faults]``: faults the simulated rover injects (simulation time)."""

    pose_dropout_start_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="stop publishing poses here; -1: never"
    )
    pose_dropout_s: float = param(0.0, unit="s", ge=0.0, le=1e6, description="for this long")
    status_stop_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="stop the status frames here; -1: never"
    )
    silent_from_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="the bus goes dead here; -1: never"
    )
    corrupt_probability: float = param(
        0.0, ge=0.0, le=1.0, description="chance that a sent frame has one bit flipped"
    )
    seed: int = param(0, ge=0, le=2**32 - 1, description="seed of the corruption")


@dataclass(frozen=True, slots=True)
class CanNodeParams:
    """``[simulator.can]``: what the simulated rover publishes and its watchdog."""

    pose_rate_hz: float = param(100.0, unit="Hz", ge=1.0, le=1000.0, description="pose frames")
    feedback_rate_hz: float = param(
        50.0, unit="Hz", ge=1.0, le=1000.0, description="wheel feedback frames"
    )
    status_rate_hz: float = param(10.0, unit="Hz", ge=0.5, le=100.0, description="status frames")
    setpoint_timeout_s: float = param(
        0.3, unit="s", gt=0.0, le=10.0, description="watchdog: stop the wheels after this silence"
    )
    faults: FaultParams = param(default_factory=FaultParams, description="injected faults")


@dataclass(frozen=True, slots=True)
class OdriveNodeParams:
    """``[simulator.odrive]``: the two simulated ODrive axes (node ids, directions and gear
    ratio are the driver's ``[link.odrive]``, so both ends agree). The defaults are ODrive's
    own (firmware 0.6): heartbeat every 100 ms, encoder estimates every 10 ms."""

    heartbeat_rate_hz: float = param(
        10.0, unit="Hz", ge=0.5, le=1000.0, description="Heartbeat (heartbeat_msg_rate_ms)"
    )
    encoder_rate_hz: float = param(
        100.0,
        unit="Hz",
        ge=1.0,
        le=1000.0,
        description="Get_Encoder_Estimates (encoder_msg_rate_ms)",
    )
    vel_ramp_rate_turns_s2: float = param(
        100.0,
        unit="turn/s²",
        gt=0.0,
        le=1e6,
        description="controller.config.vel_ramp_rate: how fast a velocity setpoint is "
        "approached in VEL_RAMP input mode",
    )
    watchdog_timeout_s: float = param(
        0.5,
        unit="s",
        ge=0.0,
        le=60.0,
        description="config.watchdog_timeout with enable_watchdog: no message to the axis for "
        "this long → WATCHDOG_TIMER_EXPIRED and IDLE; 0: watchdog off",
    )
    vel_limit_turns_per_s: float = param(
        50.0,
        unit="turn/s",
        gt=0.0,
        le=1000.0,
        description="controller.config.vel_limit: setpoints are clamped to it",
    )


@dataclass(frozen=True, slots=True)
class MavlinkVehicleParams:
    """``[simulator.mavlink]``: the simulated ArduPilot Rover. The defaults are the real
    autopilot's (ArduPilot Rover 4.8, skid-steer, as recorded in
    ``../shared/data/ardupilot-rover-skid/``); each key named after a parameter is served
    under that ArduPilot name (PARAM_REQUEST_LIST / PARAM_SET)."""

    system_id: int = param(1, ge=1, le=255, description="the vehicle's system id (SYSID_THISMAV)")
    component_id: int = param(1, ge=1, le=255, description="the autopilot's component id")
    initial_mode: str = param(
        "MANUAL", choices=SUPPORTED_MODES, description="mode after boot (INITIAL_MODE)"
    )
    ideal: bool = param(
        False,
        description="true: today's instant vehicle (setpoints applied at once, no boot, "
        "streams at any rate); false: ArduPilot's controllers, loop, boot and limits",
    )
    boot_time_s: float = param(
        41.999,
        unit="s",
        ge=0.0,
        le=600.0,
        description="boot until the position estimate (arming possible); the recorded boot "
        "is scaled to it; 0: ready at once",
    )
    loop_rate_hz: float = param(
        50.0,
        unit="Hz",
        ge=10.0,
        le=400.0,
        description="SCHED_LOOP_RATE: the vehicle loop; a stream interval under 1.25 loop "
        "periods is refused",
    )
    stream_rate_hz: float = param(
        1.0,
        unit="Hz",
        ge=0.0,
        le=50.0,
        description="MAV1_POSITION / MAV1_EXTRA1 / MAV1_EXT_STAT: default telemetry without "
        "any request",
    )
    guided_timeout_s: float = param(
        3.0, unit="s", gt=0.0, le=60.0, description="stop when setpoints stop this long"
    )
    max_speed_mps: float = param(3.0, unit="m/s", gt=0.0, le=50.0, description="WP_SPEED")
    max_turn_rate_radps: float = param(
        math.radians(120.0), unit="rad/s", gt=0.0, le=50.0, description="ATC_STR_RAT_MAX"
    )
    accel_max_mps2: float = param(1.0, unit="m/s²", ge=0.0, le=100.0, description="ATC_ACCEL_MAX")
    decel_max_mps2: float = param(
        0.0, unit="m/s²", ge=0.0, le=100.0, description="ATC_DECEL_MAX; 0: = ATC_ACCEL_MAX"
    )
    turn_accel_max_radps2: float = param(
        math.radians(120.0), unit="rad/s²", ge=0.0, le=1000.0, description="ATC_STR_ACC_MAX"
    )
    turn_decel_max_radps2: float = param(
        0.0, unit="rad/s²", ge=0.0, le=1000.0, description="ATC_STR_DEC_MAX; 0: = ATC_STR_ACC_MAX"
    )
    home_lat_deg: float = param(
        -35.3632621, unit="deg", ge=-90.0, le=90.0, description="home / EKF origin latitude"
    )
    home_lon_deg: float = param(
        149.1652374, unit="deg", ge=-180.0, le=180.0, description="home / EKF origin longitude"
    )
    home_alt_m: float = param(584.0, unit="m", ge=-500.0, le=10000.0, description="home altitude")
    response: ResponseParams = param(
        default_factory=ResponseParams, description="the speed and turn-rate controllers' fit"
    )
    arming_refused_reason: str = param(
        "", description="non-empty: refuse to arm with 'PreArm: <this>' (after the boot)"
    )
    signing_key_file: str = param(
        "", description="MAVLink 2 signing key file (mode 600); empty: no signing"
    )
    require_signing: bool = param(True, description="with a key: ignore unsigned messages")
    heartbeat_stop_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="fault: no heartbeat from here on; -1: never"
    )
    pose_dropout_start_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="fault: stop the pose streams here"
    )
    pose_dropout_s: float = param(0.0, unit="s", ge=0.0, le=1e6, description="for this long")
    operator_mode_at_s: float = param(
        -1.0,
        unit="s",
        ge=-1.0,
        le=1e6,
        description="the operator switches to operator_mode at this time; -1: never",
    )
    operator_mode: str = param("HOLD", choices=SUPPORTED_MODES, description="... to this mode")
    operator_guided_at_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="the operator switches back to GUIDED here"
    )
    operator_disarm_at_s: float = param(
        -1.0, unit="s", ge=-1.0, le=1e6, description="the operator disarms here; -1: never"
    )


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
    odrive: OdriveNodeParams = param(
        default_factory=OdriveNodeParams, description="its wheels as two ODrive axes"
    )
    mavlink: MavlinkVehicleParams = param(
        default_factory=MavlinkVehicleParams, description="it as a MAVLink vehicle"
    )

    def start_pose(self) -> Pose2D:
        return Pose2D(0.0, self.initial_x_m, self.initial_y_m, self.initial_theta_rad)


#: where the simulated rover can publish its pose besides its wheels' link ([link] pose_link)
SIM_POSE_LINKS = ("", "can", "mavlink", "odrive")


@dataclass(frozen=True)
class SimConfig:
    """What ``sim-bridge`` reads from a config file."""

    simulator: SimulatorParams = field(default_factory=SimulatorParams)
    can_bus: CanLinkParams = field(default_factory=CanLinkParams)
    odrive: OdriveLinkParams = field(default_factory=OdriveLinkParams)
    source: str = "<defaults>"
    #: ``[link] pose_link``: the driver takes the pose from this link ("": the wheels')
    pose_link: str = ""
    #: ``[link.mavlink] connect``: where the driver listens for a MAVLink pose source
    mavlink_connect: str = ""


def load_sim_config(path: Path | str | None, overrides: Sequence[str] = ()) -> SimConfig:
    """``[simulator]`` and ``[link.can]`` of a config file (None: defaults), with
    ``section.key=value`` overrides; other sections are left to the driver."""
    source = "<defaults>" if path is None else str(path)
    table = {} if path is None else load_toml(Path(path))
    table = apply_overrides(table, overrides, source)
    link = subtable(table, "link", source)
    pose_link = link.get("pose_link", "")
    if pose_link not in SIM_POSE_LINKS:
        raise ConfigError(
            f"{source}: [link] pose_link = {pose_link!r}: the simulated rover publishes its "
            f"pose on one of {', '.join(repr(k) for k in SIM_POSE_LINKS)}"
        )
    mavlink = parse_section(
        MavlinkLinkParams,
        subtable(link, "mavlink", source, where="[link] mavlink"),
        source,
        "link.mavlink",
    )
    return SimConfig(
        simulator=parse_section(
            SimulatorParams, subtable(table, "simulator", source), source, "simulator"
        ),
        can_bus=parse_section(
            CanLinkParams, subtable(link, "can", source, where="[link] can"), source, "link.can"
        ),
        odrive=parse_section(
            OdriveLinkParams,
            subtable(link, "odrive", source, where="[link] odrive"),
            source,
            "link.odrive",
        ),
        source=source,
        pose_link=pose_link,
        mavlink_connect=mavlink.connect,
    )
