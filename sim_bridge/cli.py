"""``sim-bridge``: run the simulated rover.

* ``sim-bridge can``: the rover on a CAN bus, speaking the driver's protocol, in real time.
  With ``--config`` it takes the bus and ids from ``[link.can]`` and the rover from
  ``[simulator]`` of the driver's own config file, so both ends agree
  (:mod:`sim_bridge.config` reads only those sections). python-can's
  ``virtual`` bus only reaches buses of the same process: for a separate process use
  ``--interface socketcan --channel vcan0`` on a Linux host, or ``--serve-remote
  [HOST:]PORT`` anywhere (python-can-remote's server on the rover's in-process bus; the
  driver joins with ``interface = "remote"``, ``channel = "ws://HOST:PORT/"``).
* ``sim-bridge odrive``: the rover's wheels as two ODrive axes (CANSimple, ODrive's DBC) on
  a CAN bus, axes from ``[link.odrive]``, behaviour from ``[simulator.odrive]``; the same bus
  options as ``sim-bridge can``, ``--serve-remote`` included.
* ``sim-bridge mavlink --connect STRING``: the rover as an ArduPilot-Rover-like MAVLink
  vehicle (GUIDED, arming, stream intervals, guided timeout), in real time or, with
  ``--lockstep DT``, one step per accepted setpoint for a fast deterministic closed loop.
* ``sim-bridge open-loop``: drive the plant with a constant (v, ω) and print its path as
  CSV (t, x, y, θ), a quick way to check the plant model and a vehicle's geometry.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import threading
import urllib.parse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rover_driver import __version__
from rover_driver.console import (
    DefaultsHelpFormatter,
    add_logging_arguments,
    run_command,
    stop_requests,
)
from rover_driver.control import unicycle
from rover_driver.errors import UsageError
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import connection_problem, peer_connection
from rover_driver.links.odrive import OdriveLinkParams
from rover_driver.types import Twist

from sim_bridge import plant
from sim_bridge.config import SIM_POSE_LINKS, load_sim_config
from sim_bridge.runner import RealTimeRunner
from sim_bridge.split_node import SplitSimNode, rover_nodes

if TYPE_CHECKING:
    from sim_bridge.can_node import CanSimNode
    from sim_bridge.odrive_node import OdriveSimNode

log = logging.getLogger("sim_bridge")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sim-bridge", description="The simulated rover.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_logging_arguments(parser, top=True)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    defaults = DefaultsHelpFormatter

    can_cmd = commands.add_parser(
        "can",
        help="run the simulated rover on a CAN bus in real time (until Ctrl-C)",
        formatter_class=defaults,
    )
    _bus_node_arguments(can_cmd, "can")
    odrive_cmd = commands.add_parser(
        "odrive",
        help="run the simulated rover's wheels as two ODrive axes (CANSimple) on a CAN bus "
        "in real time (until Ctrl-C)",
        formatter_class=defaults,
    )
    _bus_node_arguments(odrive_cmd, "odrive")

    mav_cmd = commands.add_parser(
        "mavlink",
        help="run the simulated rover as an ArduPilot-Rover-like MAVLink vehicle",
        formatter_class=defaults,
    )
    mav_cmd.add_argument(
        "--connect",
        required=True,
        metavar="STRING",
        help="pymavlink connection string, e.g. udpout:127.0.0.1:14550 or tcpin:127.0.0.1:5760",
    )
    mav_cmd.add_argument(
        "--config", type=Path, metavar="FILE", help="driver config: [simulator] is used"
    )
    mav_cmd.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    mav_cmd.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    mav_cmd.add_argument(
        "--step", type=float, default=0.001, metavar="S", help="plant step in real time"
    )
    mav_cmd.add_argument(
        "--lockstep",
        type=float,
        metavar="DT",
        help="lock-step: advance DT seconds per accepted setpoint instead of real time",
    )

    open_loop = commands.add_parser(
        "open-loop",
        help="drive the plant with a constant (v, ω) and print t,x,y,theta as CSV",
        formatter_class=defaults,
    )
    open_loop.add_argument(
        "--v", type=float, default=0.5, metavar="MPS", help="forward speed (m/s)"
    )
    open_loop.add_argument(
        "--omega", type=float, default=0.0, metavar="RADPS", help="yaw rate (rad/s)"
    )
    open_loop.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds")
    open_loop.add_argument(
        "--rate", type=float, default=10.0, metavar="HZ", help="output rows per second"
    )
    for sub in (can_cmd, odrive_cmd, mav_cmd, open_loop):
        add_logging_arguments(sub, top=False)
    return parser


def _bus_node_arguments(command: argparse.ArgumentParser, kind: str) -> None:
    """The options of a simulated node on a CAN bus (``can``, ``odrive``)."""
    command.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help=f"driver config: [link.{kind}] and [simulator]",
    )
    command.add_argument(
        "--interface", metavar="NAME", help="python-can interface (overrides the config)"
    )
    command.add_argument(
        "--channel", metavar="NAME", help="bus channel, e.g. vcan0 (overrides the config)"
    )
    command.add_argument("--bitrate", type=int, metavar="N", help="bit/s (overrides the config)")
    command.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    command.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    command.add_argument(
        "--step", type=float, default=0.001, metavar="S", help="plant step (default 0.001 s)"
    )
    command.add_argument(
        "--pose-link",
        choices=SIM_POSE_LINKS,
        help="also publish the rover's pose on this link, as the driver's split link takes "
        "it ([link] pose_link): 'can' (the project's pose frames, [link.can]), 'odrive' (two "
        "axes' encoder estimates, [link.odrive]) or 'mavlink' (an autopilot's estimate); "
        "default: the config's [link] pose_link",
    )
    command.add_argument(
        "--pose-connect",
        metavar="STRING",
        help="with --pose-link mavlink: the vehicle's pymavlink connection (default: the "
        "other end of [link.mavlink] connect, e.g. udpout:127.0.0.1:14550 for udpin:...)",
    )
    command.add_argument(
        "--serve-remote",
        nargs="?",
        const="",
        metavar="[HOST:]PORT",
        help="put the rover on an in-process bus and serve it to other processes with "
        "python-can-remote (clients: interface 'remote', channel ws://HOST:PORT/); no "
        "value: the address of the config's remote channel, else 127.0.0.1:54701",
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    runners = {
        "can": run_can,
        "odrive": run_can,
        "mavlink": run_mavlink,
        "open-loop": run_open_loop,
    }
    return run_command(lambda: runners[args.command](args), args, ("sim_bridge", "rover_driver"))


def run_can(args: argparse.Namespace) -> int:
    """``sim-bridge can`` and ``sim-bridge odrive``: the simulated rover's wheels on a CAN
    bus and, with a pose source, its pose on that link too."""
    kind = args.command
    config = load_sim_config(args.config, args.set)
    pose_link = config.pose_link if args.pose_link is None else args.pose_link
    pose_link = "" if pose_link == kind else pose_link
    buses = [kind] + ([pose_link] if pose_link in ("can", "odrive") else [])
    overrides = list(args.set)
    for bus in buses:  # --interface, --channel, --bitrate: every CAN bus of the rover
        for key in ("interface", "channel"):
            if getattr(args, key) is not None:  # as a TOML string, so "0" stays a string
                overrides.append(f"link.{bus}.{key}={json.dumps(getattr(args, key))}")
        if args.bitrate is not None:
            overrides.append(f"link.{bus}.bitrate={args.bitrate}")
    config = load_sim_config(args.config, overrides)
    _check_timing(args)
    bus_params: CanLinkParams | OdriveLinkParams = (
        config.odrive if kind == "odrive" else config.can_bus
    )
    pose_bus: CanLinkParams | OdriveLinkParams | None = None
    if pose_link == "can":
        pose_bus = config.can_bus
    elif pose_link == "odrive":
        pose_bus = config.odrive
    served: contextlib.AbstractContextManager[object] = contextlib.nullcontext()
    if args.serve_remote is not None:
        from rover_driver.links.can_server import CanServer  # noqa: PLC0415

        host, port = _serve_address(args.serve_remote, bus_params)
        bus_params = dataclasses.replace(bus_params, interface="virtual", channel="sim-bridge")
        if pose_bus is not None:  # one served bus for the wheels and the pose frames
            pose_bus = dataclasses.replace(pose_bus, interface="virtual", channel="sim-bridge")
        served = CanServer(bus_params.interface, bus_params.channel, host, port)
    elif bus_params.in_process_bus:
        log.warning(
            "the 'virtual' bus only reaches buses of this process: no driver in another "
            "process can see this rover (use vcan0 / a real bus, or --serve-remote)"
        )
    pose_connect = ""
    if pose_link == "mavlink":
        pose_connect = args.pose_connect or peer_connection(config.mavlink_connect) or ""
        problem = connection_problem(pose_connect) if pose_connect else "is needed"
        if problem:
            raise UsageError(
                f"--pose-connect {problem} (the driver's [link.mavlink] connect = "
                f"{config.mavlink_connect!r} has no network peer to derive it from)"
            )
    node = rover_nodes(config.simulator, kind, bus_params, pose_link, pose_bus, pose_connect)
    where = f"{bus_params.interface or '(python-can config)'} {bus_params.channel or ''}"
    with served, node:
        log.info("simulated rover: %s on %s", _wheels_name(bus_params), where)
        if pose_link:
            log.info("its pose on %s", pose_connect or "the project's CAN pose frames")
        _run_until_stopped(RealTimeRunner(node, step_s=args.step), args.duration)
    print(_summary(node))
    return 0


def _wheels_name(bus_params: CanLinkParams | OdriveLinkParams) -> str:
    if isinstance(bus_params, OdriveLinkParams):
        return (
            f"wheels as ODrive axes, left node {bus_params.left_node_id}, right node "
            f"{bus_params.right_node_id} (DBC {bus_params.dbc_version})"
        )
    return f"CAN node, base id 0x{bus_params.ids.base_id:03X}"


def _summary(node: CanSimNode | OdriveSimNode | SplitSimNode) -> str:
    """The line ``sim-bridge can`` / ``odrive`` prints when it stops."""
    from sim_bridge.can_node import CanSimNode  # noqa: PLC0415
    from sim_bridge.odrive_node import OdriveSimNode  # noqa: PLC0415

    wheels = node.wheels if isinstance(node, SplitSimNode) else node
    t_s = wheels.rover.state.t
    if isinstance(wheels, OdriveSimNode):
        states = ", ".join(
            f"{name} {wheels.codec.state_name(axis.state)}"
            + (f" {'+'.join(wheels.codec.error_names(axis.error))}" if axis.error else "")
            for name, axis in (("left", wheels.left), ("right", wheels.right))
        )
        line = (
            f"simulated {t_s:.3f} s: {wheels.setpoints_received} velocity setpoints, "
            f"rejected {dict(wheels.rejected) or 'none'}, axes {states}"
        )
    else:
        assert isinstance(wheels, CanSimNode)
        line = (
            f"simulated {t_s:.3f} s: {wheels.setpoints_received} setpoints, "
            f"rejected {dict(wheels.rejected) or 'none'}, watchdog "
            f"{'tripped' if wheels.watchdog_tripped else 'ok'}"
        )
    if isinstance(node, SplitSimNode):
        pose = node.pose
        if isinstance(pose, CanSimNode | OdriveSimNode):
            line += f"; pose node rejected {dict(pose.rejected) or 'none'}"
        else:
            line += (
                f"; pose vehicle: {pose.rejected} bad messages, {pose.setpoints_refused} "
                "setpoints ignored"
            )
    return line


def _serve_address(text: str, bus_params: CanLinkParams | OdriveLinkParams) -> tuple[str, int]:
    """Where ``--serve-remote`` listens: its value, or the config's remote channel."""
    from rover_driver.links.can_server import (  # noqa: PLC0415
        DEFAULT_PORT,
        REMOTE_INTERFACE,
        parse_address,
    )

    if text:
        return parse_address(text)
    if bus_params.interface == REMOTE_INTERFACE and bus_params.channel:
        url = urllib.parse.urlsplit(
            bus_params.channel if "://" in bus_params.channel else f"ws://{bus_params.channel}"
        )
        return url.hostname or "127.0.0.1", url.port or DEFAULT_PORT
    return "127.0.0.1", DEFAULT_PORT


