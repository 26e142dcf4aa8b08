"""``rover-driver run`` and ``check-config``: exit codes, messages, nothing sent on errors."""

import errno
import json
import time
from pathlib import Path

import can
import pytest
import rover_driver.app.links
from rover_driver.cli import main
from rover_driver.links.base import POSE_LINK_KINDS, SEPARATE_POSE_KINDS
from rover_driver.links.signing import load_signing_key

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_link(monkeypatch):
    """Fails the test if anything tries to build a link (and so talk to a vehicle)."""

    def refuse(*args, **kwargs):
        raise AssertionError("a link was built although the config is bad")

    monkeypatch.setattr(rover_driver.app.links, "make_link", refuse)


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
        # the bus python-can cannot open whatever the hardware (issue 27: check-config
        # passed these and run refused them once it opened the link)
        ("", "[link.can] interface is empty and python-can has no interface configured"),
        (
            "[link.can]\ninterface = 'sockectan'\n",
            "[link.can] interface 'sockectan' is not one python-can knows; it knows: ",
        ),
        (
            "[link]\nkind = 'odrive'\n[link.odrive]\ninterface = 'nope'\n",
            "[link.odrive] interface 'nope' is not one python-can knows",
        ),
    ],
)
def test_a_bad_config_exits_1_naming_the_key_and_sends_nothing(
    tmp_path: Path, capsys, monkeypatch, no_link, text: str, message: str
) -> None:
    """One validation path: ``check-config`` refuses what ``run`` refuses, with the same
    line, and ``run`` refuses it before it builds a link."""
    if Path("/etc/can.conf").exists():
        pytest.skip("/etc/can.conf configures python-can on this machine")
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["run", "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ") and message in err
    assert main(["check-config", str(path)]) == 1
    assert capsys.readouterr().err == err


def test_a_missing_config_file_exits_1(tmp_path: Path, capsys, no_link) -> None:
    assert main(["run", "--config", str(tmp_path / "nope.toml")]) == 1
    assert "config file not found" in capsys.readouterr().err


def test_check_config_accepts_every_shipped_config(capsys) -> None:
    for path in sorted((ROOT / "configs").glob("*.toml")):
        assert main(["check-config", str(path)]) == 0
        assert capsys.readouterr().out.startswith(f"{path}: OK")


def test_every_split_link_combination_ships_a_real_and_a_simulated_config(capsys) -> None:
    # from the registry: each kind that can take setpoints beside another link's pose,
    # with each kind that can be that pose link
    combinations = [(k, p) for k in SEPARATE_POSE_KINDS for p in POSE_LINK_KINDS if p != k]
    assert combinations == [
        ("can", "mavlink"),
        ("can", "odrive"),
        ("odrive", "can"),
        ("odrive", "mavlink"),
    ]
    for kind, pose in combinations:
        for name in (f"{pose}-pose-{kind}.toml", f"sim-{pose}-pose-{kind}.toml"):
            path = ROOT / "configs" / name
            assert main(["check-config", str(path)]) == 0
            assert f"OK — link {kind}, pose from {pose}" in capsys.readouterr().out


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
    # configs/paper-aperiodic.toml without its in-process rover names no bus, and python-can
    # has none configured here
    monkeypatch.setenv("HOME", str(tmp_path))
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    started = time.monotonic()
    argv = ["run", str(ROOT / "configs" / "paper-aperiodic.toml"), "--quiet"]
    argv += ["--set", "recording.enabled=false", "--set", "simulator.in_process=false"]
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


# --- check-config catches what used to fail only at run time, or never ---------------


def _write(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text)
    path.chmod(mode)
    return path


def test_check_config_rejects_waypoints_outside_the_workspace(tmp_path: Path, capsys) -> None:
    """Before: waypoints of 1e300 m passed check-config, and the run flip-flopped forever."""
    _write(tmp_path / "route.csv", "t_s,x_m,y_m\n0,0,0\n10,1e300,0\n")
    config = _write(
        tmp_path / "far.toml",
        "[trajectory]\nname='waypoints'\n[trajectory.waypoints]\nfile='route.csv'\n"
        "[simulator]\nin_process=true\n",
    )
    assert main(["check-config", str(config)]) == 1
    err = capsys.readouterr().err
    assert f"error: {config}: [trajectory] the reference at t = 0.05 s is (7.475e+295, 0) m" in err
    assert "outside [trajectory] workspace_m = 2000" in err


def test_check_config_rejects_a_reference_just_outside_a_smaller_workspace(
    tmp_path: Path, capsys
) -> None:
    # the default circle: radius 2 m about (0, 2), 0.5 m/s; 4 m from the origin at 4π s
    config = _write(
        tmp_path / "c.toml",
        "[trajectory]\nname='circle'\nduration_s=20\nworkspace_m=3.9\n[simulator]\nin_process=true\n",
    )
    assert main(["check-config", str(config)]) == 1
    assert "outside [trajectory] workspace_m = 3.9" in capsys.readouterr().err
    assert main(["check-config", str(config), "--set", "trajectory.workspace_m=4.1"]) == 0


