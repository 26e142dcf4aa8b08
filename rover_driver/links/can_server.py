"""A CAN bus served to other processes: python-can-remote's WebSocket server.

Where SocketCAN is missing (no ``vcan0``: containers, macOS, Windows, this project's CI)
python-can's ``virtual`` bus joins only buses of one process. `python-can-remote
<https://github.com/christiansandberg/python-can-remote>`_ serves a bus over a WebSocket and
registers the python-can interface ``remote``, so any python-can program — the driver
(``[link.can] interface = "remote"``, ``channel = "ws://127.0.0.1:54701/"``), ``python -m
can.logger -i remote -c ws://127.0.0.1:54701/``, cantools — joins it as a bus of its own.
Each client gets its own instance of the served bus in the server's process, so frames a
client sends reach every other client and not itself, as on a real bus.

:class:`CanServer` runs the server in a thread of this process (``sim-bridge can
--serve-remote``, the tests); ``python -m can_remote -i socketcan -c can0 -H 127.0.0.1``
serves a real bus the same way. The server has no authentication: anybody who reaches its
port drives the rover, so it listens on loopback unless told otherwise.

Two hardenings over the library's server, in subclasses (the protocol stays the library's):

* a WebSocket frame that claims more than :data:`MAX_FRAME_BYTES` is refused before it is
  read (close code 1009, "message too big", and the client is disconnected): the library
  allocates whatever length a frame header claims, so a client could grow the server's
  memory without bound. A CAN FD frame as JSON is under 1 KB.
* whatever ends a client's connection — a close, a reset, a frame refused — is logged as
  one line (``CAN client 127.0.0.1:40412 left: ...``), the client is always removed from
  the server's list, and no traceback reaches the output (the library's handler let an
  ``OSError`` from its own close escape into socketserver's traceback printer).
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import sys
import threading
import time
from types import TracebackType
from typing import Any, Self

from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerProtocol
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

from rover_driver.errors import LinkError, UsageError

log = logging.getLogger(__name__)

#: python-can-remote's own default port
DEFAULT_PORT = 54701
#: the python-can interface name of a served bus's clients
REMOTE_INTERFACE = "remote"
#: the largest WebSocket frame a client may send (bytes); larger: refused, disconnected
MAX_FRAME_BYTES = 64 * 1024
#: WebSocket close code 1009: "message too big" (RFC 6455, 7.4.1)
MESSAGE_TOO_BIG = 1009


class _BoundedWebSocket(WebSocket):  # type: ignore[misc]  # the library is not annotated
    """The library's server-side WebSocket, refusing a frame longer than the bound before
    allocating it (``_read_exactly`` is where the library reads a frame's payload)."""

    def _read_exactly(self, n: int) -> Any:
        if n > MAX_FRAME_BYTES:
            log.warning(
                "CAN client %s sent a frame of %d bytes (more than %d): disconnected",
                _peer(_address_of(self.socket)),
                n,
                MAX_FRAME_BYTES,
            )
            with contextlib.suppress(OSError):
                self.close(MESSAGE_TOO_BIG, "frame too large")
            raise WebsocketClosed(
                MESSAGE_TOO_BIG, f"a frame of {n} bytes, more than {MAX_FRAME_BYTES}"
            )
        return super()._read_exactly(n)


class _ClientHandler(ClientRequestHandler):  # type: ignore[misc]
    """The library's handler (the same handshake and protocol) on a bounded WebSocket; the
    client leaves the server's list however its connection ends."""

    def start_websocket(self) -> None:
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header(
            "Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"] or "")
        )
        offered = self.headers.get("Sec-WebSocket-Protocol", "can.json.v1")
        protocols = [p.strip() for p in offered.split(",")]
        chosen = "can.binary+json.v1" if "can.binary+json.v1" in protocols else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", chosen)
        self.end_headers()
        log.info("CAN client %s joined", _peer(self.client_address))
        websocket = _BoundedWebSocket(None, chosen, sock=self.request)
        protocol = RemoteServerProtocol(self.server.config, websocket)
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:  # an error here reaches the server's handle_error: one line there
            self.server.clients.remove(protocol)
            self.close_connection = True  # no HTTP request after the WebSocket: bytes left
            # of a refused frame would read as one
        log.info("CAN client %s left", _peer(self.client_address))


class _Server(RemoteServer):  # type: ignore[misc]
    """The library's server with :class:`_ClientHandler`; a connection that ends in an error
    is one line in the log, not a traceback."""

    def __init__(self, host: str, port: int, **config: Any) -> None:
        super().__init__(host, port, **config)
        self.RequestHandlerClass = _ClientHandler

    def handle_error(self, request: Any, client_address: Any) -> None:
        exc = sys.exc_info()[1]
        log.info("CAN client %s left: %s", _peer(client_address), _reason(exc))


def _address_of(sock: Any) -> Any:
    try:
        return sock.getpeername()
    except OSError:
        return "(gone)"


def _peer(address: Any) -> str:
    try:
        host, port = address[0], address[1]
    except (TypeError, IndexError):
        return str(address)
    return f"{host}:{port}"


def _reason(exc: BaseException | None) -> str:
    if exc is None:
        return "no reason given"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); the host defaults to 127.0.0.1."""
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise UsageError(f"{text!r}: expected [HOST:]PORT, e.g. 127.0.0.1:{DEFAULT_PORT}") from None
    if not 0 <= port <= 65535:
        raise UsageError(f"{text!r}: the port must be 0 … 65535")
    return host, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class CanServer:
    """Serve the python-can bus ``interface`` / ``channel`` of this process on ``host:port``
    (port 0: any free one, see :attr:`url`) until :meth:`close`."""

    def __init__(self, interface: str, channel: str, host: str = "127.0.0.1", port: int = 0):
        self.interface, self.channel = interface, channel
        self._host, self._port = host, port
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The ``channel`` a client passes with ``interface = "remote"``."""
        if self._server is None:
            raise LinkError("the CAN server is not running")
        host = self._host if ":" not in self._host else f"[{self._host}]"
        return f"ws://{host}:{self._server.server_port}/"

    @property
    def client_count(self) -> int:
        """How many clients are connected now."""
        return 0 if self._server is None else len(self._server.clients)

    def open(self) -> None:
        if not is_loopback(self._host):
            log.warning(
                "serving the CAN bus on %s: anybody who reaches that address can drive the "
                "rover (python-can-remote has no authentication)",
                self._host,
            )
        try:
            server = _Server(self._host, self._port, interface=self.interface, channel=self.channel)
        except OSError as exc:
            raise LinkError(
                f"cannot serve the CAN bus on {self._host}:{self._port}: {exc}"
            ) from exc
        self._server = server
        self._thread = threading.Thread(
            target=server.serve_forever, kwargs={"poll_interval": 0.05}, name="CAN server",
            daemon=True,
        )  # fmt: skip
        self._thread.start()
        log.info("serving %s %s at %s", self.interface, self.channel, self.url)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop serving: no new clients; the connected ones are given ``timeout_s`` to
        leave (each client's bus in this process shuts down within 0.5 s of its leaving,
        python-can-remote's receive poll), then disconnected."""
        server, self._server = self._server, None
        if server is None:
            return
        server.shutdown()
        deadline = time.monotonic() + timeout_s
        while server.clients and time.monotonic() < deadline:
            time.sleep(0.01)
        for protocol in list(server.clients):  # still connected: cut them off
            protocol.running = False
            with contextlib.suppress(OSError):
                protocol._ws.socket.close()
        server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