def run_mavlink(args: argparse.Namespace) -> int:
    problem = connection_problem(args.connect)
    if problem:
        raise UsageError(f"--connect {problem}")
    from rover_driver.links.mavlink_adapter import rover_mode_name  # noqa: PLC0415

    from sim_bridge.mavlink_node import MavlinkSimVehicle  # noqa: PLC0415 - loads pymavlink

    config = load_sim_config(args.config, args.set)
    _check_timing(args)
    if args.lockstep is not None and not (
        math.isfinite(args.lockstep) and 1e-4 <= args.lockstep <= 1.0
    ):
        raise UsageError(f"--lockstep must be within 0.0001..1 s, got {args.lockstep}")
    sim = config.simulator
    rover = plant.SimulatedRover(sim.plant, sim.start_pose())
    vehicle = MavlinkSimVehicle(rover, args.connect, sim.mavlink, lockstep_dt_s=args.lockstep)
    with vehicle:
        log.info(
            "simulated ArduPilot-like rover on %s (system %d, %s)",
            args.connect,
            sim.mavlink.system_id,
            f"lock-step {args.lockstep} s" if args.lockstep else "real time",
        )
        if args.lockstep is None:
            _run_until_stopped(RealTimeRunner(vehicle, step_s=args.step), args.duration)
        else:
            _run_until_stopped(_Idle(), args.duration)  # the receive thread does the work
    last = vehicle.last_command
    print(
        f"simulated {rover.state.t:.3f} s: {vehicle.setpoints_received} setpoints "
        f"({vehicle.setpoints_refused} refused, {vehicle.rejected} bad or unsigned messages), "
        f"mode {rover_mode_name(vehicle.mode)}, "
        f"{'armed' if vehicle.armed else 'disarmed'}, last setpoint "
        f"v = {last.v:.3f} m/s, ω = {last.omega:.3f} rad/s",
        flush=True,
    )
    return 0


