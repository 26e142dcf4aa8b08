"""``rover-driver link-check`` against a simulated vehicle, and with nobody there."""

from pathlib import Path

from pymavlink import mavutil
from rover_driver.cli import main
from sim_bridge.process import free_udp_port, mavlink_sim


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
    assert "vehicle heartbeat: MANUAL disarmed" in out
    assert (
        "stream rates granted: {'HEARTBEAT': 10.0, 'LOCAL_POSITION_NED': 20.0, 'ATTITUDE': 20.0}"
        in out
    )
    assert "x = 4.000 m" in out and "rejected: none" in out
    # the vehicle's own bounds (the simulated Rover's defaults, as the real one's) beside
    # the config's (the built-in [vehicle]: 3 rad/s, 6 rad/s², braking at 2 m/s²)
    assert (
        "vehicle limits: ATC_STR_RAT_MAX = 120 deg/s → max_yaw_rate_radps ≤ 2.09; "
        "ATC_STR_ACC_MAX = 120 deg/s² → max_yaw_accel_radps2 ≤ 2.09; "
        "ATC_ACCEL_MAX = 1 m/s² → max_accel_mps2 ≤ 1; "
        "ATC_DECEL_MAX = 0 (ATC_ACCEL_MAX = 1 m/s²) → max_decel_mps2 ≤ 1"
    ) in out
    assert "a run plans with: yaw rate limited to 2.09 rad/s by ATC_STR_RAT_MAX" in out
    assert "a run plans with: deceleration limited to 1 m/s² by ATC_DECEL_MAX = 0" in out


def test_link_check_without_a_vehicle_is_exit_3_as_for_run(capsys) -> None:
    port = free_udp_port()  # nobody sends there
    argv = [
        "link-check",
        "--set",
        "link.kind=mavlink",
        "--set",
        "link.mavlink.connect_timeout_s=0.3",
    ]
    argv += ["--set", f'link.mavlink.connect="udpin:127.0.0.1:{port}"']
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: no HEARTBEAT from system 1 component 1") and err.count("\n") == 1


def test_link_check_on_a_bus_nothing_else_can_reach_says_so_at_once(capsys) -> None:
    argv = ["link-check", "--set", 'link.can.interface="virtual"']
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "only reaches buses of this same process" in err and "python-can-remote" in err


def test_a_udpin_port_another_process_holds_is_refused_naming_the_port(capsys) -> None:
    """Before: pymavlink binds with SO_REUSEADDR, so a second driver on the port of a running
    one bound without an error and took half of the vehicle's datagrams."""
    port = free_udp_port()
    other = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")  # the other driver
    try:
        argv = ["link-check", "--duration", "0.2", "--set", "link.kind=mavlink"]
        argv += ["--set", f'link.mavlink.connect="udpin:127.0.0.1:{port}"']
        assert main(argv) == 3
    finally:
        other.close()
    err = capsys.readouterr().err
    assert f"UDP port {port} is already in use by another process" in err
    assert "Traceback" not in err


def _link_check(port: int, *extra: str) -> list[str]:
    return [
        "link-check",
        *("--set", "link.kind=mavlink"),
        *("--set", f'link.mavlink.connect="udpin:127.0.0.1:{port}"'),
        *extra,
    ]


def test_link_check_changes_nothing_on_the_vehicle_whatever_the_config_says_for_a_run(
    capsys, tmp_path: Path
) -> None:
    """Issue 28: with the shipped config (set_guided / arm = true, for `run`) a plain
    link-check took a disarmed vehicle to GUIDED, armed it, and left it so. Only --guided
    and --arm change the vehicle."""
    with mavlink_sim(tmp_path / "sim.log") as sim:
        run_settings = ("--set", "link.mavlink.set_guided=true", "--set", "link.mavlink.arm=true")
        assert main([*_link_check(sim.port, "--duration", "1.5"), *run_settings]) == 0
    out = capsys.readouterr().out
    assert "vehicle state: MANUAL disarmed" in out and "GUIDED" not in out


def test_link_check_waits_for_the_first_pose_as_a_run_does(capsys, tmp_path: Path) -> None:
    """A booting vehicle (the simulated ArduPilot's boot, scaled to 4 s: no position until
    its EKF origin) exited 3 "no pose arrived in 3.0 s"; now link-check waits up to
    [service] pose_wait_timeout_s for the first pose, then listens."""
    with mavlink_sim(tmp_path / "sim.log", boot_time_s=4.0) as sim:
        assert main(_link_check(sim.port, "--duration", "0.5")) == 0
    captured = capsys.readouterr()
    assert "waiting (up to 30 s) for the vehicle's first pose" in captured.err
    assert "poses: " in captured.out and "last pose: t = " in captured.out