@pytest.mark.parametrize(
    ("content", "mode", "message"),
    [
        (None, 0o600, "cannot read the MAVLink signing key: No such file or directory"),
        ("correct horse", 0o644, "accessible by group or others (mode -rw-r--r--); chmod 600"),
        ("", 0o600, "the MAVLink signing key file is empty"),
        (bytes([0xA3, 0x17, 0xFE]) * 11, 0o600, "is not text; it must hold 64 hexadecimal"),
        ("0x" + "ab" * 31, 0o600, "starts with 0x but is not 64 hexadecimal digits"),
    ],
)
def test_check_config_checks_the_signing_key_file_without_quoting_it(
    tmp_path: Path, capsys, content, mode, message
) -> None:
    key = tmp_path / "rover.key"
    if content is not None:
        key.write_bytes(content if isinstance(content, bytes) else content.encode())
        key.chmod(mode)
    config = _write(
        tmp_path / "m.toml",
        f"[link]\nkind='mavlink'\n[link.mavlink]\nsigning_key_file='{key}'\n",
    )
    assert main(["check-config", str(config)]) == 1
    err = capsys.readouterr().err
    assert f"[link.mavlink] signing_key_file = {key}: " in err and message in err
    assert "0xa3" not in err.lower() and "correct horse" not in err and "abab" not in err


def test_a_0x_prefixed_hex_key_is_the_hex_key(tmp_path: Path, capsys) -> None:
    key = _write(tmp_path / "hex.key", "0x" + "ab" * 32 + "\n")
    assert load_signing_key(key) == bytes([0xAB]) * 32
    config = _write(
        tmp_path / "m.toml", f"[link]\nkind='mavlink'\n[link.mavlink]\nsigning_key_file='{key}'\n"
    )
    assert main(["check-config", str(config)]) == 0


def test_the_log_of_a_run_that_never_tracked_is_set_aside_in_failed(tmp_path, capsys) -> None:
    """Issue 27: every failed start wrote an MCAP among the runs (28 in an hour). A run
    that never reached TRACKING keeps its log, in ``failed/`` under the log directory."""
    base = ["run", "--config", str(ROOT / "configs" / "sim-can.toml")]
    where = f'recording.directory="{tmp_path}"'
    never = [*base, "--set", where, "--set", "service.clock=lockstep"]
    assert main([*never, "--set", "simulator.initial_x_m=10.0"]) == 4  # a start refused
    failed = list((tmp_path / "failed").glob("*.mcap"))
    assert len(failed) == 1 and list(tmp_path.glob("*.mcap")) == []
    assert f"MCAP log written to {failed[0]}" in capsys.readouterr().out
    ran = [*base, "--set", where, "--set", "service.clock=lockstep"]
    assert main([*ran, "--set", "trajectory.duration_s=1"]) == 0
    assert len(list(tmp_path.glob("*.mcap"))) == 1  # a run that tracked stays where it was


def test_a_run_that_gave_up_on_the_link_says_so_in_its_log(tmp_path, monkeypatch, capsys) -> None:
    """The log of a run that never reached its vehicle ends with why (issue 27: `info` said
    "no end recorded (the run was killed?)"): here a serial autopilot never plugged in, and
    a kernel without SocketCAN, whose error ends the run at once (raised, still set aside)."""
    device = tmp_path / "ttyACM0"
    config = _write(
        tmp_path / "usb.toml",
        f"[link]\nkind='mavlink'\n[link.mavlink]\nconnect='{device}'\n"
        f"[service]\nlink_timeout_s=0.5\n[recording]\ndirectory='{tmp_path}'\n",
    )
    assert main(["run", str(config), "--quiet"]) == 3
    (log,) = (tmp_path / "failed").glob("*.mcap")
    capsys.readouterr()
    assert main(["info", str(log)]) == 0
    assert f"ended: link failed: serial device {device} does not exist (yet)" in (
        capsys.readouterr().out
    )

    def no_af_can(**kwargs):  # python-can's socketcan on a kernel without it, as here
        raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")

    monkeypatch.setattr(can, "Bus", no_af_can)
    socketcan = ["run", str(ROOT / "configs" / "socketcan.toml"), "--quiet"]
    assert main([*socketcan, "--set", f'recording.directory="{tmp_path}"']) == 1
    (log,) = set((tmp_path / "failed").glob("*.mcap")) - {log}
    capsys.readouterr()
    assert main(["info", str(log)]) == 0
    assert "ended: link failed: cannot open CAN bus" in capsys.readouterr().out