class _Idle:
    """A runner that only waits (lock-step vehicles step on their receive thread)."""

    def __init__(self) -> None:
        self._stop = threading.Event()

    def run_for(self, duration_s: float) -> None:
        self._stop.wait(None if math.isinf(duration_s) else duration_s)

    def stop(self, timeout_s: float = 0.0) -> None:
        del timeout_s
        self._stop.set()


def _check_timing(args: argparse.Namespace) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    if not (math.isfinite(args.step) and 1e-4 <= args.step <= 0.1):
        raise UsageError(f"--step must be within 0.0001..0.1 s, got {args.step}")


def _run_until_stopped(runner: RealTimeRunner | _Idle, duration_s: float | None) -> None:
    """Run until the duration is over, SIGINT, SIGTERM or SIGHUP (the driver's one signal
    path: a stop request the runner takes at its next step)."""
    with stop_requests(lambda: runner.stop(timeout_s=0.0)):
        runner.run_for(math.inf if duration_s is None else duration_s)


def run_open_loop(args: argparse.Namespace) -> int:
    values = (args.v, args.omega, args.duration, args.rate)
    if not all(math.isfinite(v) for v in values) or args.duration <= 0 or args.rate <= 0:
        raise UsageError("--v and --omega must be finite; --duration and --rate must be > 0")
    rows = round(args.duration * args.rate)
    if rows > 1_000_000:
        raise UsageError("more than 1,000,000 rows requested")
    dt = 1.0 / args.rate
    state = unicycle.PlantState(0.0, 0.0, 0.0, 0.0)
    command = Twist(args.v, args.omega)
    print("t_s,x_m,y_m,theta_rad")
    for k in range(rows + 1):
        pose = unicycle.measure(unicycle.PlantState(k * dt, state.x, state.y, state.theta))
        print(f"{pose.t:.6f},{pose.x:.6f},{pose.y:.6f},{pose.theta:.6f}")
        state = unicycle.step(state, command, dt)
    return 0
