"""A command that needs an extra the install lacks says which, in one line, exit 1
(issue 27: the core install is the service's; figures, the live view and campaigns are
the [plot], [live] and [campaign] extras). A module set to None in ``sys.modules`` is one
``import`` refuses, as if it were not installed."""

import sys
from pathlib import Path

import pytest
from rover_driver.app.campaign import open_client
from rover_driver.cli import main
from rover_driver.errors import MissingExtraError
from rover_driver.extras import need

ROOT = Path(__file__).resolve().parents[2]


def test_need_names_the_extra_that_brings_a_missing_module(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingExtraError) as info:
        need("matplotlib", "plot", "a figure")
    assert str(info.value) == (
        "a figure needs matplotlib, which this install does not have: "
        "pip install 'rover-driver[plot]' (from a clone: pip install -e '.[plot]')"
    )
    assert info.value.exit_code == 1
    assert need("math", "plot", "anything").sqrt(4.0) == 2.0  # an installed one: imported


def test_a_figure_without_matplotlib_is_one_line_naming_plot(monkeypatch, tmp_path, capsys) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["simulate", "--duration", "1", "--plot", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: a figure needs matplotlib") and "'rover-driver[plot]'" in err
    assert "Traceback" not in err and not (tmp_path / "x.png").exists()


def test_the_demo_without_matplotlib_says_so_before_it_runs(monkeypatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["demo"]) == 1
    captured = capsys.readouterr()
    assert captured.err.startswith("error: the demo's figure needs matplotlib")
    assert captured.out == ""  # nothing ran


def test_live_without_foxglove_sdk_is_one_line_naming_live(monkeypatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)
    argv = ["run", str(ROOT / "configs" / "sim-can.toml"), "--quiet", "--live"]
    argv += ["--set", "service.clock=lockstep", "--set", "recording.enabled=false"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --live needs foxglove-sdk") and "'rover-driver[live]'" in err


def test_a_campaign_without_dask_is_one_line_naming_campaign(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "dask", None)
    with (
        pytest.raises(MissingExtraError, match=r"a campaign needs dask\[distributed\]"),
        open_client(None, 1),
    ):
        pass


def test_the_service_core_imports_none_of_the_extras() -> None:
    """What a rover installs: the command lines start without matplotlib, foxglove-sdk or
    Dask (a fresh interpreter: this one has them from other tests)."""
    import subprocess  # noqa: PLC0415

    code = (
        "import sys, rover_driver.cli, sim_bridge.cli, rover_driver.app.stack;"
        "print(sorted(m for m in ('matplotlib', 'foxglove', 'dask', 'distributed')"
        " if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert out.stdout.strip() == "[]"
