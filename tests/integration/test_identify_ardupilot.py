"""``rover-driver identify`` on the simulated ArduPilot Rover over MAVLink, in real time:
the excitation runs under every rule of ``run`` and leaves the vehicle stopped, in HOLD and
disarmed (``on_finish = "disarm"``); the speed loop it measures is the simulated one's.
All traffic on 127.0.0.1; the simulated vehicle is bounded by the fixture."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rover_driver.cli import main
from rover_driver.links.mavlink_adapter import ROVER_MODES
from rover_driver.types import Pose2D
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.process import free_udp_port
from sim_bridge.runner import RealTimeRunner

ROOT = Path(__file__).resolve().parents[2]
SIM_MAVLINK = ROOT / "configs" / "sim-mavlink.toml"


@pytest.fixture
def vehicle():
    """An in-process simulated ArduPilot on udpout:127.0.0.1:PORT, booted, in real time."""
    port = free_udp_port()
    sim = MavlinkSimVehicle(
        SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
        f"udpout:127.0.0.1:{port}",
        MavlinkVehicleParams(boot_time_s=0.0),
    )
    sim.open()
    runner = RealTimeRunner(sim, step_s=0.002)
    runner.start()
    yield sim, port
    runner.stop()
    sim.close()


def test_identify_on_the_simulated_ardupilot_ends_stopped_in_hold_and_disarmed(
    vehicle, tmp_path, capsys
) -> None:
    sim, port = vehicle
    fragment = tmp_path / "rover.toml"
    argv = ["identify", "--config", str(SIM_MAVLINK), "--quiet", "--json", "-o", str(fragment)]
    for item in (
        f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
        "link.mavlink.arm_retry_s=0.5",
        'link.mavlink.on_finish="disarm"',
        "identify.step_s=1.2",
        "identify.rest_s=0.8",
        "identify.chirp_s=3",
    ):
        argv += ["--set", item]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (sim.mode, sim.armed) == (ROVER_MODES["HOLD"], False)
    _, v, omega = sim.reported_motion()
    assert (abs(v), abs(omega)) < (0.01, 0.01)
    # its speed loop: ATC_ACCEL_MAX 1 m/s², gain 1.02, lag 0.14 s (sim_bridge defaults)
    speed = result["speed"]["model"]
    assert speed["accel"] == pytest.approx(1.0, rel=0.1)
    assert speed["gain"] == pytest.approx(1.02, rel=0.1)
    assert speed["time_constant_s"] == pytest.approx(0.14, rel=0.25)
    assert fragment.read_text().count("max_accel_mps2 = ") == 1
    # MAVLink reports no wheel speeds: the body's two channels only
    assert {"speed", "turn"} <= set(result) and "left wheel" not in result
