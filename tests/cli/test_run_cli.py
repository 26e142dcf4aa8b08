"""``rover-driver run`` and ``check-config``: exit codes, messages, nothing sent on errors."""

import json
import time
from pathlib import Path

import pytest
import rover_driver.app.stack
from rover_driver.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_link(monkeypatch):
    """Fails the test if anything tries to build a link (and so talk to a vehicle)."""

    def refuse(*args, **kwargs):
        raise AssertionError("a link was built although the config is bad")

    monkeypatch.setattr(rover_driver.app.stack, "make_link", refuse)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[controller]\ngain = 1\n", "[controller] unknown key 'gain'"),
        (
            "[vehicle]\nmax_speed_mps = 'fast'\n",
            "[vehicle] max_speed_mps = 'fast': must be a number",
        ),
        ("[service]\nrate_hz = 5000\n", "[service] rate_hz = 5000: must be >= 10 and <= 1000"),
        (
            "[service]\nclock = 'lockstep'\n",
            "clock = 'lockstep' needs [simulator] in_process = true",
        ),
        ("[link]\nkind = 'mavlink'\n[simulator]\nin_process = true\n", "in_process = true needs"),
    ],
)
def test_a_bad_config_exits_1_naming_the_key_and_sends_nothing(
    tmp_path: Path, capsys, no_link, text: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["run", "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ") and message in err


def test_a_missing_config_file_exits_1(tmp_path: Path, capsys, no_link) -> None:
    assert main(["run", "--config", str(tmp_path / "nope.toml")]) == 1
    assert "config file not found" in capsys.readouterr().err


def test_check_config_accepts_every_shipped_config(capsys) -> None:
    for path in sorted((ROOT / "configs").glob("*.toml")):
        assert main(["check-config", str(path)]) == 0
        assert capsys.readouterr().out.startswith(f"{path}: OK")


def test_check_config_reports_a_bad_file(tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[trajectory]\nanchor = 'somewhere'\n")
    assert main(["check-config", str(path)]) == 1
    assert "[trajectory] anchor = 'somewhere': must be one of 'absolute', 'start_pose'" in (
        capsys.readouterr().err
    )


def test_run_in_lock_step_with_the_in_process_rover(capsys) -> None:
    argv = [
        "run",
        "--config",
        str(ROOT / "configs" / "sim-can.toml"),
        "--json",
        "--quiet",
        "--duration",
        "5",
        "--rate",
        "50",
        "--set",
        "service.clock=lockstep",
        "--set",
        'link.can.channel="run-cli"',
    ]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exit_reason"] == "finished" and result["overruns"] == 0
    assert result["samples"] == 250 and result["loop_rate_hz"] == pytest.approx(50.0, rel=0.05)
    assert result["speed_vs_wall_clock"] > 1.0


def test_version() -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0


def test_a_config_with_no_vehicle_says_so_at_once(monkeypatch, tmp_path: Path, capsys) -> None:
    # configs/paper-aperiodic.toml names no bus, and python-can has none configured here
    monkeypatch.setenv("HOME", str(tmp_path))
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    started = time.monotonic()
    argv = ["run", str(ROOT / "configs" / "paper-aperiodic.toml"), "--quiet"]
    argv += ["--set", "recording.enabled=false"]
    assert main(argv) == 1
    assert time.monotonic() - started < 5.0  # not the 30 s wait for a pose
    assert "python-can has no interface configured" in capsys.readouterr().err


def test_a_virtual_bus_without_the_in_process_rover_is_refused_at_once(capsys) -> None:
    argv = ["run", "--config", str(ROOT / "configs" / "sim-can.toml"), "--quiet"]
    argv += ["--set", "simulator.in_process=false", "--set", "service.clock=realtime"]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "only reaches buses of this same process" in err and "python-can-remote" in err


def test_run_says_where_its_log_went(tmp_path: Path, capsys) -> None:
    argv = ["run", str(ROOT / "configs" / "sim-can.toml"), "--set", "trajectory.duration_s=1"]
    argv += ["--set", "service.clock=lockstep", "--set", f'recording.directory="{tmp_path}"']
    assert main([*argv, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert f"MCAP log written to {tmp_path}" in out
