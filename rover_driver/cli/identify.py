"""``rover-driver identify``: measure the rover's actuator response and write the config
fragment that tells the driver about it.

``identify CONFIG`` drives the vehicle through the configured link with the excitation of
:mod:`rover_driver.control.excitation` (steps and chirps within the ``[vehicle]`` limits
and the ``[identify]`` area), under every rule of ``run`` (obedience, pose watchdog,
failsafe, the vehicle stopped and left as ``on_finish`` says on every exit, Ctrl-C), records
its MCAP log, then fits it. ``--from-csv DIR`` fits a folder of recorded sequences (the
layout of ``../shared/data/ardupilot-rover-skid/``), ``--from-log LOG`` a log of ``run`` or
``identify``. ``-o FILE`` writes the TOML fragment that ``run --config base.toml --config
FILE`` layers on the base config; ``--plot PNG`` draws measured against model.

Exit codes as ``run``'s: 0 fitted; 1 a bad config or nothing to fit; 2 usage; 3 the link;
4 the excitation stopped in failsafe (nothing is fitted then).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from rover_driver.cli.output import add_config_argument
from rover_driver.errors import UsageError

if TYPE_CHECKING:
    from rover_driver.app.config import Config
    from rover_driver.app.identify import Dataset

HELP = "measure the rover's speed and turn response (dead time, limits, lag); write the config"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES  # noqa: PLC0415

    add_config_argument(parser, required=False, help="TOML config of the vehicle to identify")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--from-csv",
        type=Path,
        metavar="DIR",
        help="fit a folder of recorded sequences (sequences.csv + seq_*.csv) instead",
    )
    source.add_argument(
        "--from-log", type=Path, metavar="LOG", help="fit an MCAP log of a run instead"
    )
    parser.add_argument(
        "--source",
        choices=("estimate", "truth"),
        default="estimate",
        help="--from-csv: fit what the autopilot reports, or the simulator's truth",
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    parser.add_argument(
        "-o", "--output", type=Path, metavar="FRAGMENT.toml", help="write the config fragment"
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw measured against model")
    parser.add_argument("--quiet", action="store_true", help="no status line on stderr")
    parser.add_argument("--json", action="store_true", help="print the fit as JSON (last line)")
    parser.add_argument(
        "--max-record-mib",
        type=float,
        default=DEFAULT_MAX_RECORD_BYTES / 2**20,
        metavar="MIB",
        help="--from-log: refuse a log with a record or (inflated) chunk larger than this",
    )


def run(args: argparse.Namespace) -> int:
    from rover_driver.app import identify  # noqa: PLC0415 - loads numpy and the fit
    from rover_driver.extras import need  # noqa: PLC0415

    need("scipy", "identify", "identify")  # said before the vehicle moves, not after
    if args.plot is not None:
        need("matplotlib", "plot", "identify --plot")
    config = None
    offline = args.from_csv is not None or args.from_log is not None
    if offline and (args.file is not None or args.config_option or args.set):
        raise UsageError("--from-csv and --from-log fit recorded data: no config, no --set")
    if args.source != "estimate" and args.from_csv is None:
        raise UsageError("--source is for --from-csv (a log has what the driver saw)")
    if args.from_csv is not None:
        data = identify.from_csv_dir(args.from_csv, args.source)
    elif args.from_log is not None:
        from rover_driver.cli.logs import read_with_progress  # noqa: PLC0415

        args.log = args.from_log
        data = identify.from_log(read_with_progress(args, wire=True))
    else:
        code, excited, config = _excite(args)
        if excited is None:
            return code
        data = excited
    result = identify.identify(data)
    values = identify.config_fragment(result, config)
    if not args.json:
        print(identify.format_identified(result))
    if args.output is not None:
        args.output.write_text(identify.fragment_toml(result, values=values))
        print(f"config fragment written to {args.output}")
    if args.plot is not None:
        figure = identify.identify_figure(data, result)
        figure.savefig(args.plot, dpi=110)
        print(f"figure written to {args.plot}")
    if args.json:  # last: a script reads the last line
        print(json.dumps(identify.identified_as_dict(result, values), sort_keys=True))
    return 0


def _excite(args: argparse.Namespace) -> tuple[int, Dataset | None, Config]:
    """Drive the excitation on the configured vehicle; (exit code, its data or None)."""
    from rover_driver.app.config import vehicle_problem  # noqa: PLC0415
    from rover_driver.app.identify import excitation_for, from_log, plan_event  # noqa: PLC0415
    from rover_driver.app.stack import build_stack  # noqa: PLC0415
    from rover_driver.cli.output import (  # noqa: PLC0415
        StatusPrinter,
        config_from_args,
        print_run_result,
    )
    from rover_driver.console import stop_requests  # noqa: PLC0415
    from rover_driver.errors import ConfigError, LinkError  # noqa: PLC0415
    from rover_driver.recording.reader import read_log  # noqa: PLC0415
    from rover_driver.service import ExitReason  # noqa: PLC0415

    if args.file is None and not args.config_option:
        raise UsageError("a config file is needed (or --from-csv DIR / --from-log LOG)")
    config = config_from_args(args)
    if not config.recording.enabled:
        raise ConfigError(f"{config.source}: identify fits its own log: [recording] enabled")
    problem = vehicle_problem(config)
    if problem:
        raise LinkError(problem)
    plan = excitation_for(config)
    print(
        f"rover-driver identify: {config.source}, link {config.link.name}: "
        f"{len(plan.segments)} segments, {plan.duration_s:g} s, within "
        f"{config.identify.area_m:g} m of the start"
    )
    on_status = None if args.quiet else StatusPrinter()
    with (
        build_stack(config, on_status=on_status, excitation=plan) as stack,
        stop_requests(stack.service.request_stop),
    ):
        stack.service.recorder.event(0.0, plan_event(plan))
        result = stack.service.run()
    print_run_result(result, as_json=False, heading="excitation", log_path=stack.log_path)
    if result.reason is not ExitReason.FINISHED or stack.log_path is None:
        print("identify: the excitation did not finish: nothing fitted")
        return int(result.reason) or 1, None, config
    return 0, from_log(read_log(stack.log_path, wire=True)), config
