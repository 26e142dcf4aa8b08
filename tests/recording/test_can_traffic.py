"""Every CAN link's traffic leaves the log for the usual tools: ``export --can`` writes the
ODrive axes' frames (and a split run's two buses as two channels) for python-can's readers
and ODrive's own DBC; ``replay --to-bus`` plays the received ones onto the bus; a log with
no CAN says what it has instead."""

import itertools
import math
import time
from pathlib import Path

import can
import cantools
import pytest
from rover_driver.app.can_traffic import recorded_buses
from rover_driver.app.config import load_config
from rover_driver.app.player import play_can
from rover_driver.app.stack import build_stack
from rover_driver.cli import main
from rover_driver.errors import RecordingError
from rover_driver.links.odrive_codec import dbc_path
from rover_driver.recording.reader import LogContents, read_log

_channels = itertools.count()
CONFIGS = Path(__file__).parents[2] / "configs"


def _record(tmp_path: Path, config_name: str, *extra: str) -> Path:
    config = load_config(
        CONFIGS / config_name,
        [
            "service.clock=lockstep",
            "trajectory.duration_s=2",
            f'recording.directory="{tmp_path}"',
            *extra,
        ],
    )
    with build_stack(config) as stack:
        stack.service.run()
    assert stack.log_path is not None
    return stack.log_path


def _split_run(tmp_path: Path, pose_channel: str, wheel_channel: str) -> LogContents:
    """A short split run (CAN pose, ODrive wheels) on the given buses, read with its wire."""
    path = _record(
        tmp_path,
        "sim-can-pose-odrive.toml",
        f'link.can.channel="{pose_channel}"',
        f'link.odrive.channel="{wheel_channel}"',
    )
    return read_log(path, wire=True)


@pytest.fixture(scope="module")
def odrive_run(tmp_path_factory) -> tuple[Path, LogContents]:
    channel = f"odrive-traffic-{next(_channels)}"
    path = _record(
        tmp_path_factory.mktemp("odrive"), "sim-odrive.toml", f'link.odrive.channel="{channel}"'
    )
    return path, read_log(path, wire=True)


def test_an_odrive_run_exports_to_blf_that_python_can_reads_and_odrives_dbc_decodes(
    odrive_run, tmp_path: Path
) -> None:
    path, contents = odrive_run
    out = tmp_path / "odrive.blf"
    assert main(["export", str(path), "--can", str(out)]) == 0
    frames = list(can.LogReader(str(out)))  # python-can's own reader
    received, sent = contents.counts["/odrive/rx"], contents.counts["/odrive/tx"]
    assert received > 300 and sent > 200
    assert len(frames) == received + sent
    assert sum(m.is_rx for m in frames) == received
    assert {m.channel for m in frames} == {0}
    assert all(b.timestamp >= a.timestamp for a, b in itertools.pairwise(frames))
    # ODrive's published DBC (odrive-can's copy) decodes every frame the run exchanged
    dbc = cantools.database.load_file(dbc_path(), database_format="dbc")
    names = [dbc.get_message_by_frame_id(m.arbitration_id).name for m in frames]
    assert {"Axis0_Heartbeat", "Axis1_Get_Encoder_Estimates", "Axis0_Set_Input_Vel"} <= set(names)
    # the velocity setpoints are every period's command in motor turns/s (left forward,
    # right mirrored: reverse; gear 1 → ω_wheel / 2π, as float32), then the stop on exit
    for frame_id, column, sign in ((0x0D, "wheel_left", 1.0), (0x2D, "wheel_right", -1.0)):
        sent_turns = [
            dbc.decode_message(m.arbitration_id, m.data)["Input_Vel"]
            for m in frames
            if not m.is_rx and m.arbitration_id == frame_id  # Axis0/1_Set_Input_Vel
        ]
        commanded = [sign * getattr(row, column) / (2 * math.pi) for row in contents.control]
        assert max(abs(c) for c in commanded) > 1.0  # it drove
        assert sent_turns[: len(commanded)] == pytest.approx(commanded, rel=1e-6, abs=1e-7)
        assert sent_turns[len(commanded) :] == [0.0]


def test_a_split_run_on_two_buses_exports_each_bus_as_its_own_channel(tmp_path: Path) -> None:
    n = next(_channels)
    contents = _split_run(tmp_path, f"pose-{n}", f"wheels-{n}")
    out = tmp_path / "split.asc"
    assert main(["export", str(contents.path), "--can", str(out)]) == 0
    frames = list(can.LogReader(str(out)))
    pose_frames = contents.counts["/can/rx"] + contents.counts["/can/tx"]
    wheel_frames = contents.counts["/odrive/rx"] + contents.counts["/odrive/tx"]
    assert pose_frames > 200 and wheel_frames > 200
    # each frame on the channel of the bus it was on (numbered in recorded_buses' order)
    buses = recorded_buses(contents)
    assert {b.channel: b.kinds for b in buses} == {
        f"pose-{n}": ("can",),
        f"wheels-{n}": ("odrive",),
    }
    by_channel = [sum(1 for m in frames if m.channel == ch) for ch in range(len(buses))]
    assert by_channel == [pose_frames if b.kinds == ("can",) else wheel_frames for b in buses]
    assert len(frames) == pose_frames + wheel_frames


