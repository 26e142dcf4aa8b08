"""Clocks that drive a simulated vehicle: real time on a thread, or lock-step.

* :class:`RealTimeRunner` advances a node's plant every ``step_s`` of wall-clock time on
  absolute deadlines (no drift) and lets it publish what is due; used by ``sim-bridge can``
  and by real-time tests.
* :class:`~rover_driver.clock.LockStepClock` (re-exported here) is simulated time that
  jumps when asked to sleep: the plant advances one step per control period as fast as the
  CPU allows, for fast deterministic tests and the demo.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

from rover_driver.clock import LockStepClock

__all__ = ["LockStepClock", "RealTimeRunner", "SimNode"]

log = logging.getLogger(__name__)


class SimNode(Protocol):
    def advance(self, dt: float) -> None: ...
    def publish_due(self) -> None: ...


class RealTimeRunner:
    """Runs ``node`` in real time on a daemon thread until :meth:`stop` (or ``with``)."""

    #: further behind than this, the runner gives up catching up and starts afresh (the
    #: simulated clock then falls behind the wall clock by the stall). A real vehicle's
    #: clock does not stop while its simulator is descheduled: on this 2-core VM a bare
    #: 1 ms sleep loop measured stalls of 130 ms, which at 0.1 s slowed the simulated
    #: clock ~10 % and aged every later pose by what it lost
    MAX_LAG_S = 0.5

    def __init__(self, node: SimNode, step_s: float = 0.001) -> None:
        if not step_s > 0.0:
            raise ValueError(f"step_s must be > 0, got {step_s!r}")
        self.node = node
        self.step_s = step_s
        self.steps = 0
        self.overruns = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-bridge runner", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def run_for(self, duration_s: float) -> None:
        """Run in the calling thread for ``duration_s`` (or until :meth:`stop`)."""
        self._run(until=time.monotonic() + duration_s)

    def __enter__(self) -> RealTimeRunner:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self, until: float = float("inf")) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set() and deadline < until:
            self.node.advance(self.step_s)
            self.node.publish_due()
            self.steps += 1
            deadline += self.step_s
            lag = time.monotonic() - deadline
            if lag > self.MAX_LAG_S:
                self.overruns += 1
                deadline = time.monotonic()
            elif lag < 0.0:
                self._stop.wait(-lag)
