"""The whole CAN path in lock-step: controller → CAN link → virtual bus → simulated rover.

It must track the paper's aperiodic trajectory as well as the offline simulation does;
what differs is only the wire's quantisation (1 mm, 1e-4 rad, 0.01 rad/s).
"""

import itertools

import pytest
from rover_driver.app.simulation import SimulationSetup, simulate, simulate_over_link
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_link import CanLink
from rover_driver.tracking import summarize
from sim_bridge.can_node import CanSimNode
from sim_bridge.plant import PlantParams, SimulatedRover

_channels = itertools.count()


def _over_can(setup: SimulationSetup):
    params = CanLinkParams(interface="virtual", channel=f"closed-loop-{next(_channels)}")
    rover = SimulatedRover(PlantParams(max_wheel_speed_radps=300.0), setup.initial_pose)
    with CanLink(params) as link, CanSimNode(rover, params) as node:
        trace = simulate_over_link(setup, link, node)
        health = link.health()
    return trace, health


@pytest.mark.parametrize("mode", ["paper", "full"])
def test_closed_loop_over_virtual_can_tracks_like_the_offline_simulation(mode: str) -> None:
    setup = SimulationSetup(PaperAperiodic(), 20.0, 100.0, ControllerParams.for_mode(mode))
    over_can, health = _over_can(setup)
    offline = summarize(simulate(setup))
    summary = summarize(over_can)
    assert summary.samples == offline.samples == 2001
    assert health.poses_received == 2001 and health.frames_rejected == 0
    assert summary.rms_error_m == pytest.approx(offline.rms_error_m, rel=0.005)
    assert summary.max_error_m == pytest.approx(offline.max_error_m, abs=0.002)
    assert summary.final_error_m == pytest.approx(offline.final_error_m, abs=0.001)
    assert summary.max_abs_theta_d_rad == pytest.approx(offline.max_abs_theta_d_rad, abs=0.001)
    assert summary.max_abs_v_mps == pytest.approx(offline.max_abs_v_mps, abs=0.001)
