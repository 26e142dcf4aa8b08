"""``rover-driver simulate`` and ``rover-driver demo`` from the command line."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rover_driver.cli import main

REQUIRED_KEYS = {
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "final_heading_error_rad",
    "max_abs_theta_d_rad",
    "max_abs_v_mps",
    "max_abs_omega_radps",
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run_json(capsys, *argv: str) -> dict:
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_summary_of_the_papers_aperiodic_case(capsys) -> None:
    summary = _run_json(
        capsys,
        "--trajectory",
        "paper_aperiodic",
        "--mode",
        "paper",
        "--rate",
        "1000",
        "--duration",
        "20",
    )
    assert summary.keys() >= REQUIRED_KEYS
    # regression figures of this exact run (see CHANGELOG 0.1.0 / the closing note)
    assert summary["max_error_m"] == pytest.approx(1.0063, abs=1e-3)  # the 1 m start offset
    assert summary["final_error_m"] == pytest.approx(0.0026, abs=2e-4)  # ≈ e^{−0.3·20} m
    assert summary["rms_error_m"] == pytest.approx(0.2903, abs=1e-3)
    assert summary["max_abs_theta_d_rad"] == pytest.approx(0.9167, abs=1e-3)
    assert summary["max_abs_v_mps"] == pytest.approx(1.6406, abs=1e-3)
    assert abs(summary["final_heading_error_rad"]) < 1e-3
    assert summary["samples"] == 20001


def test_full_mode_on_the_periodic_case_keeps_omega_bounded(capsys) -> None:
    paper = _run_json(capsys, "--trajectory", "paper_periodic", "--mode", "paper", "--rate", "100")
    full = _run_json(capsys, "--trajectory", "paper_periodic", "--mode", "full", "--rate", "100")
    assert paper["max_abs_omega_radps"] > 10 * full["max_abs_omega_radps"]
    assert full["max_abs_omega_radps"] < 10.0
    assert full["final_error_m"] < 0.05


def test_vehicle_limits_bound_the_commands(capsys) -> None:
    summary = _run_json(
        capsys,
        "--trajectory",
        "paper_periodic",
        "--limits",
        "vehicle",
        "--set",
        "vehicle.max_speed_mps=2.0",
        "--set",
        "vehicle.max_yaw_rate_radps=1.0",
    )
    assert summary["max_abs_v_mps"] <= 2.0
    assert summary["max_abs_omega_radps"] <= 1.0


def test_human_summary_and_plot(capsys, tmp_path: Path) -> None:
    plot = tmp_path / "figs" / "circle.png"
    assert main(["simulate", "--trajectory", "circle", "--duration", "5", "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "trajectory circle, mode full, 5 s at 100 Hz" in out
    assert "RMS position error" in out and "max |ω|" in out
    assert plot.read_bytes().startswith(PNG_MAGIC)
    assert plot.stat().st_size > 20_000


def test_flags_override_the_config_file(capsys, tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[trajectory]\nname = 'line'\nduration_s = 3.0\n[service]\nrate_hz = 20\n")
    assert main(["simulate", "--config", str(config), "--duration", "2"]) == 0
    assert "trajectory line, mode full, 2 s at 20 Hz" in capsys.readouterr().out


def test_a_bad_config_prints_an_error_and_exits_non_zero(capsys, tmp_path: Path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[controller]\nk1 = -1\n")
    assert main(["simulate", "--config", str(config)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "k1 = -1" in err
    assert "Traceback" not in err


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[controller]\nk1 = -1\n")
    with pytest.raises(Exception, match="k1 = -1"):
        main(["--debug", "simulate", "--config", str(config)])


def test_an_unwritable_plot_path_is_a_clean_error(capsys, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["simulate", "--duration", "1", "--plot", str(blocker / "x.png")]) == 1
    assert "cannot write plot" in capsys.readouterr().err


def test_demo_prints_the_summary_and_writes_the_figure(capsys, tmp_path: Path) -> None:
    assert main(["demo", "--output-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "the paper's aperiodic trajectory, simulated rover on virtual CAN" in out
    assert "final position error" in out and "0 overruns, 0 failsafes" in out
    figures = list(tmp_path.glob("*.png"))
    assert len(figures) == 1 and figures[0].read_bytes().startswith(PNG_MAGIC)
    # the figure and the log share one stem (the log's timestamp)
    assert [p.stem for p in tmp_path.glob("*.mcap")] == [figures[0].stem]


def test_demo_live_runs_at_wall_clock_speed(monkeypatch, tmp_path: Path) -> None:
    """A lock-step demo is over in about a second: with --live there would be nothing to
    watch, so --live implies --realtime (the config the demo builds says which clock)."""
    import rover_driver.cli.demo as demo_cli  # noqa: PLC0415 - the module under test

    seen: list[str] = []

    def stop_at_the_config(path, overrides):
        seen.extend(overrides)
        raise SystemExit(0)

    monkeypatch.setattr(demo_cli, "load_config", stop_at_the_config)
    with pytest.raises(SystemExit):
        main(["demo", "--live", "--output-dir", str(tmp_path)])
    assert "service.clock=realtime" in seen
    seen.clear()
    with pytest.raises(SystemExit):
        main(["demo", "--output-dir", str(tmp_path)])
    assert "service.clock=realtime" not in seen


def test_the_installed_command_runs_from_any_directory(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run(
        [sys.executable, "-m", "rover_driver", "simulate", "--duration", "2", "--json"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout).keys() >= REQUIRED_KEYS


def test_every_subcommand_has_help(capsys) -> None:
    for command in ("run", "check-config", "demo", "simulate", "link-check"):
        with pytest.raises(SystemExit) as info:
            main([command, "--help"])
        assert info.value.code == 0
        assert "usage: rover-driver " + command in capsys.readouterr().out
