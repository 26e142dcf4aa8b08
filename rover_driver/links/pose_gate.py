"""Plausibility checks on incoming poses, shared by every link (pure: times come in).

The sender's timestamp is never trusted on its own: it is anchored to the *local* receive
clock. The gate learns the offset ``local receive time − measurement time`` (the vehicle's
clock offset plus the link latency) as the smallest one among the poses it accepted over
the last ``OFFSET_WINDOW_S`` of local time (a windowed minimum: a lone early stamp holds
it for that long, not for minutes), but never below a *floor*: the learned offset less
``max_clock_skew_s``, which follows the learned offset up at once and comes down only at
``max_clock_drift`` seconds per second (the most two real clocks drift apart). Seen from
the last accepted pose, a pose is rejected (and counted by reason) when:

- ``non_finite``: a coordinate or its time is NaN or infinite;
- ``clock_skew``: its offset is more than ``max_clock_skew_s`` away from the learned one,
  or below the floor (a forged or jumped timestamp, or a pose that sat in a queue). A
  chain of poses each stamped a little under the bound ahead of the last cannot add up:
  timestamps move the driver's idea of time ahead of the local clock by at most
  ``max_clock_skew_s`` + ``max_clock_drift`` × the time since, in total;
- ``time_backwards``: measured before the last accepted pose;
- ``teleport``: it moved further than the vehicle could meanwhile (faster than
  ``max_speed_mps`` or turning faster than ``max_yaw_rate_radps``).

A real re-base (a reboot of the vehicle's clock, an EKF reset that moves the position)
makes every pose fail these checks. Rejected poses that are consistent with each other
(each plausible from the one before it, with one clock offset) form a *candidate track*;
once it holds ``rebase_poses`` poses spanning at least ``rebase_min_s`` of local time
while nothing was accepted, the gate follows it (``rebased``, counted too). An accepted
pose clears the track, so a forger interleaving with the genuine vehicle never builds one;
one or two forged poses can never re-base, and a genuine re-base costs ``rebase_min_s``.

The same offset maps an accepted pose's own timestamp to the local clock: it arrived
:attr:`PoseGate.delay_s` later than the fastest delivery of the window (a queue, a burst, a late
radio slot). That is the part of the pose's age the link's clocks reveal; the fastest
delivery's own latency is invisible to one-way timestamps (``[service] pose_latency_s``).
The delay is at most ``max_clock_skew_s`` (plus the drift allowance) by the ``clock_skew``
check, so a forged timestamp can age a pose by no more than that.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from rover_driver.control.angles import wrap_to_pi
from rover_driver.types import Pose2D

#: timestamp jitter allowed when checking how far a pose may have moved (s)
_JITTER_S = 0.05

#: the verdict on an accepted pose that re-based the gate (counted like a rejection)
REBASED = "rebased"

#: the learned clock offset is the smallest of the accepted poses over this much local
#: time (s): long enough to hold the fastest delivery of a 40 Hz stream, short enough that
#: one early stamp stops counting soon
OFFSET_WINDOW_S = 2.0


@dataclass(frozen=True, slots=True)
class PoseGateParams:
    """What the gate allows (the ``[link]`` section's pose keys)."""

    max_speed_mps: float = 20.0
    max_yaw_rate_radps: float = 30.0
    max_clock_skew_s: float = 0.25
    max_clock_drift: float = 1e-3  # s/s: 1000 ppm, ten times a poor crystal
    rebase_poses: int = 5
    rebase_min_s: float = 0.5


@dataclass(slots=True)
class _Anchor:
    pose: Pose2D
    local_s: float
    offset_s: float  # learned local − measurement time


class _WindowedMinimum:
    """The smallest offset observed over the last ``OFFSET_WINDOW_S`` (a monotonic deque:
    each value in and out once)."""

    def __init__(self) -> None:
        self._items: deque[tuple[float, float]] = deque()  # (local s, offset), rising

    def reset(self) -> None:
        self._items.clear()

    def add(self, local_s: float, offset_s: float) -> float:
        """Take the offset observed at ``local_s``; the window's smallest now."""
        items = self._items
        while items and items[-1][1] >= offset_s:
            items.pop()
        items.append((local_s, offset_s))
        while local_s - items[0][0] > OFFSET_WINDOW_S:
            items.popleft()
        return items[0][1]


class PoseGate:
    def __init__(self, params: PoseGateParams | None = None) -> None:
        self.params = params or PoseGateParams()
        self._last: _Anchor | None = None
        self._track: list[_Anchor] = []  # the candidate track, oldest first
        self._window = _WindowedMinimum()
        self._floor_s = -math.inf  # the lowest offset allowed at the last accepted pose

    @property
    def offset_s(self) -> float | None:
        """The learned offset, local receive time − measurement time (s); None before the
        first pose."""
        return None if self._last is None else self._last.offset_s

    @property
    def delay_s(self) -> float:
        """How much later than the fastest delivery the last accepted pose arrived (s, ≥ 0)."""
        last = self._last
        return 0.0 if last is None else max(last.local_s - last.pose.t - last.offset_s, 0.0)

    def check(self, pose: Pose2D, local_s: float) -> str | None:
        """None to accept ``pose`` received at local time ``local_s``; :data:`REBASED` to
        accept it as the start of a re-based stream; otherwise why it is rejected."""
        if not (pose.is_finite() and math.isfinite(local_s)):
            return "non_finite"
        observed = local_s - pose.t
        last = self._last
        if last is None:
            self._start(pose, local_s, observed)
            return None
        reason = self._implausible(last, pose, local_s, observed)
        floor = self._floor_at(last, local_s)
        if reason is None and observed < floor:
            reason = "clock_skew"  # it would pull the learned offset below its floor
        if reason is None:
            offset = max(self._window.add(local_s, observed), floor)
            self._last, self._track = _Anchor(pose, local_s, offset), []
            self._floor_s = max(floor, offset - self.params.max_clock_skew_s)
            return None
        if self._extend_track(pose, local_s, observed):
            newest = self._track[-1]
            self._start(newest.pose, newest.local_s, newest.offset_s)
            return REBASED
        return reason

    def _start(self, pose: Pose2D, local_s: float, offset_s: float) -> None:
        """The first pose, or the newest of a track re-based on: the offset starts again."""
        self._window.reset()
        self._window.add(local_s, offset_s)
        self._last, self._track = _Anchor(pose, local_s, offset_s), []
        self._floor_s = offset_s - self.params.max_clock_skew_s

    def _floor_at(self, last: _Anchor, local_s: float) -> float:
        """The floor at ``local_s``: as at the last accepted pose, less the drift since."""
        return self._floor_s - self.params.max_clock_drift * max(local_s - last.local_s, 0.0)

    def _follow(self, last: _Anchor, local_s: float, observed: float) -> float:
        """A candidate track's offset after one more of its poses: down to any smaller one
        at once (a faster delivery), up only at the drift rate."""
        creep = self.params.max_clock_drift * max(local_s - last.local_s, 0.0)
        return min(observed, last.offset_s + creep)

    def _implausible(
        self, reference: _Anchor, pose: Pose2D, local_s: float, observed: float
    ) -> str | None:
        p = self.params
        elapsed_s = max(local_s - reference.local_s, 0.0)
        allowed_s = p.max_clock_skew_s + p.max_clock_drift * elapsed_s
        if abs(observed - reference.offset_s) > allowed_s:
            return "clock_skew"
        last = reference.pose
        dt = pose.t - last.t
        if dt < 0.0:
            return "time_backwards"
        span = dt + _JITTER_S
        if math.hypot(pose.x - last.x, pose.y - last.y) > p.max_speed_mps * span:
            return "teleport"
        if abs(wrap_to_pi(pose.theta - last.theta)) > p.max_yaw_rate_radps * span:
            return "teleport"
        return None

    def _consistent(
        self, track: list[_Anchor], pose: Pose2D, local_s: float, observed: float
    ) -> bool:
        """The pose is plausible from the track's newest pose, and its clock offset within
        the bound of the track's first (one clock: a chain of stamps each a little further
        ahead is not a clock that re-based)."""
        if self._implausible(track[-1], pose, local_s, observed) is not None:
            return False
        first = track[0]
        p = self.params
        allowed_s = p.max_clock_skew_s + p.max_clock_drift * (local_s - first.local_s)
        return abs(observed - first.offset_s) <= allowed_s

    def _extend_track(self, pose: Pose2D, local_s: float, observed: float) -> bool:
        """Add a rejected pose to the candidate track (or start a new one with it); True
        when the track is now long enough to re-base on."""
        track = self._track
        if track and self._consistent(track, pose, local_s, observed):
            track.append(_Anchor(pose, local_s, self._follow(track[-1], local_s, observed)))
        else:
            self._track = track = [_Anchor(pose, local_s, observed)]
        p = self.params
        return len(track) >= p.rebase_poses and local_s - track[0].local_s >= p.rebase_min_s
