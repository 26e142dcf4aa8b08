"""Run every benchmark and print one table (``python -m benchmarks``)."""

from __future__ import annotations

import time

from benchmarks import (
    ardupilot_calibration,
    ardupilot_closed_loop,
    batch,
    campaign_scaling,
    can_loop,
    can_processes,
    controller_step,
    envelope,
    identify,
    link_combinations,
    live_view,
    mavlink_loop,
    odrive_loop,
    paper_cases,
    recording,
    service_loop,
    soak,
    tracking_suite,
    tracking_vs_rate,
)
from benchmarks.common import Row, report

#: the literal list of benchmarks, in the order they print
BENCHMARKS = (
    controller_step,
    tracking_vs_rate,
    paper_cases,
    tracking_suite,
    envelope,
    can_loop,
    can_processes,
    odrive_loop,
    link_combinations,
    mavlink_loop,
    recording,
    service_loop,
    soak,
    batch,
    campaign_scaling,
    ardupilot_calibration,
    ardupilot_closed_loop,
    identify,
    live_view,
)


def main() -> None:
    rows: list[Row] = []
    for module in BENCHMARKS:
        start = time.perf_counter()
        rows += module.run()
        name = module.__name__.rsplit(".", 1)[-1]
        rows.append(Row(name, "wall time of this benchmark", time.perf_counter() - start, "s"))
    report(rows, "latest")


if __name__ == "__main__":
    main()
