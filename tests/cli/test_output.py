"""What the commands print: progress bars that keep out of the logs' way, help with defaults,
versions, paths of what a run wrote."""

import io
import json
import logging
from pathlib import Path

import pytest
from rover_driver import __version__
from rover_driver.cli import main
from rover_driver.cli.output import ProgressBar
from sim_bridge.cli import main as sim_bridge


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_progress_bar_stays_silent_when_stderr_is_not_a_terminal() -> None:
    stream = io.StringIO()
    bar = ProgressBar(stream)
    bar.fraction(0.5, "half")
    bar.finish()
    assert stream.getvalue() == ""


def test_a_log_line_during_progress_gets_its_own_line(monkeypatch) -> None:
    stream = Terminal()
    monkeypatch.setattr("sys.stderr", stream)
    root = logging.getLogger()
    monkeypatch.setattr(root, "handlers", [logging.StreamHandler(stream)])  # as setup_logging
    bar = ProgressBar(stream)
    bar.fraction(0.5, "reading")
    logging.getLogger("rover_driver").warning("a warning while the bar is up")
    bar.fraction(1.0, "reading")
    bar.finish()
    text = stream.getvalue()
    assert "reading" in text and " 50 %" in text and "100 %" in text
    # the warning stands on a line of its own, not glued to the bar
    lines = text.replace("\r", "\n").splitlines()
    assert "a warning while the bar is up" in lines


def test_help_shows_each_options_default(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    # --limits says its default in its own words, once (not again as "(default: none)")
    assert "none: the paper's ideal unicycle (default)" in text
    assert "(default: none)" not in text


def test_sim_bridge_has_a_version(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        sim_bridge(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"sim-bridge {__version__}"


def test_demo_json_names_the_figure_and_the_log(tmp_path: Path, capsys) -> None:
    assert main(["demo", "--json", "--output-dir", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert Path(result["figure_path"]).is_file() and Path(result["log_path"]).is_file()
