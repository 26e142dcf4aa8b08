"""MCAP logs of runs: what is recorded, read back, replayed, plotted and summarised."""

import itertools
import json
import math
import signal
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import can
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.player import play_can
from rover_driver.app.stack import build_stack
from rover_driver.cli import main
from rover_driver.control.double_loop import ControllerParams
from rover_driver.recording import topics
from rover_driver.recording.reader import read_log

_channels = itertools.count()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _record_run(tmp_path: Path, *extra: str, keep_trace: bool = True):
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=4",
            f'link.can.channel="recording-{next(_channels)}"',
            f'recording.directory="{tmp_path}"',
            *extra,
        ],
    )
    with build_stack(config, keep_trace=keep_trace) as stack:
        result = stack.service.run()
    assert stack.log_path is not None
    return stack.log_path, result


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path, result = _record_run(tmp_path_factory.mktemp("run"))
    return path, result, read_log(path, wire=True)


def test_every_topic_is_recorded_with_the_schema_foxglove_expects(recorded) -> None:
    path, result, contents = recorded
    assert path.name.startswith("rover-") and path.suffix == ".mcap"
    assert contents.closed_cleanly and not contents.problem
    assert contents.schemas == {
        topics.POSE: "foxglove.PoseInFrame",
        topics.REFERENCE: "foxglove.PoseInFrame",
        topics.TF: "foxglove.FrameTransform",
        topics.PATH: "foxglove.SceneUpdate",
        topics.LOG: "foxglove.Log",
        topics.CONTROL: "rover_driver.Control",
        topics.HEALTH: "rover_driver.LinkHealth",
        topics.CAN_RX: "rover_driver.CanFrame",
        topics.CAN_TX: "rover_driver.CanFrame",
    }
    periods = result.stats.periods
    counts = contents.counts
    assert counts[topics.CONTROL] == counts[topics.POSE] == counts[topics.TF] == periods
    assert counts[topics.REFERENCE] == result.tracking.samples == 200  # 4 s at 50 Hz
    assert counts[topics.PATH] == 1
    assert counts[topics.HEALTH] >= 4  # once a second
    # every pose frame pair and setpoint crossed the wire and is in the log
    assert counts[topics.CAN_RX] >= 2 * periods and counts[topics.CAN_TX] >= periods


def test_the_recorded_values_are_what_the_service_computed(recorded) -> None:
    _, result, contents = recorded
    trace = result.trace
    tracked = [row for row in contents.control if row.state == "TRACKING"]
    assert len(tracked) == len(trace.t)
    for row, k in zip(tracked, range(len(trace.t)), strict=True):
        assert row.x == trace.x[k] and row.y == trace.y[k]
        assert row.theta_d == trace.theta_d[k] and row.v == trace.v[k]
        assert row.omega == trace.omega[k]
    states = {row.state for row in contents.control}
    assert "TRACKING" in states and states <= {"WAITING_FOR_POSE", "TRACKING", "FINISHED"}
    texts = [text for _, _, text in contents.logs]
    assert "WAITING_FOR_POSE -> TRACKING: first pose at (0.000, 0.000)" in texts
    assert any(text.startswith("TRACKING -> FINISHED") for text in texts)


def test_the_metadata_holds_the_version_the_config_and_the_start_pose(recorded) -> None:
    _, _, contents = recorded
    run = contents.metadata[topics.METADATA_RUN]
    assert run["version"] and run["source"] == "<defaults>"
    config = json.loads(run["config"])
    assert config["service"]["rate_hz"] == 50.0 and config["controller"]["k3"] == 5.0
    start = contents.metadata[topics.METADATA_START]
    assert (float(start["x"]), float(start["y"]), float(start["theta"])) == (0.0, 0.0, 0.0)


