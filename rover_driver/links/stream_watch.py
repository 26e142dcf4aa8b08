"""Streams that stay: each stream the vehicle granted, watched against its measured rate.

A ground station on the same vehicle sets stream rates too: MAVProxy re-requests every
stream at 4 Hz every 15 s (REQUEST_DATA_STREAM), QGroundControl and Mission Planner set
their own. On real ArduPilot that overrides the interval the link asked for: measured, the
40 Hz pose stream fell to 4 Hz, 17 stale-pose failsafes followed and the trajectory never
started, while the link still said 40 Hz granted. :class:`StreamWatch` is the policy the
link asks every ``CHECK_S`` (pure: times come in):

* a stream whose rate over the last ``window_s`` fell below ``low_ratio`` of what was
  granted, or that has been silent for ``gap_periods`` of its granted periods, is asked for
  again (the caller sends SET_MESSAGE_INTERVAL), at once the first time, then after 1, 2,
  4, 8 s (the backoff: a GCS that keeps re-requesting is not fought every second). The
  silence catches a GCS's re-request within a few periods: at 4 Hz the next pose comes
  250 ms later, past the service's 0.2 s pose timeout, so waiting for the rate over a
  whole window cost a stale-pose failsafe at every MAVProxy re-request (measured: 3 in a
  35 s run, each resumed);
* after ``max_asks`` asks that did not hold, it gives up with the reason, which the link
  reports as its problem (the service's failsafe and reconnect take it from there);
* a stream back at its rate starts afresh;
* a stream is judged only once it has flowed at its rate: a booting ArduPilot grants the
  position stream and sends nothing until its EKF has an origin (~20 s).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

#: the waits between the asks for one stream (s); the last repeats
BACKOFF_S = (0.0, 1.0, 2.0, 4.0, 8.0)
#: how often the link asks the watch (s)
CHECK_S = 0.025


@dataclass(frozen=True)
class StreamVerdict:
    name: str
    measured_hz: float
    granted_hz: float
    give_up: bool  # False: ask again now; True: the asks did not hold
    silent_s: float = 0.0  # > 0: asked for its silence (the rate over the window may be fine)

    def text(self) -> str:
        """What the link says as it asks again."""
        how = (
            f"silent {self.silent_s * 1000:.0f} ms"
            if self.silent_s > 0.0
            else f"at {self.measured_hz:.1f} Hz"
        )
        return (
            f"{self.name} stream {how}, granted {self.granted_hz:g} Hz: asking again (another "
            "ground station setting stream rates?)"
        )


class _Stream:
    def __init__(self, granted_hz: float, since_s: float) -> None:
        self.granted_hz = granted_hz
        self.since_s = since_s  # when it was granted: no verdict before a whole window
        self.arrivals: deque[float] = deque()
        self.asks = 0
        self.next_ask_s = since_s
        self.given_up = False
        self.flowed = False  # it came at its rate once: from then on it is watched


class StreamWatch:
    def __init__(
        self,
        window_s: float = 1.0,
        low_ratio: float = 0.5,
        max_asks: int = 5,
        gap_periods: float = 3.0,
    ) -> None:
        self.window_s = window_s
        self.low_ratio = low_ratio
        self.max_asks = max_asks
        self.gap_periods = gap_periods
        self._streams: dict[str, _Stream] = {}

    def granted(self, name: str, rate_hz: float, now_s: float) -> None:
        """The vehicle accepted ``name`` at ``rate_hz`` (at start-up, or asked again)."""
        stream = self._streams.get(name)
        if stream is None or stream.granted_hz != rate_hz:
            self._streams[name] = _Stream(rate_hz, now_s)

    def arrived(self, name: str, now_s: float) -> None:
        stream = self._streams.get(name)
        if stream is not None:
            stream.arrivals.append(now_s)

    def rate_hz(self, name: str, now_s: float) -> float:
        """``name``'s rate over the last window."""
        stream = self._streams[name]
        while stream.arrivals and stream.arrivals[0] <= now_s - self.window_s:
            stream.arrivals.popleft()
        return len(stream.arrivals) / self.window_s

    def check(self, now_s: float) -> list[StreamVerdict]:
        """The streams to ask for again now, and those given up on (each said once)."""
        verdicts: list[StreamVerdict] = []
        for name, stream in self._streams.items():
            measured_hz = self.rate_hz(name, now_s)
            if now_s - stream.since_s < self.window_s:
                continue
            silent_s = now_s - stream.arrivals[-1] if stream.arrivals else self.window_s
            gap = stream.flowed and silent_s > self.gap_periods / stream.granted_hz
            if measured_hz >= self.low_ratio * stream.granted_hz and not gap:
                stream.asks, stream.next_ask_s, stream.given_up = 0, now_s, False
                stream.flowed = True
                continue
            if not stream.flowed or stream.given_up or now_s < stream.next_ask_s:
                continue
            if stream.asks >= self.max_asks:
                stream.given_up = True
                verdicts.append(StreamVerdict(name, measured_hz, stream.granted_hz, True))
                continue
            stream.asks += 1
            stream.next_ask_s = now_s + BACKOFF_S[min(stream.asks, len(BACKOFF_S) - 1)]
            silent = silent_s if gap else 0.0
            verdicts.append(StreamVerdict(name, measured_hz, stream.granted_hz, False, silent))
        return verdicts

    def problem(self) -> str:
        """Why a stream cannot be held, or ""."""
        for name, stream in self._streams.items():
            if stream.given_up:
                return (
                    f"{name} stream below half of the {stream.granted_hz:g} Hz granted after "
                    f"{stream.asks} asks: another ground station is setting stream rates (in "
                    "MAVProxy start it with --streamrate=-1; in QGroundControl or Mission "
                    "Planner turn their telemetry rates off for this vehicle)"
                )
        return ""
