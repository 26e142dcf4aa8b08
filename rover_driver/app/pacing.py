"""Playing time-stamped items back with their original spacing (the players' clock)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def play_timed(
    items: list[tuple[int, T]],
    send: Callable[[T, int], None],
    speed: float,
    should_stop: Callable[[], bool],
    progress: Callable[[float], None] | None,
) -> int:
    """Call ``send(item, log_ns)`` for each ``(log_ns, item)`` at its original spacing
    divided by ``speed``; how many were sent."""
    if not speed > 0.0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    first_ns = items[0][0]
    start = time.monotonic()
    sent = 0
    for ns, item in items:
        due = start + (ns - first_ns) * 1e-9 / speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if should_stop():
            break
        send(item, ns)
        sent += 1
        if progress is not None and sent % 200 == 0:
            progress(sent / len(items))
    return sent
