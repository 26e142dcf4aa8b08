"""The MAVLink path: closed-loop tracking through the simulated ArduPilot-like rover in
another process (UDP on 127.0.0.1, lock-step: one plant step per accepted setpoint),
against the offline simulation; and the lock-step loop's speed.
"""

from __future__ import annotations

import time

from rover_driver.app.simulation import SimulationSetup, simulate, simulate_over_link
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.tracking import summarize
from sim_bridge.process import mavlink_sim

from benchmarks.common import Row, report

RATE_HZ = 100.0
DURATION_S = 20.0
SIM_ARGS = (
    "--lockstep",
    str(1.0 / RATE_HZ),
    "--set",
    "simulator.mavlink.max_turn_rate_radps=10",
    "--set",
    "simulator.plant.max_wheel_speed_radps=300",
    "--set",
    "simulator.mavlink.ideal=true",  # against the offline (ideal) simulation
)


def run() -> list[Row]:
    setup = SimulationSetup(PaperAperiodic(), DURATION_S, RATE_HZ, ControllerParams(mode="full"))
    with mavlink_sim(None, *SIM_ARGS) as sim:
        params = MavlinkLinkParams(connect=f"udpin:127.0.0.1:{sim.port}", set_guided=True, arm=True)
        with MavlinkLink(params) as link:
            start = time.perf_counter()
            over = summarize(simulate_over_link(setup, link, None, timeout_s=5.0))
            wall_s = time.perf_counter() - start
    offline = summarize(simulate(setup))
    label = f"aperiodic full, {RATE_HZ:g} Hz"
    rows = []
    for key in ("rms_error_m", "max_error_m", "final_error_m"):
        rows.append(Row("mavlink_loop", f"{label}: {key}, offline", offline.as_dict()[key], "m"))
        rows.append(Row("mavlink_loop", f"{label}: {key}, over MAVLink", over.as_dict()[key], "m"))
    rows.append(
        Row("mavlink_loop", f"{label}: lock-step speed", DURATION_S / wall_s, "× real time")
    )
    rows.append(
        Row("mavlink_loop", f"{label}: lock-step period", wall_s / over.samples * 1e6, "µs")
    )
    return rows


if __name__ == "__main__":
    report(run(), "mavlink_loop")
