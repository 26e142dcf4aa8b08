"""What every command line of the project shares (``rover-driver`` and ``sim-bridge``):
``--debug`` / ``--log-level`` / ``--log-file``, logging set-up, and running a command so
that an error prints one ``error: ...`` line and exits with its documented code."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from rover_driver.errors import RoverError

LOG_LEVELS = ("debug", "info", "warning", "error")


def add_logging_arguments(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """``--debug``, ``--log-level``, ``--log-file``; on the subcommands too, so they work
    before or after it (the subcommand's value wins; SUPPRESS keeps the top one otherwise)."""
    default = None if top else argparse.SUPPRESS
    parser.add_argument(
        "--debug", action="store_true", default=default, help="show tracebacks and debug logs"
    )
    parser.add_argument(
        "--log-level", choices=LOG_LEVELS, default=default, help="log level (default: info)"
    )
    parser.add_argument("--log-file", type=Path, default=default, help="also log to this file")


def setup_logging(args: argparse.Namespace, ours: Sequence[str]) -> None:
    """Our loggers at the chosen level (INFO by default, DEBUG with --debug), libraries at
    WARNING; on stderr, and in ``--log-file`` too when given."""
    level = logging.DEBUG if args.debug else getattr(logging, (args.log_level or "info").upper())
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if args.log_file is not None:
        try:
            handlers.append(logging.FileHandler(args.log_file, encoding="utf-8"))
        except OSError as exc:
            raise RoverError(f"{args.log_file}: cannot open the log file: {exc}") from exc
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        handlers=handlers,
        force=True,
    )
    for name in ours:  # our INFO, not every library's
        logging.getLogger(name).setLevel(level)


def run_command(
    run: Callable[[], int], args: argparse.Namespace, ours: Sequence[str] = ("rover_driver",)
) -> int:
    """Run a command the way every entry point does: logging set up, errors as one
    ``error:`` line with their exit code, a closed stdout (``| head``) not an error."""
    try:
        setup_logging(args, ours)
        code = run()
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at exit
        return code
    except RoverError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``--json | head``): quietly, as other CLI tools do; point
        # stdout at devnull so the interpreter's final flush does not fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"error: internal error: {type(exc).__name__}: {exc} (--debug shows where)",
            file=sys.stderr,
        )
        return 1
