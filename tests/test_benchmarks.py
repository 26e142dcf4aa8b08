"""Every benchmark runs (in a quick mode where it has one) and prints a table of figures.

Nothing here asserts a time: the figures are for the closing notes and the docs."""

import pytest
from benchmarks import (
    batch,
    campaign_scaling,
    can_processes,
    controller_step,
    identify,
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
    identify,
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


def test_a_fragment_identify_wrote_tracks_as_the_true_parameters_do_and_beats_the_defaults():
    """Issue 25, closed loop: the lagging rover of ``benchmarks.identify`` (0.1 s dead time
    and a 0.2 s lag per wheel the config does not mention) tracks with the fragment that
    ``identify`` wrote within 1.2× of the fragment the true parameters give, and at least
    2× better than with the config's defaults."""
    (cell,) = identify.measure(identify.QUICK)
    assert cell["identified_m"] <= 1.2 * cell["true_m"]
    assert cell["defaults_m"] >= 2.0 * cell["identified_m"]