def test_replay_with_the_recorded_config_reproduces_the_commands(recorded, capsys) -> None:
    path, _, _ = recorded
    assert main(["replay", str(path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["identical"] and result["differing_periods"] == 0
    assert result["max_abs_dv_mps"] <= 1e-9 and result["max_abs_domega_radps"] <= 1e-9
    assert result["tracked"] == 200


def test_replay_with_changed_gains_differs_and_says_so(recorded, capsys) -> None:
    path, _, _ = recorded
    assert main(["replay", str(path), "--set", "controller.k3=6"]) == 0
    out = capsys.readouterr().out
    assert "periods differ; max |Δv|" in out and "identical" not in out


def test_info_and_plot_of_a_recorded_run(recorded, capsys, tmp_path: Path) -> None:
    path, result, _ = recorded
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["closed_cleanly"] and info["failsafes"] == [] and info["rejected"] == {}
    assert info["ended"].startswith("TRACKING -> FINISHED: trajectory done at t = ")
    assert info["topics"][topics.CONTROL] == result.stats.periods
    assert info["tracking"]["samples"] == 200
    assert info["tracking"]["rms_error_m"] == pytest.approx(
        result.tracking.summary().rms_error_m, rel=1e-12
    )
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "file closed cleanly" in out and "ended: TRACKING -> FINISHED: trajectory done" in out
    plot = tmp_path / "run.png"
    assert main(["plot", str(path), "-o", str(plot)]) == 0
    assert plot.read_bytes().startswith(PNG_MAGIC)


def test_failsafes_are_in_the_log_and_in_info(tmp_path: Path, capsys) -> None:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=4",
            f'link.can.channel="recording-{next(_channels)}"',
            f'recording.directory="{tmp_path}"',
        ],
    )
    with build_stack(config) as stack:
        stack.node.pose_dropout = (1.0, 1.5)
        stack.service.run()
    assert main(["info", str(stack.log_path), "--json"]) == 0
    failsafes = json.loads(capsys.readouterr().out)["failsafes"]
    assert len(failsafes) == 1 and failsafes[0].startswith("TRACKING -> FAILSAFE: pose")


RUN_FOREVER = """
import sys
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
config = load_config(None, ["simulator.in_process=true", "trajectory.duration_s=600",
    'link.can.channel="killed"', 'recording.directory="{directory}"'])
with build_stack(config) as stack:
    print(stack.log_path, flush=True)
    stack.service.run()
"""


def test_a_killed_recorder_leaves_a_readable_file_missing_at_most_a_second(tmp_path: Path) -> None:
    script = RUN_FOREVER.replace("{directory}", str(tmp_path))
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        log_path = Path(process.stdout.readline().strip())
        time.sleep(3.5)  # about 350 periods at 100 Hz
        killed_at = time.time_ns()
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    contents = read_log(log_path)
    assert not contents.closed_cleanly
    assert contents.counts[topics.CONTROL] > 100
    last_control_ns = contents.control_ns[-1]
    assert (killed_at - last_control_ns) * 1e-9 < 1.0 + 0.3  # flushed once a second
    assert main(["info", str(log_path)]) == 0
    assert main(["replay", str(log_path)]) == 0


#: the pose filter, the observers and the mismatch monitor compare the poses with the
#: commands sent, which an open-loop playback never applies to the recorded rover: off in
#: both runs, so a pose gets the command its own numbers give
DEFAULT_CONTROLLER = ControllerParams()
_FROM_ITS_OWN_NUMBERS = (
    "controller.pose_filter_s=0",
    "controller.speed_observer_s=0",
    "controller.disturbance_observer_radps=0",
    "controller.response_monitor=false",
)


def _drive_fresh_service_from(original, tmp_path: Path, attempt: int):
    channel = f"to-bus-{next(_channels)}"
    config = load_config(
        None,
        [
            'link.can.interface="virtual"',
            f'link.can.channel="{channel}"',
            "service.rate_hz=100",
            "trajectory.duration_s=2.5",
            "service.pose_timeout_s=0.5",
            f'recording.directory="{tmp_path / f"fresh-{attempt}"}"',
            *_FROM_ITS_OWN_NUMBERS,
        ],
    )
    errors: list[BaseException] = []

    def play() -> None:
        try:
            play_can(original, interface="virtual", channel=channel)
        except BaseException as exc:  # surfaced by the caller
            errors.append(exc)

    with build_stack(config) as stack:
        stack.service.link.open()  # listening before the first frame is played
        player = threading.Thread(target=play)
        player.start()
        result = stack.service.run()
        player.join(timeout=30)
    assert not errors
    return result, read_log(stack.log_path)


def test_replaying_the_recorded_can_traffic_drives_a_fresh_service_the_same_way(
    tmp_path: Path,
) -> None:
    # record a 3 s lock-step run at 50 Hz, then play its received frames in real time onto
    # a fresh bus where a new service (100 Hz, no simulated rover) listens. It starts its
    # trajectory clock on the first pose it sees; a stall of this VM can make that the
    # second pose, so the run is repeated (at most 3 times) until it starts on the first.
    original_path, _ = _record_run(
        tmp_path / "original", "trajectory.duration_s=3", *_FROM_ITS_OWN_NUMBERS
    )
    original = read_log(original_path, wire=True)
    tracked = [row for row in original.control if row.state == "TRACKING"]
    for attempt in range(3):
        result, fresh = _drive_fresh_service_from(original, tmp_path, attempt)
        fresh_tracked = [row for row in fresh.control if row.state == "TRACKING"]
        if fresh_tracked and fresh_tracked[0].pose_t == tracked[0].pose_t:
            break
    else:
        pytest.fail("the fresh service never started on the first replayed pose")
    by_pose_time = {row.pose_t: row for row in tracked}
    matched = [
        (row, by_pose_time[row.pose_t]) for row in fresh_tracked if row.pose_t in by_pose_time
    ]
    assert result.tracking.samples > 100 and len(matched) > 0.9 * len(fresh_tracked)
    # the trajectory's clock is the fresh service's own (the local receive times of the
    # replayed poses), so it follows the recorded one within the playback's jitter; the
    # same pose gets the reference that many seconds along the same path (at most the
    # recorded reference speed times the clock difference apart) and nearly the same command
    # (the median: one stall of this shared VM delays a few poses by tens of ms)
    apart_s = sorted(abs(new.trajectory_t - old.trajectory_t) for new, old in matched)
    assert apart_s[len(apart_s) // 2] < 0.01, apart_s[-10:]
    reference_speed_mps = max(
        math.hypot(b.x_ref - a.x_ref, b.y_ref - a.y_ref) / (b.trajectory_t - a.trajectory_t)
        for a, b in itertools.pairwise(tracked)
    )
    for new, old in matched:
        apart_m = math.hypot(new.x_ref - old.x_ref, new.y_ref - old.y_ref)
        assert apart_m <= reference_speed_mps * abs(new.trajectory_t - old.trajectory_t) + 1e-3
    # a pose the playback delivered on time (measured at most 20 ms ago: the 100 Hz tick's
    # wait and the playback's jitter) gets nearly the same command; one a stall delayed is
    # propagated over its measured age with the fresh service's own commands, which this
    # open-loop playback never applied to the recorded rover, so it is left out
    on_time = [(new, old) for new, old in matched if (new.pose_age_s or 0.0) <= 0.02]
    assert len(on_time) > 0.5 * len(matched)  # (measured here: 88–95 %)
    # nearly: u = ṗd − k·(p − pd) moves with k times the differences in the reference's and
    # the propagated pose's times (pose ages, the 50 vs 100 Hz half-period lead): within
    # 0.1 m/s per unit of the outer gain k (0.1 m/s measured at k = 1)
    tolerance = 0.1 * DEFAULT_CONTROLLER.k1
    for new, old in on_time:
        assert new.v_desired == pytest.approx(old.v_desired, abs=tolerance)


def test_to_bus_from_the_command_line(recorded, capsys) -> None:
    path, _, _ = recorded
    argv = ["replay", str(path), "--to-bus", "--channel", "cli-to-bus", "--speed", "20"]
    assert main(argv) == 0
    assert "messages from" in capsys.readouterr().out


def test_replay_refuses_keys_it_does_not_use(recorded, capsys) -> None:
    path, _, _ = recorded
    assert main(["replay", str(path), "--set", "service.rate_hz=50"]) == 2
    assert "takes controller.* and vehicle.* keys" in capsys.readouterr().err


def test_to_bus_onto_a_bus_that_cannot_open_is_a_link_error(recorded, capsys) -> None:
    path, _, _ = recorded
    # a python-can-remote server that is not there (loopback, a port nothing listens on)
    argv = [
        "replay",
        str(path),
        "--to-bus",
        "--interface",
        "remote",
        "--channel",
        "ws://127.0.0.1:9/",
    ]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: cannot open CAN bus") and "Traceback" not in err


def test_to_bus_onto_an_interface_python_can_does_not_know_is_a_config_error(
    recorded, capsys
) -> None:
    path, _, _ = recorded
    argv = ["replay", str(path), "--to-bus", "--interface", "no-such-interface"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "interface 'no-such-interface' is not one python-can knows" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_export_writes_a_can_log_that_python_can_and_cantools_read(
    recorded, tmp_path: Path, suffix: str
) -> None:
    path, _, contents = recorded
    out = tmp_path / f"run{suffix}"
    assert main(["export", str(path), "--can", str(out)]) == 0
    frames = list(can.LogReader(str(out)))  # python-can's own reader
    assert len(frames) == contents.counts[topics.CAN_RX] + contents.counts[topics.CAN_TX] > 400
    if suffix != ".log":  # candump's format has no direction
        assert sum(1 for m in frames if m.is_rx) == contents.counts[topics.CAN_RX]
    assert all(b.timestamp >= a.timestamp for a, b in itertools.pairwise(frames))
    if suffix == ".log":  # cantools' own decoder on the candump log
        dbc = resources.files("rover_driver").joinpath("data/rover.dbc")
        with resources.as_file(dbc) as dbc_path, out.open("rb") as log_file:
            decoded = subprocess.run(
                [sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc_path)],
                stdin=log_file,
                capture_output=True,
                text=True,
                check=True,
                timeout=60,
            ).stdout
        assert "RoverPoseHeading(" in decoded and "DriverWheelSetpoint(" in decoded


def test_export_of_an_unknown_file_kind_is_a_usage_error(recorded, tmp_path, capsys) -> None:
    path, _, _ = recorded
    assert main(["export", str(path), "--can", str(tmp_path / "run.xyz")]) == 2
    assert "python-can cannot write this kind of file" in capsys.readouterr().err


def test_each_schema_is_written_once_and_every_channel_numbers_its_messages(recorded) -> None:
    from mcap.reader import make_reader  # noqa: PLC0415 - the mcap library's own reader

    path, _, _ = recorded
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schemas = [(s.name, s.encoding, s.data) for s in summary.schemas.values()]
        assert len(schemas) == len(set(schemas))  # /can/rx and /can/tx share one record
        sequences: dict[int, list[int]] = {}
        for _, channel, message in reader.iter_messages():
            sequences.setdefault(channel.id, []).append(message.sequence)
    assert all(seq == list(range(len(seq))) for seq in sequences.values())
    assert not summary.attachment_indexes


def test_a_plot_says_what_run_it_is_with_v_and_omega_on_their_own_axes(recorded) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from rover_driver.app.plotting import tracking_figure  # noqa: PLC0415
    from rover_driver.cli.logs import run_title  # noqa: PLC0415

    _, _, contents = recorded
    title = run_title(contents)
    started = contents.metadata[topics.METADATA_RUN]["started_utc"][:10]
    assert title.startswith("trajectory paper_aperiodic, full mode, link can, " + started)
    trace = contents.tracking_trace()
    fig = tracking_figure(trace, title, north_east=True, limits=(2.0, 3.0))
    try:
        path_ax, _, _, command_ax, omega_ax = fig.axes
        # a map (issue 27: north was on the horizontal axis, a mirrored map): east right
        assert (path_ax.get_xlabel(), path_ax.get_ylabel()) == ("east = y (m)", "north = x (m)")
        rover = next(line for line in path_ax.get_lines() if line.get_label() == "rover")
        assert list(rover.get_xdata()) == list(trace.y)
        assert list(rover.get_ydata()) == list(trace.x)
        assert (command_ax.get_ylabel(), omega_ax.get_ylabel()) == ("v (m/s)", "ω (rad/s)")
        assert fig._suptitle.get_text() == title

        def levels(ax) -> set[float]:  # the horizontal lines across the whole panel
            return {
                float(line.get_ydata()[0])
                for line in ax.get_lines()
                if list(line.get_xdata()) == [0, 1]  # axhline: axes coordinates across
            }

        assert {2.0, -2.0} <= levels(command_ax) and {3.0, -3.0} <= levels(omega_ax)
    finally:
        plt.close(fig)
