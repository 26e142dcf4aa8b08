"""Bus backends the CAN contract tests run against: python-can ``virtual`` always, and
SocketCAN on ``vcan0`` where the host has it (it is missing on CI machines)."""

import itertools
import socket
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rover_driver.links.can import CanLinkParams

_channels = itertools.count()


def vcan0_available() -> bool:
    if not Path("/sys/class/net/vcan0").exists():
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind(("vcan0",))
    except (OSError, AttributeError):
        return False
    return True


VCAN_REASON = (
    "SocketCAN vcan0 is not available here (no vcan kernel module or interface); on a Linux "
    "host run: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && "
    "sudo ip link set up vcan0"
)


@pytest.fixture(
    params=[
        pytest.param("virtual"),
        pytest.param(
            "socketcan",
            marks=pytest.mark.skipif(not vcan0_available(), reason=VCAN_REASON),
        ),
    ]
)
def bus_params(request: pytest.FixtureRequest) -> CanLinkParams:
    """Link/node bus parameters: a fresh virtual channel per test, or vcan0."""
    if request.param == "virtual":
        return CanLinkParams(interface="virtual", channel=f"test-{next(_channels)}")
    return CanLinkParams(interface="socketcan", channel="vcan0")


@pytest.fixture
def wait_until(request: pytest.FixtureRequest) -> Callable[..., bool]:
    """``wait_until(condition, timeout_s=TIMEOUT_S)``: poll ``condition()`` until it is true
    or the time is up (the test module's ``TIMEOUT_S`` by default); its last value."""
    default_timeout_s: float = request.module.TIMEOUT_S

    def wait(condition: Callable[[], object], timeout_s: float = default_timeout_s) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            time.sleep(0.002)
        return bool(condition())

    return wait
