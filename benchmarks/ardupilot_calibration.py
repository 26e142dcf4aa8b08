"""The simulated ArduPilot against the real one: each recorded GUIDED setpoint sequence of
ArduPilot Rover 4.8 (skid-steer SITL, ``tests/data/ardupilot-rover-skid/``, copied from
``../shared/data/ardupilot-rover-skid/``) replayed into ``sim-bridge mavlink``'s vehicle
with its default (calibrated) settings; per sequence the RMS difference of the reported
speed, turn rate and position against the real autopilot's, each signal also as a share
of its recorded range. A signal the sequence does not command (the turn rate of a speed
step, the speed of a turn in place) is only sensor noise there: its share is printed in
brackets and is not part of the 3 % goal.

``python -m benchmarks.ardupilot_calibration [--ideal]`` (``--ideal``: today's instant
vehicle, for comparison).
"""

from __future__ import annotations

import sys
from pathlib import Path

from sim_bridge.calibration import compare, exercised, load_sequence, replay
from sim_bridge.config import MavlinkVehicleParams

from benchmarks.common import Row, report

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "ardupilot-rover-skid"


def run(ideal: bool = False) -> list[Row]:
    params = MavlinkVehicleParams(ideal=ideal)
    rows: list[Row] = []
    print(
        f"{'sequence':22s} {'speed RMS':>10s} {'of range':>9s} {'turn RMS':>10s} "
        f"{'of range':>9s} {'position RMS':>13s}"
    )
    for path in sorted(DATA.glob("seq_*.csv")):
        sequence = load_sequence(path)
        result = compare(sequence, replay(sequence, params))
        speed_used, turn_used = exercised(sequence)

        def share(value: float, used: bool) -> str:
            text = f"{100 * value:.1f} %"
            return text if used else f"({text})"

        print(
            f"{result.sequence:22s} {result.speed_rms_mps:8.4f} m/s "
            f"{share(result.speed_share, speed_used):>9s} {result.turn_rms_radps:6.4f} rad/s "
            f"{share(result.turn_share, turn_used):>9s} {result.position_rms_m:11.3f} m"
        )
        name = result.sequence
        if speed_used:
            rows.append(
                Row(
                    "ardupilot_calibration",
                    f"{name}: speed RMS / range",
                    100 * result.speed_share,
                    "%",
                )
            )
        if turn_used:
            rows.append(
                Row(
                    "ardupilot_calibration",
                    f"{name}: turn rate RMS / range",
                    100 * result.turn_share,
                    "%",
                )
            )
        rows.append(
            Row("ardupilot_calibration", f"{name}: position RMS", result.position_rms_m, "m")
        )
    return rows


if __name__ == "__main__":
    report(run(ideal="--ideal" in sys.argv[1:]), "ardupilot_calibration")
