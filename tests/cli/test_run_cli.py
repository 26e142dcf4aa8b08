"""``rover-driver run`` and ``check-config``: exit codes, messages, nothing sent on errors."""

import json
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
