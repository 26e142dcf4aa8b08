"""The live view: a Foxglove WebSocket client (the `websockets` package speaking the
protocol's v1 framing, nothing of foxglove-sdk on this side) watches a run and gets the
same messages the MCAP file gets; addresses that are not loopback need a flag."""

import json
import re
import socket
import struct
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rover_driver.app.config import load_config
from rover_driver.app.live_replay import load_messages, play_live
from rover_driver.app.stack import build_stack
from rover_driver.cli import main
from rover_driver.cli.layout import shipped_layout
from rover_driver.control.cycle import ControlRow
from rover_driver.errors import ConfigError
from rover_driver.recording import topics
from rover_driver.recording.layout import layout_json
from rover_driver.recording.live import CLOSE_TIMEOUT_S, LiveView, parse_address
from rover_driver.recording.reader import read_log
from rover_driver.recording.recorder import RUN_TOPICS, run_topic_schemas
from rover_driver.service import ExitReason
from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.sync.client import connect
from websockets.uri import parse_uri

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk servers accept (the v1 framing)
MESSAGE_DATA = 0x01
WATCHED = (topics.POSE, topics.CONTROL, topics.PATH)


def _watch(port: int, received: dict, ready: threading.Event, stop: threading.Event) -> None:
    """Subscribe to every advertised channel we watch; keep (topic, log_time) → payload."""
    url = f"ws://127.0.0.1:{port}"
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, close_timeout=0.5) as ws:
        ready.set()
        by_subscription: dict[int, str] = {}
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server went away at the end of the run
                return
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "advertise":
                    subscriptions = []
                    for channel in message["channels"]:
                        if channel["topic"] in WATCHED:
                            sub_id = len(by_subscription) + 1
                            by_subscription[sub_id] = channel["topic"]
                            subscriptions.append({"id": sub_id, "channelId": channel["id"]})
                    if subscriptions:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            elif frame[0] == MESSAGE_DATA:
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                received[(by_subscription[sub_id], log_ns)] = bytes(frame[13:])


def test_a_live_client_gets_the_same_messages_as_the_file(tmp_path: Path) -> None:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            'link.can.channel="live-1"',
            "service.clock=realtime",
            "service.rate_hz=50",
            "trajectory.duration_s=2",
            f'recording.directory="{tmp_path}"',
        ],
    )
    live = LiveView("127.0.0.1", 0, run_topic_schemas())  # as run --live makes it
    received: dict = {}
    ready, stop = threading.Event(), threading.Event()
    client = threading.Thread(target=_watch, args=(live.port, received, ready, stop), daemon=True)
    client.start()
    assert ready.wait(5)
    with build_stack(config, live=live) as stack:
        stack.service.run()
    stop.set()
    client.join(5)
    with stack.log_path.open("rb") as f:
        recorded = {
            (channel.topic, message.log_time): message.data
            for _, channel, message in make_reader(f).iter_messages(topics=list(WATCHED))
        }
    got = {topic for topic, _ in received}
    assert {topics.POSE, topics.CONTROL} <= got
    poses = [key for key in received if key[0] == topics.POSE]
    assert len(poses) > 50  # ~100 periods; the first few go by before the subscription
    for key, payload in received.items():
        assert recorded[key] == payload, key  # the same bytes at the same log time
    control = json.loads(received[next(k for k in received if k[0] == topics.CONTROL)])
    assert {"state", "x", "x_ref", "v", "omega"} <= set(control)
    health = read_log(stack.log_path).last_health  # what the live view was handed
    assert health["live_messages"] > len(poses) and health["recorder_dropped"] == 0
    # the channels it declared before serving are the file's, schema for schema
    declared = run_topic_schemas()
    with stack.log_path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        if channel.topic in declared:
            schema = summary.schemas[channel.schema_id]
            (name, encoding, data), message_encoding = declared[channel.topic]
            assert (schema.name, schema.encoding, schema.data) == (name, encoding, data)
            assert channel.message_encoding == message_encoding


