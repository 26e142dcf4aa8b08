"""Repeated identical log messages, throttled with a count.

A link that is gone fails the same way every control period; logging each one floods the
terminal and the log (measured against ArduPilot SITL: 1,845 identical lines in 40 s).
:class:`ThrottledLog` logs the first occurrence of a message at once, then at most one
every ``interval_s`` with how many identical ones were held back since
("... (12 more like this in 5.0 s)").
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

__all__ = ["ThrottledLog"]


class ThrottledLog:
    def __init__(
        self,
        logger: logging.Logger,
        interval_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._interval_s = interval_s
        self._clock = clock
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, int]] = {}  # message → (logged at, held back)

    def log(self, level: int, message: str) -> bool:
        """Log ``message`` unless an identical one was logged within ``interval_s``;
        True when it was logged."""
        now = self._clock()
        with self._lock:
            logged_at, held = self._last.get(message, (-float("inf"), 0))
            if now - logged_at < self._interval_s:
                self._last[message] = (logged_at, held + 1)
                return False
            self._last[message] = (now, 0)
            if len(self._last) > 1000:  # many different messages: keep the memory bounded
                self._last = {message: (now, 0)}
        if held:
            message = f"{message} ({held} more like this in {now - logged_at:.1f} s)"
        self._logger.log(level, "%s", message)
        return True

    def warning(self, message: str) -> bool:
        return self.log(logging.WARNING, message)
