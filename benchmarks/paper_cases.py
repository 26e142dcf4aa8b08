"""The paper's two section 5 cases in both heading modes: the simulate summary of each.

20 s at 1 kHz from [0 0 0] with the paper's gains, no vehicle limits (the paper's plant).
"""

from __future__ import annotations

from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic, PaperPeriodic
from rover_driver.tracking import summarize

from benchmarks.common import Row, report

UNITS = {
    "rms_error_m": "m",
    "max_error_m": "m",
    "final_error_m": "m",
    "final_heading_error_rad": "rad",
    "max_abs_theta_d_rad": "rad",
    "max_abs_v_mps": "m/s",
    "max_abs_omega_radps": "rad/s",
}


def run() -> list[Row]:
    rows = []
    for name, trajectory in (("aperiodic", PaperAperiodic()), ("periodic", PaperPeriodic())):
        for mode in ("paper", "full"):
            setup = SimulationSetup(trajectory, 20.0, 1000.0, ControllerParams.for_mode(mode))
            summary = summarize(simulate(setup)).as_dict()
            for key, unit in UNITS.items():
                rows.append(Row("paper_cases", f"{name}, {mode}: {key}", summary[key], unit))
    return rows


if __name__ == "__main__":
    report(run(), "paper_cases")
