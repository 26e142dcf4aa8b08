"""Run ``sim-bridge mavlink`` or ``sim-bridge can --serve-remote`` in its own process, for
tests, benchmarks and demos.

The vehicle sends to ``udpout:127.0.0.1:PORT`` (loopback only) and the driver listens on
``udpin:127.0.0.1:PORT``; or (``tcp=True``) the vehicle serves ``tcpin:127.0.0.1:PORT``, as
SITL's SERIAL0 does, and the driver connects with ``tcp:127.0.0.1:PORT``. The CAN rover
serves its bus on ``ws://127.0.0.1:PORT/`` (python-can-remote). Every process
started here ends by itself after ``lifetime_s`` whatever happens to its parent, and is
stopped when the context exits.
"""

from __future__ import annotations

import contextlib
import random
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

#: where the kernel picks the source ports of unbound sockets (Linux's default range)
_EPHEMERAL_FALLBACK = (32768, 60999)
#: the free ports handed out are drawn below that range, from here up
_LOWEST_PORT = 10000


def _ephemeral_range() -> tuple[int, int]:
    try:
        low, high = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(low), int(high)
    except (OSError, ValueError):
        return _EPHEMERAL_FALLBACK


def _free_port(kind: socket.SocketKind) -> int:
    """A port of 127.0.0.1 that is free now, *outside* the ephemeral range. A port the
    kernel handed out (bind to 0) is one it may hand out again: the simulated vehicle's
    ``udpout:`` socket is bound on its first send to a random ephemeral port, and once in a
    few thousand runs that was the port just picked for the driver to listen on (the
    driver's probe then refused it as held by another process)."""
    low, _ = _ephemeral_range()
    rng = random.Random()
    for _ in range(200):
        port = rng.randrange(_LOWEST_PORT, max(low, _LOWEST_PORT + 1))
        with socket.socket(socket.AF_INET, kind) as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue  # taken: draw again
            return port
    with socket.socket(socket.AF_INET, kind) as sock:  # nothing free below the range
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 that is free now (see :func:`_free_port`)."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port of 127.0.0.1 that is free now (see :func:`_free_port`)."""
    return _free_port(socket.SOCK_STREAM)


@dataclass
class SimProcess:
    """A running simulated vehicle: the port to listen on, and its process."""

    port: int
    process: subprocess.Popen[bytes]
    tcp: bool = False

    @property
    def connect(self) -> str:
        """The driver's connection string for it."""
        return f"{'tcp' if self.tcp else 'udpin'}:127.0.0.1:{self.port}"


@contextlib.contextmanager
def mavlink_sim(
    log_path: Path | None,
    *args: str,
    lifetime_s: float = 60.0,
    boot_time_s: float = 0.0,
    tcp: bool = False,
) -> Iterator[SimProcess]:
    """Start the simulated vehicle with extra ``sim-bridge mavlink`` arguments. Its output
    goes to ``log_path`` (or nowhere). It boots in ``boot_time_s`` (default 0: ready at
    once; the real autopilot's 42 s is ``simulator.mavlink.boot_time_s``'s default)."""
    port = free_tcp_port() if tcp else free_udp_port()
    command = [
        sys.executable,
        "-m",
        "sim_bridge",
        "mavlink",
        "--connect",
        f"{'tcpin' if tcp else 'udpout'}:127.0.0.1:{port}",
        "--duration",
        str(lifetime_s),
        "--set",
        f"simulator.mavlink.boot_time_s={boot_time_s}",
        *args,
    ]
    with contextlib.ExitStack() as stack:
        log = stack.enter_context(log_path.open("w")) if log_path else subprocess.DEVNULL
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        try:
            yield SimProcess(port, process, tcp)
        finally:
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=10)


@dataclass
class CanSimProcess:
    """A running simulated CAN rover serving its bus: the URL to join, and its process."""

    url: str
    process: subprocess.Popen[bytes]


@contextlib.contextmanager
def can_sim(
    log_path: Path | None,
    *args: str,
    lifetime_s: float = 60.0,
    ready_timeout_s: float = 20.0,
    kind: str = "can",
) -> Iterator[CanSimProcess]:
    """Start ``sim-bridge can`` (``kind = "odrive"``: ``sim-bridge odrive``) with
    ``--serve-remote 127.0.0.1:PORT`` and extra arguments, and wait (at most
    ``ready_timeout_s``) until its server accepts connections."""
    port = free_tcp_port()
    command = [
        sys.executable,
        "-m",
        "sim_bridge",
        kind,
        "--serve-remote",
        f"127.0.0.1:{port}",
        "--duration",
        str(lifetime_s),
        *args,
    ]
    with contextlib.ExitStack() as stack:
        log = stack.enter_context(log_path.open("w")) if log_path else subprocess.DEVNULL
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        try:
            wait_for_listener(port, process, ready_timeout_s)
            yield CanSimProcess(f"ws://127.0.0.1:{port}/", process)
        finally:
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=10)


def wait_for_listener(port: int, process: subprocess.Popen[bytes], timeout_s: float) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:``port`` (while
    ``process`` runs), at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"sim-bridge can did not serve 127.0.0.1:{port} within {timeout_s:g} s")
