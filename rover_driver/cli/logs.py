"""Log tools: ``rover-driver info LOG``, ``plot LOG -o FILE.png`` and ``replay LOG``."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rover_driver.app.config import load_config
from rover_driver.app.log_report import outcome
from rover_driver.app.plotting import plot_tracking
from rover_driver.app.replay import replay_rows
from rover_driver.cli.output import (
    ProgressBar,
    add_live_arguments,
    live_view_from_args,
    print_summary,
)
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.errors import RecordingError, UsageError
from rover_driver.params import apply_overrides, parse_section
from rover_driver.recording import topics
from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES
from rover_driver.tracking import format_summary, summarize

if TYPE_CHECKING:
    from rover_driver.recording.reader import LogContents


def add_log_arguments(parser: argparse.ArgumentParser, many: bool = False) -> None:
    """The log (or, ``many``, the logs) a tool reads, and the reader's bound on a record."""
    if many:
        parser.add_argument("logs", nargs="+", help="directories (searched for *.mcap) or globs")
    else:
        parser.add_argument("log", type=Path, help="an MCAP log of a run")
    parser.add_argument(
        "--max-record-mib",
        type=float,
        default=DEFAULT_MAX_RECORD_BYTES / 2**20,
        metavar="MIB",
        help="refuse a log with a record or (inflated) chunk larger than this",
    )


def max_record_bytes(args: argparse.Namespace) -> int:
    """``--max-record-mib`` in bytes (a usage error unless a positive number)."""
    mib = args.max_record_mib
    if not (math.isfinite(mib) and 0.0 < mib <= 1024.0 * 1024.0):
        raise UsageError(f"--max-record-mib {mib:g}: must be > 0 (MiB)")
    return int(mib * 2**20)


def read_with_progress(args: argparse.Namespace, *, wire: bool = False) -> LogContents:
    """Read ``args.log`` with a progress bar on a terminal (long logs take seconds), within
    ``--max-record-mib``."""
    from rover_driver.recording.reader import read_log  # noqa: PLC0415 - loads mcap

    path: Path = args.log
    bound = max_record_bytes(args)
    bar = ProgressBar()
    contents = read_log(
        path,
        wire=wire,
        progress=lambda f: bar.fraction(f, f"reading {path.name}"),
        max_record_bytes=bound,
    )
    bar.finish()
    return contents


def _not_clean(contents: LogContents) -> str:
    if contents.closed_cleanly:
        return "file closed cleanly"
    why = f": {contents.problem}" if contents.problem else ""
    return f"NOT closed cleanly (the recorder was killed?){why}; read up to the last chunk"


# --- info -------------------------------------------------------------------------------

INFO_HELP = "what a log holds: duration, topics and counts, tracking summary, failsafes"


def add_info_arguments(parser: argparse.ArgumentParser) -> None:
    add_log_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print it as one JSON object")


def run_info(args: argparse.Namespace) -> int:
    contents = read_with_progress(args)
    failsafes, ended = outcome(contents)
    try:
        summary = summarize(contents.tracking_trace())
    except RecordingError:
        summary = None
    meta = contents.metadata.get(topics.METADATA_RUN, {})
    if args.json:
        payload: dict[str, Any] = {
            "closed_cleanly": contents.closed_cleanly,
            "duration_s": contents.duration_s,
            "topics": dict(contents.counts),
            "schemas": contents.schemas,
            "failsafes": failsafes,
            "ended": ended,
            "version": meta.get("version"),
            "tracking": None if summary is None else summary.as_dict(),
            "rejected": contents.last_health.get("rejected", {}),
        }
        print(json.dumps(payload, sort_keys=True))
        return 0
    print(f"{args.log}: {_not_clean(contents)}")
    print(f"recorded by rover-driver {meta.get('version', '?')} from {meta.get('source', '?')}")
    print(f"duration {contents.duration_s:.3f} s")
    width = max((len(t) for t in contents.counts), default=0)
    for topic in sorted(contents.counts):
        print(f"  {topic:<{width}}  {contents.counts[topic]:>8}  {contents.schemas.get(topic, '')}")
    if summary is not None:
        print("tracking:")
        print(format_summary(summary))
    print(f"failsafes: {len(failsafes)}" + "".join(f"\n  {text}" for text in failsafes))
    print(f"ended: {ended}")
    rejected = contents.last_health.get("rejected", {})
    print(
        "rejected by the link: "
        + (", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) if rejected else "none")
    )
    return 0


# --- plot -------------------------------------------------------------------------------

PLOT_HELP = "the paper's four panels (path, heading, errors, v and ω) from a log"


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    add_log_arguments(parser)
    parser.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")


def run_title(contents: LogContents) -> str:
    """What a run was: its trajectory, link and start date (from the log's metadata)."""
    config = contents.config()
    trajectory = config.get("trajectory", {}).get("name", "?")
    link = config.get("link", {}).get("kind", "?")
    started = contents.metadata.get(topics.METADATA_RUN, {}).get("started_utc", "")
    date = started[:19].replace("T", " ") + " UTC" if started else "unknown date"
    mode = config.get("controller", {}).get("mode", "?")
    return f"trajectory {trajectory}, {mode} mode, link {link}, {date}"


def run_plot(args: argparse.Namespace) -> int:
    contents = read_with_progress(args)
    config = contents.config()
    north_east = config.get("link", {}).get("kind") == "mavlink"
    vehicle = config.get("vehicle", {})
    limits = None
    if "max_speed_mps" in vehicle and "max_yaw_rate_radps" in vehicle:
        limits = (float(vehicle["max_speed_mps"]), float(vehicle["max_yaw_rate_radps"]))
    plot_tracking(
        contents.tracking_trace(),
        args.output,
        title=run_title(contents),
        north_east=north_east,
        limits=limits,
    )
    print(f"plot written to {args.output}")
    return 0


# --- replay -----------------------------------------------------------------------------

REPLAY_HELP = "re-run the recorded poses through the controller and compare the commands"
#: the config keys a replay uses (it re-runs the controller and the limiter only)
REPLAY_SECTIONS = ("controller.", "vehicle.")


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    add_log_arguments(parser)
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="take [controller] and [vehicle] from this file instead",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a controller or vehicle key, e.g. --set controller.k3=5",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--to-bus",
        action="store_true",
        help="instead: play the received CAN frames / MAVLink messages with their timing",
    )
    parser.add_argument("--interface", metavar="NAME", help="--to-bus on CAN: python-can interface")
    parser.add_argument(
        "--channel", metavar="NAME", help="--to-bus on CAN: channel (default: the recorded one)"
    )
    parser.add_argument(
        "--connect", metavar="STRING", help="--to-bus on MAVLink: where to send, e.g. udpout:..."
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="--to-bus / --live: time factor (2: twice as fast)",
    )
    add_live_arguments(parser)  # instead: play the whole log into the live view


