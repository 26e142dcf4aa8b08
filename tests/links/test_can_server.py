"""The remote-CAN server (python-can-remote's, hardened; issue 26, item 10): a frame that
claims a huge size is refused before it is allocated, and however a client leaves, the
server logs one line and no traceback. The clients are python-can-remote's own."""

import logging
import socket
import struct
import time
from pathlib import Path

import can
import pytest
from can_remote.client import RemoteClientProtocol
from can_remote.websocket import BINARY, WebSocket
from rover_driver.links.can_server import MAX_FRAME_BYTES, REMOTE_INTERFACE, CanServer

TIMEOUT_S = 5.0
GIB = 1 << 30


def _resident_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def _raw_client(url: str) -> WebSocket:
    """A client by python-can-remote's own WebSocket and protocol, its socket ours to break."""
    websocket = WebSocket(url, ["can.binary+json.v1", "can.json.v1"])
    RemoteClientProtocol({}, websocket)  # the bus request and the server's response
    return websocket


def _name(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    return f"{host}:{port}"


def _left_lines(caplog, peer: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if f"CAN client {peer} left" in r.getMessage()]


@pytest.fixture
def server(caplog):
    caplog.set_level(logging.INFO, logger="rover_driver.links.can_server")
    with CanServer("virtual", f"server-test-{time.monotonic_ns()}") as served:
        yield served


def test_a_frame_claiming_a_gigabyte_is_refused_unread_and_the_bus_serves_on(
    server, caplog, wait_until
) -> None:
    # before: the server allocated whatever a frame header claimed (bytearray(n)): 1 GiB
    attacker = _raw_client(server.url)
    peer = _name(attacker.socket)
    resident_before = _resident_bytes()
    header = struct.pack(">BBQ", 0x80 | BINARY, 0x80 | 127, GIB) + b"\0\0\0\0"  # masked
    attacker.socket.sendall(header)  # all of it read: the server's close is a clean FIN
    attacker.socket.settimeout(TIMEOUT_S)
    received = b""
    while chunk := attacker.socket.recv(4096):  # until the server closes: EOF
        received += chunk
    assert received[:2] == bytes([0x88, 2 + len("frame too large")])  # a close frame,
    assert struct.unpack(">H", received[2:4]) == (1009,)  # "message too big",
    assert received[4:] == b"frame too large"
    assert _resident_bytes() - resident_before < 256 * 2**20
    assert wait_until(lambda: len(_left_lines(caplog, peer)) == 1)
    assert any(
        f"sent a frame of {GIB} bytes (more than {MAX_FRAME_BYTES}): disconnected" in r.getMessage()
        for r in caplog.records
    )
    # the served bus still works for its other clients
    with (
        can.Bus(interface=REMOTE_INTERFACE, channel=server.url) as one,
        can.Bus(interface=REMOTE_INTERFACE, channel=server.url) as other,
    ):
        one.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        message = other.recv(TIMEOUT_S)
    assert message is not None and message.arbitration_id == 0x123


@pytest.mark.parametrize("how", ["reset", "closed without a close frame", "shut down"])
def test_a_client_that_leaves_is_one_line_and_no_traceback(
    server, caplog, capfd, how, wait_until
) -> None:
    # before: a reset connection printed socketserver's full traceback (the library's own
    # close raised OSError on the dead socket) and stayed in the server's client list
    if how == "shut down":
        bus = can.Bus(interface=REMOTE_INTERFACE, channel=server.url)
        peer = _name(bus.socket)
        assert wait_until(lambda: server.client_count == 1)
        bus.shutdown()
    else:
        websocket = _raw_client(server.url)
        peer = _name(websocket.socket)
        assert wait_until(lambda: server.client_count == 1)
        if how == "reset":  # SO_LINGER 0: the kernel sends RST
            websocket.socket.setsockopt(
                socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0)
            )
        websocket.socket.close()
    assert wait_until(lambda: len(_left_lines(caplog, peer)) == 1)
    assert wait_until(lambda: server.client_count == 0)
    time.sleep(0.2)  # anything printed late would be printed by now
    assert len(_left_lines(caplog, peer)) == 1
    printed = "".join(capfd.readouterr())
    assert "Exception occurred during processing of request" not in printed  # socketserver's
    assert "Traceback" not in printed
