"""One signal path for the commands that drive a vehicle or a simulator (``run``,
``demo``, ``link-check``): SIGINT, SIGTERM and SIGHUP become a stop request that the loop
takes at its next period — the rover brakes and gets zero setpoints, the log is closed,
the summary printed — never a KeyboardInterrupt raised wherever the main thread happens to
be. (One that lands inside ``queue.Queue`` between taking its lock and entering its
``with`` leaves the lock held; the emergency stop's next record then waits on it for
ever: ``demo`` hung that way once in 18 Ctrl-Cs.)

SIGHUP (the SSH session that started the command dropped) is a stop request like the
others. A second signal repeats the request; the handlers are the previous ones again once
the command's context ends.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Callable, Iterator
from types import FrameType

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
