"""What the subcommands share: flag overrides, summaries, status lines, a progress bar
(tqdm)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from rover_driver.app.config import Config, load_config
from rover_driver.errors import UsageError
from rover_driver.extras import need
from rover_driver.service import RunResult, Status
from rover_driver.tracking import TrackingSummary, format_summary

#: common flags → the config keys they override (flags win over --set)
FLAG_KEYS = {
    "trajectory": "trajectory.name",
    "mode": "controller.mode",
    "duration": "trajectory.duration_s",
    "rate": "service.rate_hz",
}


def add_config_argument(parser: argparse.ArgumentParser, *, required: bool, help: str) -> None:
    """The config file, as ``FILE`` or ``--config FILE`` (both spellings on every command);
    ``--config`` again layers more files on top (``--config base.toml --config
    FRAGMENT.toml``: the fragment's keys win)."""
    parser.add_argument("file", type=Path, nargs="?", metavar="FILE", help=help)
    parser.add_argument(
        "--config",
        type=Path,
        action="append",
        default=[],
        dest="config_option",
        metavar="FILE",
        help=f"{help}; again: layered on top, in order",
    )
    parser.set_defaults(config_required=required)


def config_path(args: argparse.Namespace) -> Path | None:
    """The config file given as FILE or the first --config FILE (None: the built-in
    defaults)."""
    positional, options = args.file, list(args.config_option)
    if positional is not None and options and [positional] != options:
        raise UsageError(f"two config files given: {positional} and --config {options[0]}")
    path: Path | None = positional if positional is not None else (options or [None])[0]
    if path is None and args.config_required:
        raise UsageError("a config file is needed: give FILE or --config FILE")
    return path


def config_layers(args: argparse.Namespace) -> list[Path]:
    """The files of the second and later ``--config`` flags, layered on the first."""
    return list(args.config_option)[1:]


def override_labels(args: argparse.Namespace) -> dict[str, str]:
    """Each override of :func:`flag_overrides` → the flag the user typed, for errors."""
    labels = {item: f"--set {item}" for item in getattr(args, "set", [])}
    for flag, key in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is not None:
            labels[_override(key, value)] = f"--{flag} {value}"
    return labels


def _override(key: str, value: object) -> str:
    return f"{key}={value!r}" if isinstance(value, float) else f"{key}={value}"


def flag_overrides(args: argparse.Namespace) -> list[str]:
    """``--set`` items, then the common flags given (``--trajectory``, ``--mode``,
    ``--duration``, ``--rate``) as overrides of their config keys."""
    overrides = list(getattr(args, "set", []))
    for flag, key in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(_override(key, value))
    return overrides


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live [HOST:PORT]`` and ``--live-allow-remote`` (run, demo)."""
    parser.add_argument(
        "--live",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="HOST:PORT",
        help="serve the run live over the Foxglove WebSocket protocol (default 127.0.0.1:8765)",
    )
    parser.add_argument(
        "--live-allow-remote",
        action="store_true",
        help="let --live bind an address that is not loopback (it exposes the vehicle's data)",
    )


def live_view_from_args(
    args: argparse.Namespace,
    channels: Mapping[str, tuple[tuple[str, str, bytes], str]] | None = None,
) -> Any:
    """The LiveView ``--live`` asks for, or None (loads foxglove-sdk only then). It declares
    ``channels`` (topic → (schema, encoding)) before it serves; by default every topic a
    run records (``recording.recorder.run_topic_schemas``)."""
    if args.live is None:
        return None
    need("foxglove", "live", "--live")
    from rover_driver.recording.live import LiveView, parse_address  # noqa: PLC0415
    from rover_driver.recording.recorder import run_topic_schemas  # noqa: PLC0415

    host, port = parse_address(args.live, allow_remote=args.live_allow_remote)
    view = LiveView(host, port, run_topic_schemas() if channels is None else channels)
    print(f"live view: ws://{host}:{view.port}", file=sys.stderr, flush=True)
    return view


def config_from_args(args: argparse.Namespace) -> Config:
    """The config file (FILE or --config) with the command line's overrides on top (flags
    win over --set); an error names the flag that caused it."""
    return load_config(
        config_path(args), flag_overrides(args), override_labels(args), config_layers(args)
    )


def print_summary(summary: TrackingSummary, *, as_json: bool, heading: str) -> None:
    if as_json:
        print(json.dumps(summary.as_dict(), sort_keys=True))
    else:
        print(heading)
        print(format_summary(summary))


def print_run_result(
    result: RunResult,
    *,
    as_json: bool,
    heading: str,
    log_path: Path | None = None,
    figure_path: Path | None = None,
) -> None:
    """The tracking summary of a service run (if it tracked), its loop figures, and where
    its MCAP log (and figure) went."""
    stats = result.stats
    loop = {
        "exit_reason": result.reason.name.lower(),
        "periods": stats.periods,
        "loop_rate_hz": stats.loop_rate_hz,
        "overruns": stats.overruns,
        "failsafes": stats.failsafes,
        "max_pose_age_s": stats.max_pose_age_s,
        "speed_vs_wall_clock": stats.speed_vs_wall_clock,
        "mismatch": result.mismatch,
    }
    tracked = result.tracking.samples > 0
    paths = {
        "log_path": None if log_path is None else str(log_path),
        "figure_path": None if figure_path is None else str(figure_path),
    }
    if as_json:
        payload = {**(result.tracking.summary().as_dict() if tracked else {}), **loop, **paths}
        print(json.dumps(payload, sort_keys=True))
        return
    print(heading)
    if tracked:
        print(format_summary(result.tracking.summary()))
    else:
        print("no tracking: the rover never reached the TRACKING state")
    speed = stats.speed_vs_wall_clock
    print(
        f"loop: {stats.periods} periods at {stats.loop_rate_hz:.1f} Hz, "
        f"{stats.overruns} overruns, {stats.failsafes} failsafes, "
        f"max pose age {stats.max_pose_age_s * 1000:.1f} ms, "
        f"{speed:.1f}× wall-clock speed; ended: {result.reason.name}"
    )
    if result.mismatch is not None:
        print(f"model mismatch: {result.mismatch}")
    if figure_path is not None:
        print(f"figure written to {figure_path}")
    if log_path is not None:
        print(f"MCAP log written to {log_path} (open it in Foxglove: see docs/logs.md)")


class StatusPrinter:
    """One status line per call on ``stream`` (the service calls at most once a second)."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream  # now's, not import time's

    def __call__(self, status: Status) -> None:
        print(status.line(), file=self.stream, flush=True)


