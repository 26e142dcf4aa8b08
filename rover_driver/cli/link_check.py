"""``rover-driver link-check``: connect to the vehicle of a config and report what comes.

Opens the ``[link]`` of the config (CAN or MAVLink), listens for ``--duration`` seconds and
prints the vehicle's state, the stream rates it granted, how many poses arrived (and at
what rate), the last pose, and every rejected frame or message by reason. It never sends a
setpoint; it changes the vehicle's mode or arms it only when asked (``--guided``,
``--arm``). Exit 0 when poses arrived, 1 otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

from rover_driver.config import load_config
from rover_driver.errors import LinkError
from rover_driver.links.base import make_link
from rover_driver.links.can import CanLinkParams
from rover_driver.links.mavlink import MavlinkLink, MavlinkLinkParams

HELP = "connect to the configured vehicle, listen, and report poses, state and rejections"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, help="TOML config file with a [link] section")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    parser.add_argument(
        "--duration", type=float, default=3.0, metavar="S", help="listen this long (default 3)"
    )
    parser.add_argument("--guided", action="store_true", help="MAVLink: switch to GUIDED")
    parser.add_argument("--arm", action="store_true", help="MAVLink: arm (after --guided)")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.duration) and 0.0 < args.duration <= 3600.0):
        raise LinkError(f"--duration must be within 0..3600 s, got {args.duration}")
    config = load_config(args.config, args.set)
    params = config.link.params
    if isinstance(params, MavlinkLinkParams):
        params = dataclasses.replace(params, set_guided=args.guided, arm=args.arm)
    kwargs = {}
    if isinstance(params, CanLinkParams):
        kwargs["max_wheel_speed_radps"] = config.vehicle.max_wheel_speed_radps
    link = make_link(config.link.kind, params, **kwargs)
    print(f"link {config.link.kind}: {describe(params)}")
    with link:
        if isinstance(link, MavlinkLink):
            mode = link.vehicle_mode()
            print(
                f"vehicle heartbeat: {mode[0]} {'armed' if mode[1] else 'disarmed'}" if mode else ""
            )
            print(f"stream rates granted: {link.stream_rates()}")
        start = time.monotonic()
        poses_before = link.health().poses_received
        time.sleep(args.duration)
        health = link.health()
        elapsed = time.monotonic() - start
        sample = link.latest_pose()
    print(f"vehicle state: {health.vehicle_state}")
    print(f"frames/messages received: {health.frames_received}, sent: {health.frames_sent}")
    print(f"rejected: {dict(health.rejected) or 'none'}")
    poses = health.poses_received - poses_before
    print(f"poses: {poses} in {elapsed:.1f} s ({poses / elapsed:.1f} Hz)")
    if sample is None:
        print("error: no pose arrived", flush=True)
        return 1
    pose = sample.pose
    print(
        f"last pose: t = {pose.t:.3f} s, x = {pose.x:.3f} m, y = {pose.y:.3f} m, "
        f"θ = {pose.theta:.4f} rad"
    )
    return 0


def describe(params: object) -> str:
    if isinstance(params, MavlinkLinkParams):
        return (
            f"{params.connect} as {params.system_id}/{params.component_id}, vehicle "
            f"{params.target_system}/{params.target_component}"
        )
    if isinstance(params, CanLinkParams):
        interface = params.interface or "(python-can config)"
        return f"{interface} {params.channel}, base id 0x{params.ids.base_id:03X}"
    return repr(params)
