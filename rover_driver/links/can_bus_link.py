"""What the links on a CAN bus share: the bus, frames in one at a time, frames out.

:class:`CanBusLink` is the :class:`~rover_driver.links.base.LinkBase` of the project's own
protocol (:class:`~rover_driver.links.can_link.CanLink`) and of ODrive's
(:class:`~rover_driver.links.odrive_link.OdriveLink`): it opens the bus from the bus keys
of the link's parameters (:class:`~rover_driver.links.can_bus.BusParams`), hands the
receive loop one frame at a time, and sends frames under one lock with the wire tap and
the send counters — a failed send marks the link failing and is logged, throttled (a bus
that is gone fails every period).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from rover_driver.errors import LinkError
from rover_driver.links.base import LinkBase, LinkSetup
from rover_driver.links.can_bus import BusParams, CanBus
from rover_driver.links.can_codec import CanFrame, CanFrameRecord
from rover_driver.throttle import ThrottledLog

log = logging.getLogger(__name__)
_throttled = ThrottledLog(log)

#: how long a send may wait for room in the transmit queue before it counts as failed
SEND_TIMEOUT_S = 0.002
#: how long frames on the driver's own ids (or commands to its axes) from another node keep
#: the link in ``impersonation``: somebody else is driving the vehicle
IMPERSONATION_HOLD_S = 1.0


class CanBusLink(LinkBase):
    #: how the link names itself in its messages ("CAN", "ODrive")
    label = "CAN"

    def __init__(self, bus_params: BusParams, setup: LinkSetup | None = None) -> None:
        super().__init__(setup)
        self._bus_params = bus_params
        self._send_lock = threading.Lock()
        self._bus: CanBus | None = None

    def _open_bus(self) -> CanBus:
        """Open the bus (the subclass's ``_open`` calls it and says where it went)."""
        self._bus = CanBus(self._bus_params)
        return self._bus

    def _close(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _receive(self, timeout_s: float) -> CanFrame | None:
        bus = self._bus
        return None if bus is None else bus.receive(timeout_s)

    def _send_frame(self, what: str, make: Callable[[], CanFrame]) -> None:
        """Send the frame ``make`` builds (under the send lock, so frames that count go out
        in the order they were counted); ``what`` names it in a failure's message."""
        bus = self._bus
        if bus is None:
            raise LinkError(f"{self.label} link is not open")
        with self._send_lock:
            frame = make()
            if self.wire_tap is not None:
                self.wire_tap("tx", CanFrameRecord.of(frame))
            try:
                bus.send(frame, SEND_TIMEOUT_S)
            except LinkError as exc:
                self._count_sent(ok=False)
                self._set_failure(str(exc))
                _throttled.log(logging.WARNING, f"{self.label} send of {what} failed: {exc}")
                return
        self._count_sent(ok=True)