def run_to_bus(args: argparse.Namespace, contents: LogContents) -> int:
    from rover_driver.app.player import play_can, play_mavlink  # noqa: PLC0415 - bus libraries

    recorded = contents.config().get("link", {})
    bar = ProgressBar()
    progress = None if not bar.enabled else (lambda f: bar.fraction(f, "playing"))
    if recorded.get("kind", "can") == "mavlink" or args.connect:
        connect = args.connect or recorded.get("params", {}).get("connect", "")
        if not connect:
            raise RecordingError("--to-bus on MAVLink needs --connect")
        sent = play_mavlink(contents, connect, speed=args.speed, progress=progress)
        target = connect
    else:
        sent, buses = play_can(
            contents,
            interface=args.interface,
            channel=args.channel,
            speed=args.speed,
            progress=progress,
        )
        target = " and ".join(buses)
    bar.finish()
    print(f"played {sent} messages from {args.log} to {target} at {args.speed:g}×")
    return 0


def run_live(args: argparse.Namespace) -> int:
    from rover_driver.app.live_replay import (  # noqa: PLC0415
        load_messages,
        log_channels,
        play_live,
    )

    if not (math.isfinite(args.speed) and args.speed > 0.0):
        raise UsageError(f"--speed must be > 0, got {args.speed}")
    items = load_messages(args.log, max_record_bytes(args))  # a bad log: refused before serving
    live = live_view_from_args(args, log_channels(items))  # every channel before it serves
    try:
        bar = ProgressBar()
        progress = None if not bar.enabled else (lambda f: bar.fraction(f, "playing"))
        sent = play_live(items, live, speed=args.speed, progress=progress)
        bar.finish()
    finally:
        live.close()
    print(f"played {sent} messages from {args.log} into the live view at {args.speed:g}×")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    if args.live is not None:
        if args.to_bus:
            raise UsageError("--live and --to-bus: one at a time")
        return run_live(args)
    contents = read_with_progress(args, wire=args.to_bus)
    if args.to_bus:
        return run_to_bus(args, contents)
    if not contents.control:
        raise RecordingError(f"{args.log}: the log has no {topics.CONTROL} messages")
    for item in args.set:
        if not item.strip().startswith(REPLAY_SECTIONS):
            raise UsageError(
                f"--set {item}: replay re-runs the controller and the limits only; it takes "
                "controller.* and vehicle.* keys"
            )
    if args.config is not None:
        config = load_config(args.config, args.set)
        controller, vehicle, rate_hz = config.controller, config.vehicle, config.service.rate_hz
    else:
        recorded = contents.config()
        table = apply_overrides(
            {"controller": recorded.get("controller", {}), "vehicle": recorded.get("vehicle", {})},
            args.set,
            str(args.log),
        )
        controller = parse_section(
            ControllerParams, table["controller"], str(args.log), "controller"
        )
        vehicle = parse_section(VehicleParams, table["vehicle"], str(args.log), "vehicle")
        rate_hz = float(recorded.get("service", {}).get("rate_hz", 100.0))
    result = replay_rows(contents.control, controller, vehicle, rate_hz)
    if args.json:
        payload = {
            "identical": result.identical,
            "periods": result.periods,
            "tracked": result.tracked,
            "differing_periods": result.differing_periods,
            "max_abs_dv_mps": result.max_abs_dv_mps,
            "max_abs_domega_radps": result.max_abs_domega_radps,
            "tracking": None if result.summary is None else result.summary.as_dict(),
        }
        print(json.dumps(payload, sort_keys=True))
        return 0
    print(f"{args.log}: {_not_clean(contents)}; {result.periods} periods, {result.tracked} tracked")
    if result.identical:
        print("commands: identical to the recorded ones, bit for bit")
    else:
        dv, domega = result.max_abs_dv_mps, result.max_abs_domega_radps
        print(
            f"commands: {result.differing_periods} of {result.periods} periods differ; "
            f"max |Δv| {dv:.6g} m/s, max |Δω| {domega:.6g} rad/s"
        )
    if result.summary is not None:
        print_summary(
            result.summary,
            as_json=False,
            heading=(
                "tracking summary of the recorded poses (a replay does not move the rover: the"
                " errors are the recorded run's; max |v| and max |ω| are the recomputed"
                " commands'):"
            ),
        )
    return 0
