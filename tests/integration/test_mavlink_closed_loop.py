"""The whole MAVLink path: controller → MAVLink link → UDP on 127.0.0.1 → the simulated
ArduPilot-like rover in another process (lock-step, the ideal vehicle: the comparison is
with the offline simulation's ideal unicycle), tracking the paper's aperiodic case."""

from pathlib import Path

import pytest
from rover_driver.app.simulation import SimulationSetup, simulate, simulate_over_link
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.tracking import summarize
from sim_bridge.process import mavlink_sim

SIM_ARGS = (
    "--lockstep",
    "0.01",
    "--set",
    "simulator.mavlink.max_turn_rate_radps=10",
    "--set",
    "simulator.plant.max_wheel_speed_radps=300",
    "--set",
    "simulator.mavlink.ideal=true",
)


def test_closed_loop_over_mavlink_tracks_like_the_offline_simulation(tmp_path: Path) -> None:
    setup = SimulationSetup(PaperAperiodic(), 20.0, 100.0, ControllerParams(mode="full"))
    with mavlink_sim(tmp_path / "sim.log", *SIM_ARGS) as sim:
        params = MavlinkLinkParams(
            connect=f"udpin:127.0.0.1:{sim.port}", set_guided=True, arm=True, connect_timeout_s=10
        )
        with MavlinkLink(params) as link:
            summary = summarize(simulate_over_link(setup, link, None, timeout_s=5.0))
            health = link.health()
    offline = summarize(simulate(setup))
    assert summary.samples == 2001 and health.frames_rejected == 0
    # MAVLink carries float32: the loops agree to well under a millimetre
    assert summary.rms_error_m == pytest.approx(offline.rms_error_m, rel=1e-3)
    assert summary.max_error_m == pytest.approx(offline.max_error_m, abs=1e-3)
    assert summary.final_error_m == pytest.approx(offline.final_error_m, abs=5e-4)
    # (the default's heading observer differentiates the float32 heading: v moves by ~1 mm/s)
    assert summary.max_abs_v_mps == pytest.approx(offline.max_abs_v_mps, abs=2.5e-3)
