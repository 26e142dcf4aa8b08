"""CAN across processes without SocketCAN: ``sim-bridge can --serve-remote`` (and
``sim-bridge odrive --serve-remote``) serves the simulated rover's bus with
python-can-remote on 127.0.0.1, and ``rover-driver run``, python-can and cantools join it
from other processes (interface ``remote``). Every process
here is bounded (``--duration``, a run's trajectory) and stopped by the test."""

import json
import math
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import can
import cantools
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.simulation import simulate
from rover_driver.cli.simulate import setup_from_config
from rover_driver.tracking import summarize
from sim_bridge.process import can_sim, free_udp_port

ROOT = Path(__file__).resolve().parents[2]
CONFIG = str(ROOT / "configs" / "can-remote.toml")
ODRIVE = str(ROOT / "configs" / "sim-odrive.toml")
SPLIT = str(ROOT / "configs" / "sim-mavlink-pose-odrive.toml")
RUN_S = 4.0
#: the paper's aperiodic reference against a rover that stays at the origin, for 4 s
STANDING_STILL_RMS_M = 3.66


def _run(tmp_path: Path, *overrides: str, config: str = CONFIG) -> subprocess.Popen[str]:
    # a pose may be 0.5 s old before it is a failsafe: this shared VM stalls a process for
    # 0.1–0.3 s now and then, which would otherwise be a (correct) failsafe mid-comparison
    sets = [
        f"trajectory.duration_s={RUN_S}",
        f'recording.directory="{tmp_path}"',
        "service.pose_timeout_s=0.5",
        *overrides,
    ]
    argv = [sys.executable, "-m", "rover_driver", "run", "--config", config, "--quiet", "--json"]
    for item in sets:
        argv += ["--set", item]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _result(process: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, dict, str]:
    out, err = process.communicate(timeout=timeout_s)
    return process.returncode, json.loads(out), err


def _offline_rms_m(config: str) -> float:
    """The RMS error of ``config``'s first RUN_S seconds in the offline simulation: exact
    poses every period, no bus (the in-process runs track within 0.5 % of it)."""
    loaded = load_config(config, [f"trajectory.duration_s={RUN_S}"])
    return summarize(simulate(setup_from_config(loaded, vehicle_limits=True))).rms_error_m


def test_the_driver_tracks_the_rover_of_another_process_as_it_does_in_one(tmp_path) -> None:
    with can_sim(tmp_path / "sim.log", "--config", CONFIG) as sim:
        code, apart, err = _result(_run(tmp_path, f'link.can.channel="{sim.url}"'))
    assert code == 0, err
    assert apart["exit_reason"] == "finished" and apart["failsafes"] == 0
    # two WebSocket hops cost tenths of a millisecond: the run tracks as the offline
    # simulation does — in real time on a shared machine (measured: within 2 % when quiet,
    # 16 % under load) — far better than a rover that stood still (RMS 3.66 m over these
    # 4 s); no pose was stale while tracking (that is a failsafe, excluded above; the run's
    # max pose age also counts the periods after the end, where this VM's stalls reached
    # 0.24 s)
    assert apart["rms_error_m"] == pytest.approx(_offline_rms_m(CONFIG), rel=0.3)
    assert apart["rms_error_m"] < STANDING_STILL_RMS_M / 2
    assert apart["samples"] >= 0.95 * RUN_S * 100


def test_python_can_and_cantools_read_the_rovers_frames_from_another_process(tmp_path) -> None:
    start = ["--set", "simulator.initial_x_m=1.5", "--set", "simulator.initial_y_m=-2.0"]
    dbc = resources.files("rover_driver").joinpath("data/rover.dbc").read_text("utf-8")
    database = cantools.database.load_string(dbc, database_format="dbc")
    position = database.get_message_by_name("RoverPosePosition")
    with can_sim(tmp_path / "sim.log", "--config", CONFIG, *start) as sim:
        bus = can.Bus(interface="remote", channel=sim.url)
        try:
            frames = []
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                msg = bus.recv(timeout=0.1)
                if msg is not None and msg.arbitration_id == position.frame_id:
                    frames.append(position.decode(msg.data))
        finally:
            bus.shutdown()
    # 100 Hz of pose for a second (the WebSocket may bunch them, not lose them)
    assert 80 <= len(frames) <= 110
    # where the rover stands, within the config's pose noise (σ = 2 mm)
    assert (frames[-1]["X"], frames[-1]["Y"]) == pytest.approx((1.5, -2.0), abs=0.01)


def test_a_served_bus_that_goes_away_ends_the_run_in_failsafe_without_a_traceback(
    tmp_path,
) -> None:
    with can_sim(tmp_path / "sim.log", "--config", CONFIG) as sim:
        run = _run(tmp_path, f'link.can.channel="{sim.url}"', "service.resume_timeout_s=1.0")
        time.sleep(2.5)
        sim.process.kill()  # the rover and its server vanish mid-run
        code, result, err = _result(run)
    assert code == 4 and result["exit_reason"] == "failsafe_stop"
    assert result["failsafes"] == 1 and math.isfinite(result["rms_error_m"])
    assert "link unhealthy: bus error" in err
    assert "Traceback" not in err and "Exception ignored" not in err


def test_the_driver_tracks_odrive_axes_of_another_process_as_it_does_in_one(tmp_path) -> None:
    apart_sets = ["simulator.in_process=false", 'link.odrive.interface="remote"']
    with can_sim(tmp_path / "sim.log", "--config", ODRIVE, kind="odrive") as sim:
        run = _run(tmp_path, *apart_sets, f'link.odrive.channel="{sim.url}"', config=ODRIVE)
        code, apart, err = _result(run)
    assert code == 0, err
    assert apart["exit_reason"] == "finished" and apart["failsafes"] == 0
    assert apart["rms_error_m"] == pytest.approx(_offline_rms_m(ODRIVE), rel=0.3)
    assert apart["rms_error_m"] < STANDING_STILL_RMS_M / 2
    # the driver left both axes IDLE (zero velocity first), as the simulated ODrive reports
    assert "axes left IDLE, right IDLE" in (tmp_path / "sim.log").read_text()


def test_the_pose_over_mavlink_and_the_odrive_axes_of_another_process(tmp_path) -> None:
    # one sim-bridge process plays the whole split rover: its ODrive axes on the served
    # bus, its ArduPilot-like pose stream sent over UDP to the driver's port
    port = free_udp_port()
    connect = f'link.mavlink.connect="udpin:127.0.0.1:{port}"'
    sim_args = ["--config", SPLIT, "--set", connect]
    with can_sim(tmp_path / "sim.log", *sim_args, kind="odrive") as sim:
        apart_sets = [
            connect,
            "simulator.in_process=false",
            'link.odrive.interface="remote"',
            f'link.odrive.channel="{sim.url}"',
        ]
        code, apart, err = _result(_run(tmp_path, *apart_sets, config=SPLIT))
    assert code == 0, err
    assert apart["exit_reason"] == "finished" and apart["failsafes"] == 0
    assert apart["rms_error_m"] == pytest.approx(_offline_rms_m(SPLIT), rel=0.3)
    summary = (tmp_path / "sim.log").read_text()
    assert "axes left IDLE, right IDLE" in summary
    assert "pose vehicle: 0 bad messages, 0 setpoints ignored" in summary
