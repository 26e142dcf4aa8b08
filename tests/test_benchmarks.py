"""Every benchmark runs (in a quick mode where it has one) and prints a table of figures.

Nothing here asserts a time: the figures are for the closing notes and the docs."""

import pytest
from benchmarks import (
    batch,
    campaign_scaling,
    can_processes,
    controller_step,
    link_combinations,
    live_view,
    odrive_loop,
    recording,
    service_loop,
    soak,
)
from benchmarks.__main__ import BENCHMARKS
from benchmarks.common import format_table

#: benchmarks with a quick mode (the others are quick already)
QUICK = {
    controller_step,
    recording,
    soak,
    batch,
    service_loop,
    live_view,
    can_processes,
    odrive_loop,
    link_combinations,
    campaign_scaling,
}


@pytest.mark.parametrize(
    "module",
    BENCHMARKS,
    ids=lambda m: m.__name__.rsplit(".", 1)[-1],
)
def test_the_benchmark_runs_and_reports_named_figures(module) -> None:
    rows = module.run(quick=True) if module in QUICK else module.run()
    assert rows and all(row.measures and row.unit for row in rows)
    assert all(isinstance(row.value, int | float) for row in rows)
    assert module.__name__.rsplit(".", 1)[-1].split("_")[0] in format_table(rows)
