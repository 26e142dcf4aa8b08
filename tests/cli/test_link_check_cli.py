"""``rover-driver link-check`` against a simulated vehicle, and with nobody there."""

from pathlib import Path

from rover_driver.cli import main
from sim_bridge.process import mavlink_sim


def test_link_check_reports_a_mavlink_vehicle(capsys, tmp_path: Path) -> None:
    with mavlink_sim(tmp_path / "sim.log", "--set", "simulator.initial_x_m=4.0") as sim:
        argv = [
            "link-check",
            "--duration",
            "0.5",
            "--set",
            "link.kind=mavlink",
            "--set",
            f'link.mavlink.connect="udpin:127.0.0.1:{sim.port}"',
            "--set",
            "link.mavlink.pose_rate_hz=20",
        ]
        assert main(argv) == 0
    out = capsys.readouterr().out
    assert "vehicle heartbeat: HOLD disarmed" in out
    assert "stream rates granted: {'LOCAL_POSITION_NED': 20.0, 'ATTITUDE': 20.0}" in out
    assert "x = 4.000 m" in out and "rejected: none" in out


def test_link_check_fails_when_no_pose_comes(capsys) -> None:
    argv = ["link-check", "--duration", "0.2", "--set", 'link.can.channel="nobody-here"']
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "link can: virtual nobody-here, base id 0x100" in out
    assert "error: no pose arrived" in out
