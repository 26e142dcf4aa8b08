"""The service's clocks: wall-clock monotonic time, or simulated lock-step time.

The service owns time (docs/controller.md, "Frames and units"): it asks its clock for
``now()`` and sleeps with ``sleep_until(deadline)``. A lock-step clock jumps to the deadline
at once, so a run against an in-process simulator goes as fast as the CPU allows and is
deterministic.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, deadline_s: float) -> None: ...
    def interrupt(self) -> None: ...


class MonotonicClock:
    """``time.monotonic``; a sleep returns early when :meth:`interrupt` is called."""

    def __init__(self) -> None:
        self._wake = threading.Event()

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        remaining = deadline_s - time.monotonic()
        if remaining > 0.0:
            self._wake.wait(remaining)
            self._wake.clear()

    def interrupt(self) -> None:
        self._wake.set()


class LockStepClock:
    """Simulated time in seconds; ``sleep_until`` returns at once with the time moved on."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = start_s

    def now(self) -> float:
        return self._now_s

    def sleep_until(self, deadline_s: float) -> None:
        self._now_s = max(self._now_s, deadline_s)

    def interrupt(self) -> None:
        pass
