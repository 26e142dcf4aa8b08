"""``report --plot``: one bar per log with the log named readably (its run's start), and
the failsafes counted on whole ticks (issue 27: fractional ticks, tiny rotated names)."""

import math

import matplotlib.pyplot as plt
from rover_driver.cli.report import _plot, _short_name


def test_a_log_is_named_by_its_run_s_start() -> None:
    assert _short_name("rover-20261223T213845.278595Z.mcap") == "2026-12-23 21:38:45"
    assert _short_name("field-test.mcap") == "field-test.mcap"


def test_the_plot_names_each_log_and_counts_failsafes_in_whole_ticks(monkeypatch, tmp_path) -> None:
    seen: list = []
    real = plt.Figure.savefig

    def keep(fig, *args, **kwargs):
        left, right = fig.axes[0], fig.axes[1]
        seen.append(([t.get_text() for t in left.get_yticklabels()], list(right.get_xticks())))
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", keep)
    rows = [
        {"log": "logs/rover-20261223T213845.278595Z.mcap", "rms_error_m": 0.1, "failsafes": 1},
        {"log": "logs/old.mcap", "rms_error_m": math.nan, "failsafes": 0},
    ]
    _plot(tmp_path / "report.png", rows)
    ((labels, ticks),) = seen
    assert labels == ["2026-12-23 21:38:45", "old.mcap"]
    assert ticks and all(float(t).is_integer() for t in ticks)
    assert (tmp_path / "report.png").stat().st_size > 0
