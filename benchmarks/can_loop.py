"""The CAN path: closed-loop tracking over the virtual bus against the offline simulation,
the lock-step loop's speed, and the codec's cost per frame.

The closed loop is the paper's aperiodic case for 20 s at 100 Hz, controller → CAN link →
python-can ``virtual`` bus → simulated rover's CAN node, in lock-step (each period waits
for the pose and the setpoint to cross the bus, two thread hand-offs).
"""

from __future__ import annotations

import statistics
import time

from rover_driver.app.simulation import SimulationSetup, simulate, simulate_over_link
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_codec import FrameKind, RoverCanCodec
from rover_driver.links.can_link import CanLink
from rover_driver.tracking import summarize
from sim_bridge.can_node import CanSimNode
from sim_bridge.plant import PlantParams, SimulatedRover

from benchmarks.common import Row, report

RATE_HZ = 100.0
DURATION_S = 20.0


def _closed_loop_rows(mode: str) -> list[Row]:
    setup = SimulationSetup(PaperAperiodic(), DURATION_S, RATE_HZ, ControllerParams.for_mode(mode))
    params = CanLinkParams(interface="virtual", channel=f"bench-{mode}")
    rover = SimulatedRover(PlantParams(max_wheel_speed_radps=300.0))
    with CanLink(params) as link, CanSimNode(rover, params) as node:
        start = time.perf_counter()
        over_can = summarize(simulate_over_link(setup, link, node))
        wall_s = time.perf_counter() - start
    offline = summarize(simulate(setup))
    label = f"aperiodic {mode}, {RATE_HZ:g} Hz"
    rows = []
    for key, unit in (("rms_error_m", "m"), ("max_error_m", "m"), ("final_error_m", "m")):
        rows.append(Row("can_loop", f"{label}: {key}, offline", offline.as_dict()[key], unit))
        rows.append(
            Row("can_loop", f"{label}: {key}, over virtual CAN", over_can.as_dict()[key], unit)
        )
    rows.append(Row("can_loop", f"{label}: lock-step speed", DURATION_S / wall_s, "× real time"))
    rows.append(
        Row("can_loop", f"{label}: lock-step period", wall_s / over_can.samples * 1e6, "µs")
    )
    return rows


def _codec_rows() -> list[Row]:
    codec = RoverCanCodec()
    frame = codec.encode(FrameKind.WHEEL_SETPOINT, {"Left": 1.0, "Right": 2.0}, 0)
    encode_us, decode_us = [], []
    for k in range(5000):
        start = time.perf_counter_ns()
        codec.encode(FrameKind.WHEEL_SETPOINT, {"Left": 1.0, "Right": -2.0}, k)
        middle = time.perf_counter_ns()
        codec.decode(frame)
        encode_us.append((middle - start) / 1000.0)
        decode_us.append((time.perf_counter_ns() - middle) / 1000.0)
    return [
        Row("can_loop", "codec encode incl. CRC, median", statistics.median(encode_us), "µs"),
        Row(
            "can_loop",
            "codec decode incl. CRC and range checks, median",
            statistics.median(decode_us),
            "µs",
        ),
    ]


def run() -> list[Row]:
    return _closed_loop_rows("paper") + _closed_loop_rows("full") + _codec_rows()


if __name__ == "__main__":
    report(run(), "can_loop")
