"""The shipped systemd unit restarts only where a restart can help."""

import configparser
from pathlib import Path

UNIT = Path(__file__).resolve().parents[1] / "configs" / "rover-driver.service"


def test_the_unit_never_restarts_a_failsafe_stop_or_a_bad_config() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.read_string(UNIT.read_text(encoding="utf-8"))
    service = unit["Service"]
    assert service["Restart"] == "on-failure"
    prevented = set(service["RestartPreventExitStatus"].split())
    assert prevented == {"1", "2", "4"}  # config, usage, failsafe stop; 3 (no link) may retry
    assert "check-config" in service["ExecStartPre"]
