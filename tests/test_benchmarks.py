"""Every benchmark runs (in a quick mode where it has one) and prints a table of figures.

Nothing here asserts a time: the figures are for the closing notes and the README."""

import pytest
from benchmarks import (
    batch,
    can_loop,
    controller_step,
    mavlink_loop,
    paper_cases,
    recording,
    service_loop,
    soak,
    tracking_vs_rate,
)
from benchmarks.common import format_table

QUICK = {controller_step: True, recording: True, soak: True, batch: True, service_loop: True}


@pytest.mark.parametrize(
    "module",
    [
        controller_step,
        tracking_vs_rate,
        paper_cases,
        can_loop,
        mavlink_loop,
        recording,
        soak,
        batch,
        service_loop,
    ],
    ids=lambda m: m.__name__.rsplit(".", 1)[-1],
)
def test_the_benchmark_runs_and_reports_named_figures(module) -> None:
    rows = module.run(quick=True) if module in QUICK else module.run()
    assert rows and all(row.measures and row.unit for row in rows)
    assert all(isinstance(row.value, int | float) for row in rows)
    assert module.__name__.rsplit(".", 1)[-1].split("_")[0] in format_table(rows)
