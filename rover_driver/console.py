"""What every command line of the project shares (``rover-driver`` and ``sim-bridge``):
``--debug`` / ``--log-level`` / ``--log-file``, logging set-up, running a command so that
an error prints one ``error: ...`` line and exits with its documented code, and the one
signal path of the commands that drive a vehicle or a simulator (:func:`stop_requests`).

The signal path (``run``, ``demo``, ``link-check``, every ``sim-bridge`` simulator):
SIGINT, SIGTERM and SIGHUP become a stop request that the loop takes at its next period —
the rover brakes and gets zero setpoints, the log is closed, the summary printed — never a
KeyboardInterrupt raised wherever the main thread happens to be. (One that lands inside
``queue.Queue`` between taking its lock and entering its ``with`` leaves the lock held;
the emergency stop's next record then waits on it for ever: ``demo`` hung that way once in
18 Ctrl-Cs.) SIGHUP (the SSH session that started the command dropped) is a stop request
like the others. A second signal repeats the request; the handlers are the previous ones
again once the command's context ends. Commands that drive nothing (``simulate``, the log
tools) keep Python's Ctrl-C: ``interrupted``, exit 130."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType

from rover_driver.errors import RoverError


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with each real default once: argparse's formatter appends
    ``(default: …)`` to every option, so an option whose help already says its default got
    it twice (``(default: logs) (default: logs)``) and one without a default got
    ``(default: None)``. This one appends it only where there is a default to tell (not
    None, not a flag's False, not an empty list) and the help does not mention one."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if "default" in text.lower() or default in (None, False, argparse.SUPPRESS, []):
            return text
        return super()._get_help_string(action)


LOG_LEVELS = ("debug", "info", "warning", "error")
#: the exit code of a command Ctrl-C interrupted outside a run (128 + SIGINT, as shells say)
INTERRUPTED_EXIT = 130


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
    parser.add_argument(
        "--log-file", type=Path, default=default, metavar="PATH", help="also log to this file"
    )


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
        return INTERRUPTED_EXIT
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


#: the signals that stop a run cleanly (brake, zero setpoints, the summary, its exit code)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def stop_requests(request_stop: Callable[[], None]) -> Iterator[None]:
    """While the context lasts, each of ``STOP_SIGNALS`` calls ``request_stop`` (which must
    only set a flag) and says so on stderr."""

    def stop(signum: int, frame: FrameType | None) -> None:
        del frame
        request_stop()
        # stderr may be a closed pipe (a dropped terminal): saying so must not raise
        with contextlib.suppress(OSError, ValueError):
            print(f"{signal.Signals(signum).name}: stopping", file=sys.stderr, flush=True)

    previous = {s: signal.signal(s, stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
