"""``rover-driver link-check``: connect to the vehicle of a config and report what comes.

Opens the ``[link]`` of the config (CAN, MAVLink or ODrive; both halves of a split link),
waits for a first pose as a run does (up to ``[service] pose_wait_timeout_s``: a cold SITL
has none for ~42 s), listens for ``--duration`` seconds and
prints the vehicle's state, the stream rates it granted, how many poses arrived (and at
what rate), the last pose, and every rejected frame or message by reason. It never sends a
setpoint; it changes the vehicle's mode or arms it only when asked (``--guided``,
``--arm``; the config's ``[link.mavlink] set_guided`` / ``arm`` are for runs and ignored
here), and then leaves it as
``[link.mavlink] on_finish`` says when it ends, as a run does. SIGINT (Ctrl-C), SIGTERM
and SIGHUP end the listening early with the same report. Exit 0 when poses arrived, 3
(the vehicle is not there) otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time

from rover_driver.app.config import check_link, load_config, vehicle_problem
from rover_driver.app.links import configured_link, link_setup
from rover_driver.cli.output import add_config_argument, config_layers, config_path
from rover_driver.console import stop_requests
from rover_driver.control.kinematics import VehicleParams, within_limits
from rover_driver.errors import LinkError, UsageError
from rover_driver.links.base import Link
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.types import VehicleLimit

HELP = "connect to the configured vehicle, listen, and report poses, state and rejections"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser, required=False, help="TOML config file with a [link] section")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    parser.add_argument(
        "--duration", type=float, default=3.0, metavar="S", help="listen this long (default 3)"
    )
    parser.add_argument("--guided", action="store_true", help="MAVLink: switch to GUIDED")
    parser.add_argument("--arm", action="store_true", help="MAVLink: arm (after --guided)")


def limit_lines(vehicle: VehicleParams, limits: tuple[VehicleLimit, ...]) -> list[str]:
    """The vehicle's own bounds beside the config's: what a run will plan with."""
    if not limits:
        return []
    _, tightened = within_limits(vehicle, limits)
    lines = [
        "vehicle limits: " + "; ".join(f"{x.source} → {x.key} ≤ {x.value:.3g}" for x in limits)
    ]
    lines += [f"a run plans with: {line}" for line in tightened] or [
        "a run plans with the config's [vehicle] limits: all within the vehicle's"
    ]
    return lines


def _wait_for_a_first_pose(link: Link, timeout_s: float, stopped: threading.Event) -> None:
    """Wait up to ``timeout_s`` (``[service] pose_wait_timeout_s``) for a first pose, as a
    run does, saying what the vehicle waits for meanwhile (a cold SITL has no position
    estimate for ~42 s); a stop request ends the wait. Then the listening starts."""
    deadline = time.monotonic() + timeout_s
    said = ""
    while link.latest_pose() is None and time.monotonic() < deadline and not stopped.is_set():
        reason = link.readiness() or "the vehicle's first pose"
        if reason != said:
            print(f"waiting (up to {timeout_s:g} s) for {reason}", file=sys.stderr)
            said = reason
        stopped.wait(0.1)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.duration) and 0.0 < args.duration <= 3600.0):
        raise UsageError(f"--duration must be within 0..3600 s, got {args.duration}")
    # the vehicle's mode and arming are the flags' alone, whatever the config says for a run
    # (issue 28: the shipped config's set_guided/arm = true armed a HOLD vehicle and left it)
    overrides = list(args.set)
    overrides += [f"link.mavlink.set_guided={str(args.guided).lower()}"]
    overrides += [f"link.mavlink.arm={str(args.arm).lower()}"]
    labels = {"link.mavlink.set_guided=true": "--guided", "link.mavlink.arm=true": "--arm"}
    config = load_config(config_path(args), overrides, labels, config_layers(args))
    if (args.guided or args.arm) and config.link.kind != "mavlink":
        raise UsageError("--guided and --arm need [link] kind = 'mavlink'")
    check_link(config)
    problem = vehicle_problem(config)
    if problem:
        raise LinkError(problem)
    link = configured_link(config, link_setup(config))
    print(f"link {link.kind}: {link.describe()}")
    with link:
        try:
            if args.guided or args.arm:  # the vehicle may still be booting: wait as run does
                link.wait_until_ready(config.service.ready_timeout_s)
            for line in link.report():
                print(line)
            for line in limit_lines(config.vehicle, link.vehicle_limits()):
                print(line)
            stopped = threading.Event()
            with stop_requests(stopped.set):  # Ctrl-C: report what came so far
                _wait_for_a_first_pose(link, config.service.pose_wait_timeout_s, stopped)
                start = time.monotonic()
                poses_before = link.health().poses_received
                stopped.wait(args.duration)
            health = link.health()
            elapsed = time.monotonic() - start
            sample = link.latest_pose()
        finally:
            if args.guided or args.arm:  # what it changed, undone as a run's end would
                link.finish()
                params = config.link.params
                assert isinstance(params, MavlinkLinkParams)  # checked above
                print(f"vehicle left as on_finish = {params.on_finish} says")
    print(f"vehicle state: {health.vehicle_state}")
    print(f"frames/messages received: {health.frames_received}, sent: {health.frames_sent}")
    print(f"rejected: {dict(health.rejected) or 'none'}")
    poses = health.poses_received - poses_before
    print(f"poses: {poses} in {elapsed:.1f} s ({poses / elapsed:.1f} Hz)")
    if sample is None:
        raise LinkError(f"no pose arrived in {elapsed:.1f} s")
    pose = sample.pose
    print(
        f"last pose: t = {pose.t:.3f} s, x = {pose.x:.3f} m, y = {pose.y:.3f} m, "
        f"θ = {pose.theta:.4f} rad"
    )
    return 0