def test_a_client_that_connects_before_the_run_learns_every_run_topic_at_once() -> None:
    """The cause of the flaky live test: a channel created while a client is connected is
    advertised to it before foxglove-sdk's record of that client's channels has it, and a
    subscription in that moment is refused ("Unknown channel ID"; 3 runs in 25 under load
    lost /rover/control). Declared before serving, every run topic is in the advertisement
    a client gets as it connects, before its first subscription can be read."""
    live = LiveView("127.0.0.1", 0, run_topic_schemas())
    try:
        url = f"ws://127.0.0.1:{live.port}"
        with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, close_timeout=0.5) as ws:
            advertised: set[str] = set()
            deadline = time.monotonic() + 5.0
            while not set(RUN_TOPICS) <= advertised and time.monotonic() < deadline:
                message = json.loads(ws.recv(timeout=5))
                if message["op"] == "advertise":
                    advertised |= {c["topic"] for c in message["channels"]}
            assert set(RUN_TOPICS) <= advertised
    finally:
        live.close()


def _stuck_client(port: int) -> socket.socket:
    """A client that subscribes to every channel and then never reads: the `websockets`
    library's sans-I/O client protocol on a socket of ours with a tiny receive buffer."""
    protocol = ClientProtocol(parse_uri(f"ws://127.0.0.1:{port}"), subprotocols=[SUBPROTOCOL])
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    protocol.send_request(protocol.connect())
    for data in protocol.data_to_send():
        sock.sendall(data)
    advertised = None
    while advertised is None:
        protocol.receive_data(sock.recv(65536))
        for event in protocol.events_received():
            if isinstance(event, Frame) and event.opcode == Opcode.TEXT:
                message = json.loads(event.data)
                if message["op"] == "advertise":
                    advertised = message["channels"]
    subscriptions = [{"id": i + 1, "channelId": c["id"]} for i, c in enumerate(advertised)]
    protocol.send_text(json.dumps({"op": "subscribe", "subscriptions": subscriptions}).encode())
    for data in protocol.data_to_send():
        sock.sendall(data)
    return sock


def test_clients_that_never_read_do_not_hold_the_end_of_a_run(tmp_path: Path, caplog) -> None:
    # the red team's 200 clients that subscribe and never read: before, the stack's exit
    # (foxglove-sdk's stop, waiting for each client to take its close) held the process
    # for minutes after FINISHED; now the close gives up after CLOSE_TIMEOUT_S and says so
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            'link.can.channel="live-stuck"',
            "service.clock=realtime",
            "service.rate_hz=50",
            "trajectory.duration_s=1.5",
            f'recording.directory="{tmp_path}"',
        ],
    )
    live = LiveView("127.0.0.1", 0)
    schema = ("foxglove.SceneUpdate", "protobuf", b"")
    live.add(topics.PATH, schema, "protobuf", b"the plan", 1)  # a channel to subscribe to
    stuck = [_stuck_client(live.port) for _ in range(200)]
    try:
        with build_stack(config, live=live) as stack:
            for i in range(300):  # big messages: every client's buffers fill
                live.add(topics.PATH, schema, "protobuf", bytes(20_000), 2 + i)
            summary = stack.service.run()
            finished = time.monotonic()
        closed_s = time.monotonic() - finished
    finally:
        for sock in stuck:
            sock.close()
    assert summary.reason == ExitReason.FINISHED
    assert "clients that do not read held the close for 1 s; dropped" in caplog.text
    assert closed_s < CLOSE_TIMEOUT_S + 3.0  # bounded (before: minutes); measured ~1.1 s


def test_a_late_joiner_gets_the_planned_path_at_once(tmp_path: Path) -> None:
    live = LiveView("127.0.0.1", 0)
    try:
        schema = ("foxglove.SceneUpdate", "protobuf", b"")
        live.add(topics.PATH, schema, "protobuf", b"the plan", 123)
        received: dict = {}
        ready, stop = threading.Event(), threading.Event()
        client = threading.Thread(
            target=_watch, args=(live.port, received, ready, stop), daemon=True
        )
        client.start()
        assert ready.wait(5)
        for _ in range(50):
            if (topics.PATH, 123) in received:
                break
            stop.wait(0.1)
        stop.set()
        client.join(5)
        assert received[(topics.PATH, 123)] == b"the plan"
    finally:
        live.close()


