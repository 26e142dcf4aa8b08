"""Bus backends the CAN contract tests run against: python-can ``virtual`` always, and
SocketCAN on ``vcan0`` where the host has it (it is missing on CI machines)."""

import itertools
import socket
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