class ProgressBar:
    """A tqdm progress bar on ``stream`` while work runs, only when it is a terminal (logs
    and pipes get the summary only); log lines printed meanwhile go above the bar
    (``tqdm.contrib.logging.logging_redirect_tqdm``). Call :meth:`finish` at the end."""

    def __init__(self, stream: TextIO | None = None) -> None:
        # sys.stderr as it is now (a default argument would keep the one of import time)
        self.stream = stream = sys.stderr if stream is None else stream
        self.enabled = stream.isatty()
        if not self.enabled:  # no bar at all
            return
        tqdm.monitor_interval = 0  # the work redraws the bar: no monitor thread
        self._bar = tqdm(
            total=1.0, file=stream, bar_format="{desc} |{bar}| {percentage:3.0f} %", leave=True
        )
        # the root logger's console handler (setup_logging's) writes through tqdm meanwhile
        self._redirect = logging_redirect_tqdm(tqdm_class=tqdm)
        self._redirect.__enter__()

    def __call__(self, status: Status) -> None:
        """A run's progress: trajectory time against its duration (the demo's status hook)."""
        if status.trajectory_t is None:
            return
        t = min(max(status.trajectory_t, 0.0), status.duration_s)
        self._show(t / status.duration_s, f"t {t:5.1f}/{status.duration_s:g} s")

    def fraction(self, fraction: float, label: str) -> None:
        """A plain fraction done (for work that is not a run)."""
        self._show(min(max(fraction, 0.0), 1.0), label)

    def _show(self, fraction: float, label: str) -> None:
        if not self.enabled:
            return
        self._bar.n = fraction
        self._bar.set_description_str(label, refresh=False)
        self._bar.refresh()

    def finish(self) -> None:
        if self.enabled:
            self._bar.close()
            self._redirect.__exit__(None, None, None)
            self.enabled = False