@pytest.mark.parametrize(
    ("text", "allowed", "expected"),
    [
        ("127.0.0.1:8765", False, ("127.0.0.1", 8765)),
        ("9000", False, ("127.0.0.1", 9000)),
        ("[::1]:8765", False, ("::1", 8765)),
        ("0.0.0.0:8765", True, ("0.0.0.0", 8765)),
    ],
)
def test_live_addresses(text, allowed, expected) -> None:
    assert parse_address(text, allow_remote=allowed) == expected


def test_a_live_address_off_loopback_needs_the_flag() -> None:
    with pytest.raises(ConfigError, match=r"not loopback.*--live-allow-remote"):
        parse_address("0.0.0.0:8765")
    with pytest.raises(ConfigError, match="port must be a number"):
        parse_address("127.0.0.1:http")


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("live-replay")
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            'link.can.channel="live-2"',
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=3",
            f'recording.directory="{directory}"',
        ],
    )
    with build_stack(config) as stack:
        stack.service.run()
    return stack.log_path


def test_replay_live_plays_a_recorded_run_into_the_live_view(recorded_run: Path) -> None:
    live = LiveView("127.0.0.1", 0)
    received: dict = {}
    ready, stop = threading.Event(), threading.Event()
    client = threading.Thread(target=_watch, args=(live.port, received, ready, stop), daemon=True)
    client.start()
    try:
        assert ready.wait(5)
        sent = play_live(load_messages(recorded_run), live, speed=2.0)  # 3 s of run in 1.5 s
    finally:
        stop.set()
        client.join(5)
        live.close()
    with recorded_run.open("rb") as f:
        messages = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]
    assert sent == len(messages)  # every message of the file, wire frames and logs included
    recorded = {(topic, ns): data for topic, ns, data in messages if topic in WATCHED}
    assert sum(1 for topic, _ in received if topic == topics.POSE) > 100  # of ~150
    assert all(recorded[key] == payload for key, payload in received.items())


def test_replay_live_from_the_command_line(recorded_run: Path, capsys) -> None:
    argv = ["replay", str(recorded_run), "--live", "127.0.0.1:0", "--speed", "100"]
    assert main(argv) == 0
    out = capsys.readouterr()
    assert "into the live view at 100×" in out.out and "live view: ws://127.0.0.1:" in out.err
    assert main(["replay", str(recorded_run), "--live", "--to-bus"]) == 2


def test_the_shipped_layout_is_the_generated_one() -> None:
    assert shipped_layout() == layout_json()


def test_the_layout_names_only_topics_a_run_publishes(recorded_run: Path) -> None:
    named = set(re.findall(r'"(/[a-z_/]+)', layout_json()))
    with recorded_run.open("rb") as f:
        published = {channel.topic for channel in make_reader(f).get_summary().channels.values()}
    assert named and named <= published, named - published
    assert {topics.PATH, topics.POSE, topics.REFERENCE, topics.CONTROL, topics.LOG} <= named
    fields = set(re.findall(r'"/rover/control\.([a-z_]+)', layout_json()))
    assert {"x_e", "y_e", "theta_e", "v", "omega", "state"} <= fields <= set(ControlRow._fields)


def test_the_layout_command_writes_it(tmp_path: Path) -> None:
    out = tmp_path / "layout.json"
    assert main(["layout", "-o", str(out)]) == 0
    assert json.loads(out.read_text())["content"]["type"] == "split"


def test_the_layouts_command_plots_span_the_configs_limits(tmp_path: Path) -> None:
    config = tmp_path / "rover.toml"
    config.write_text("[vehicle]\nmax_speed_mps = 0.8\nmax_yaw_rate_radps = 1.2\n")
    out = tmp_path / "layout.json"
    assert main(["layout", "--config", str(config), "-o", str(out)]) == 0
    text = out.read_text()
    assert '"minYValue":-0.8,"maxYValue":0.8' in text.replace(" ", "")
    assert '"minYValue":-1.2,"maxYValue":1.2' in text.replace(" ", "")