def test_a_split_run_on_one_bus_is_one_channel_with_both_links_frames(tmp_path: Path) -> None:
    channel = f"shared-{next(_channels)}"
    contents = _split_run(tmp_path, channel, channel)
    (bus,) = recorded_buses(contents)
    assert bus.channel == channel and set(bus.kinds) == {"can", "odrive"}
    total = sum(contents.counts[f"/{k}/{d}"] for k in ("can", "odrive") for d in ("rx", "tx"))
    assert len(bus.frames) == total


def test_to_bus_plays_an_odrive_runs_received_frames_onto_the_bus(odrive_run) -> None:
    path, contents = odrive_run
    channel = f"odrive-play-{next(_channels)}"
    expected = [
        (record["id"], bytes.fromhex(record["data"]))
        for _, topic, record in contents.wire
        if topic == "/odrive/rx"
    ]
    with can.Bus(interface="virtual", channel=channel) as listener:
        argv = ["replay", str(path), "--to-bus", "--channel", channel, "--speed", "50"]
        assert main(argv) == 0
        heard = []
        deadline = time.monotonic() + 10.0
        while len(heard) < len(expected) and time.monotonic() < deadline:
            message = listener.recv(timeout=0.5)
            if message is None:
                break
            heard.append((message.arbitration_id, bytes(message.data)))
    assert heard == expected  # every received frame, in order, byte for byte


def test_play_can_sends_each_bus_of_a_split_run_onto_its_own_bus(tmp_path: Path) -> None:
    n = next(_channels)
    contents = _split_run(tmp_path, f"pose-play-{n}", f"wheels-play-{n}")
    with (
        can.Bus(interface="virtual", channel=f"pose-play-{n}") as pose_bus,
        can.Bus(interface="virtual", channel=f"wheels-play-{n}") as wheel_bus,
    ):
        sent, targets = play_can(contents, speed=50.0)
        counts = {}
        for name, bus in (("pose", pose_bus), ("wheels", wheel_bus)):
            counts[name] = 0
            for _ in range(10_000):  # bounded: at most every frame the log has
                if bus.recv(timeout=0.2) is None:
                    break
                counts[name] += 1
    assert sorted(targets) == sorted([f"virtual pose-play-{n}", f"virtual wheels-play-{n}"])
    assert counts == {"pose": contents.counts["/can/rx"], "wheels": contents.counts["/odrive/rx"]}
    assert sent == counts["pose"] + counts["wheels"]


def test_a_mavlink_log_names_its_wire_traffic_instead_of_blaming_raw_wire(tmp_path) -> None:
    contents = LogContents(
        tmp_path / "mavlink.mcap",
        schemas={"/mavlink/rx": "rover_driver.MavlinkMessage", "/rover/control": "x"},
        wire=[(1, "/mavlink/rx", {}), (2, "/mavlink/rx", {}), (3, "/mavlink/tx", {})],
    )
    with pytest.raises(RecordingError) as caught:
        recorded_buses(contents)
    message = str(caught.value)
    assert "no CAN frames in the log" in message
    assert "/mavlink/rx (2), /mavlink/tx (1)" in message and "raw_wire" not in message


def test_a_can_run_recorded_without_raw_wire_says_so(tmp_path: Path, capsys) -> None:
    path = _record(
        tmp_path,
        "sim-can.toml",
        f'link.can.channel="no-wire-{next(_channels)}"',
        "recording.raw_wire=false",
    )
    assert main(["export", str(path), "--can", str(tmp_path / "x.blf")]) == 1
    err = capsys.readouterr().err
    assert "the can run was recorded with recording.raw_wire = false" in err
    assert "Traceback" not in err
    assert main(["replay", str(path), "--to-bus", "--channel", "nowhere"]) == 1
    assert "recording.raw_wire = false" in capsys.readouterr().err


def test_records_that_are_not_frames_are_left_out_and_counted(tmp_path) -> None:
    good = {"id": 0x112, "extended": False, "error_frame": False, "remote_frame": False}
    good |= {"dlc": 2, "data": "0102"}
    contents = LogContents(
        tmp_path / "edited.mcap",
        schemas={"/can/rx": "rover_driver.CanFrame", "/can/tx": "rover_driver.CanFrame"},
        wire=[
            (1, "/can/rx", good),
            (2, "/can/rx", {"id": "0x112", "data": "0102"}),  # an id that is not a number
            (3, "/can/rx", {**good, "data": "zz"}),  # a payload that is not hex
            (4, "/can/tx", "garbage"),  # not a record at all
        ],
    )
    (bus,) = recorded_buses(contents)
    assert bus.unreadable == 3
    assert [(ns, f.arbitration_id, f.data, rx) for ns, f, rx in bus.frames] == [
        (1, 0x112, b"\x01\x02", True)
    ]
