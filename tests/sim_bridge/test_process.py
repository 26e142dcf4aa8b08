"""The test harness's free ports (``sim_bridge/process.py``)."""

import socket

from sim_bridge import process


def test_free_ports_are_outside_the_range_the_kernel_autobinds_from() -> None:
    # an unbound socket's first send takes a random port of the ephemeral range: a port
    # handed out from there could be taken by the simulated vehicle's own udpout socket
    low, high = process._ephemeral_range()
    assert low < high
    for pick, kind in (
        (process.free_udp_port, socket.SOCK_DGRAM),
        (process.free_tcp_port, socket.SOCK_STREAM),
    ):
        for _ in range(20):
            port = pick()
            assert process._LOWEST_PORT <= port < low
            with socket.socket(socket.AF_INET, kind) as sock:
                sock.bind(("127.0.0.1", port))  # free: binds without SO_REUSEADDR
