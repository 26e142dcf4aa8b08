"""The service's clocks: wall-clock monotonic time, or simulated lock-step time.

The service owns time (docs/controller.md, "Frames and units"): it asks its clock for
``now()`` and sleeps with ``sleep_until(deadline)``. A lock-step clock jumps to the deadline
at once, so a run against an in-process simulator goes as fast as the CPU allows and is
deterministic.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, deadline_s: float) -> None: ...
    def interrupt(self) -> None: ...


#: the longest a sleep goes without looking for an interrupt (s)
_WAKE_SLICE_S = 0.02


class MonotonicClock:
    """``time.monotonic``; a sleep returns early (within ``_WAKE_SLICE_S``) when
    :meth:`interrupt` is called.

    :meth:`interrupt` only sets a flag: it runs in a signal handler (a stop request), which
    Python runs on the main thread between any two bytecodes, so it must take no lock the
    main thread may hold. It used ``threading.Event.set``, whose lock the main thread holds
    inside ``Event.wait`` around its sleep: a SIGHUP that landed there left ``run`` blocked
    for ever, the vehicle without setpoints (seen once in CI; a signal every millisecond
    reproduces it at once). A sleep is ``time.sleep`` in slices that look at the flag."""

    def __init__(self) -> None:
        self._interrupted = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        while not self._interrupted:
            remaining = deadline_s - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(remaining, _WAKE_SLICE_S))
        self._interrupted = False  # one interrupt wakes one sleep

    def interrupt(self) -> None:
        self._interrupted = True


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
