"""A stream that somebody else also sends on: too many of one kind of rejection at once.

A pose stream from one vehicle is monotonic and its counters in sequence. A second sender
on the same ids — a forger, a second vehicle, a replay — shows as a rate of repeated or
stale CAN counters, or of MAVLink poses that go back in time (the genuine ones behind the
forger's stamps, or the forger's behind the genuine). One or two are a glitch (UDP can
reorder a datagram); ``limit`` within ``WINDOW_S`` is a contest, and the link calls itself
unhealthy for as long as it lasts, which is a failsafe. Pure: times come in.
"""

from __future__ import annotations

from collections import deque

#: the window over which the rejections are counted (s)
WINDOW_S = 1.0


class ContestWatch:
    """The last ``limit`` rejection times; contested while all of them lie within the
    window."""

    def __init__(self, limit: int) -> None:
        self._times: deque[float] = deque(maxlen=limit)

    @property
    def limit(self) -> int:
        return self._times.maxlen or 0

    def note(self, now_s: float) -> None:
        """One more rejection at local time ``now_s``."""
        self._times.append(now_s)

    def contested(self, now_s: float) -> bool:
        times = self._times
        return len(times) == times.maxlen and now_s - times[0] <= WINDOW_S

    def counted(self, what: str) -> str:
        """How a contest is said: "10 ``what`` in the last 1 s"."""
        return f"{self.limit} {what} in the last {WINDOW_S:g} s"
