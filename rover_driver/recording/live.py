"""The run, live, over the Foxglove WebSocket protocol (foxglove-sdk's server).

:class:`LiveView` serves the same topics, schemas and payloads as the MCAP file: the
recorder builds each message once and hands it to the file and to the live view ("log
once, to every sink"), on the recorder's own thread, so a live session never touches the
control loop. The server is foxglove-sdk's (``foxglove.start_server``): it keeps a bounded
backlog per client (``message_backlog_size``) and drops a slow client's oldest messages
instead of waiting for it. The planned path and the latest control row, health and pose
are sent again when a client subscribes, so a late joiner sees the plan and the state at
once.

It binds 127.0.0.1 by default; any other address exposes the vehicle's data to the network
and needs ``allow_remote``.

Closing is bounded (:meth:`LiveView.close`, ``CLOSE_TIMEOUT_S``): foxglove-sdk's
``stop()`` waits for every client to take its close frame, for ever — 200 clients that
subscribed and never read held a finished run's exit for minutes. The stop runs on a
thread of its own; what has not finished after the timeout is left to the process's exit
(the server's tasks are native threads that end with it), with one warning line.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time
from collections.abc import Mapping
from typing import Any

import foxglove
from foxglove.websocket import ServerListener

from rover_driver.errors import ConfigError, RecordingError
from rover_driver.recording import topics

__all__ = ["DEFAULT_ADDRESS", "LiveView", "parse_address"]

log = logging.getLogger(__name__)

DEFAULT_ADDRESS = "127.0.0.1:8765"
#: per-client backlog of the server: at 100 Hz about 4 topics a period, ~2.5 s
BACKLOG_MESSAGES = 1024
#: how long closing waits for the clients to take the server's close (s)
CLOSE_TIMEOUT_S = 1.0
#: topics whose last message a new subscriber gets at once
LATCHED = (topics.PATH, topics.CONTROL, topics.HEALTH, topics.POSE, topics.TF)


def parse_address(text: str, *, allow_remote: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``) → (host, port); a host that is not loopback needs
    ``allow_remote``. ConfigError with the reason otherwise."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "127.0.0.1", text
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ConfigError(f"--live {text!r}: the port must be a number in 0..65535")
    host = host.strip("[]") or "127.0.0.1"
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        raise ConfigError(f"--live {text!r}: {host!r} is not an IP address") from None
    if not loopback and not allow_remote:
        raise ConfigError(
            f"--live {text!r}: {host} is not loopback; serving the vehicle's data to the "
            "network needs --live-allow-remote"
        )
    return host, int(port_text)


class _Listener(ServerListener):
    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        del client
        self._view.resend(str(channel.topic))


class LiveView:
    """The server, and a channel per topic. ``channels`` (topic → (schema, message
    encoding)) are declared before it serves: a client then learns them as it connects,
    before it can subscribe. A channel first seen while a client is connected is advertised
    to it while the server's own record of that client's channels may still lack it:
    foxglove-sdk 0.30 then answers a subscription that arrives within that moment with
    "Unknown channel ID" and the client never gets the topic (the live test lost
    /rover/control so 3 times in 25 under load)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        channels: Mapping[str, tuple[tuple[str, str, bytes], str]] | None = None,
    ) -> None:
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, (schema, message_encoding) in (channels or {}).items():
            self._channel(topic, schema, message_encoding)
        try:
            self._server = foxglove.start_server(
                name="rover-driver",
                host=host,
                port=port,
                context=self._context,
                server_listener=_Listener(self),
                message_backlog_size=BACKLOG_MESSAGES,
            )
        except Exception as exc:  # the SDK raises its own error types
            raise RecordingError(f"live view: cannot serve on {host}:{port}: {exc}") from exc
        self.host = host
        self._last: dict[str, tuple[bytes, int]] = {}
        self.sent = 0
        self._stopping: threading.Thread | None = None
        self._stop_started = 0.0
        log.info("live view on ws://%s:%d (Foxglove: open a WebSocket connection)", host, port)

    @property
    def port(self) -> int:
        """The port served (the one asked for, or the one the system chose for 0)."""
        return int(self._server.port)

    def add(
        self,
        topic: str,
        schema: tuple[str, str, bytes],
        message_encoding: str,
        payload: bytes,
        log_ns: int,
    ) -> None:
        """One message, as the file gets it (schema = (name, encoding, data))."""
        with self._lock:
            channel = self._channels.get(topic) or self._channel(topic, schema, message_encoding)
            if topic in LATCHED:
                self._last[topic] = (payload, log_ns)
        channel.log(payload, log_time=log_ns)
        self.sent += 1

    def _channel(
        self, topic: str, schema: tuple[str, str, bytes], message_encoding: str
    ) -> foxglove.Channel:
        """A new channel for ``topic`` (the caller holds the lock, or owns the view)."""
        name, encoding, data = schema
        channel = self._channels[topic] = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=name, encoding=encoding, data=data),
            message_encoding=message_encoding,
            context=self._context,
        )
        return channel

    def resend(self, topic: str) -> None:
        """Send a latched topic's last message again (a client just subscribed to it)."""
        with self._lock:
            last, channel = self._last.get(topic), self._channels.get(topic)
        if last is not None and channel is not None:
            channel.log(last[0], log_time=last[1])

    def start_close(self) -> None:
        """Begin stopping the server (on a thread of its own); :meth:`close` waits for it.
        The owner starts it before closing the rest, so the wait overlaps theirs."""
        if self._stopping is None:
            self._stopping = threading.Thread(
                target=self._server.stop, name="live view stop", daemon=True
            )
            self._stop_started = time.monotonic()
            self._stopping.start()

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Stop serving within ``timeout_s`` of :meth:`start_close` (or of now); True if
        every client took the close in time (else they are dropped with the process: see
        the module doc)."""
        self.start_close()
        assert self._stopping is not None
        self._stopping.join(max(0.0, self._stop_started + timeout_s - time.monotonic()))
        if self._stopping.is_alive():
            log.warning(
                "live view: clients that do not read held the close for %g s; dropped",
                timeout_s,
            )
            return False
        return True
