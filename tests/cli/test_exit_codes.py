"""The exit-code table of docs/getting-started.md is true: a test per row, each a real
command, and the table lists exactly the codes walked here (issue 27: `simulate --rate 5`,
`--duration -3` and `--set foo` exited 1 where the table says 2)."""

import errno
import re
from pathlib import Path

import can
import pytest
import rover_driver.cli.simulate as simulate_cli
from rover_driver.cli import main

ROOT = Path(__file__).resolve().parents[2]
SIM_CAN = str(ROOT / "configs" / "sim-can.toml")
QUIET = ["--quiet", "--set", "recording.enabled=false"]


def _table_codes() -> list[int]:
    text = (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8")
    table = text[text.index("**Exit codes**") :]
    return [int(code) for code in re.findall(r"^\| (\d+) \|", table, flags=re.MULTILINE)]


def _bad_gain(tmp_path: Path) -> list[str]:
    path = tmp_path / "bad.toml"
    path.write_text("[controller]\nk1 = -1\n")
    return ["simulate", "--config", str(path), "--duration", "1"]


def _interrupted(monkeypatch) -> list[str]:
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_cli, "simulate", interrupt)
    return ["simulate", "--duration", "1"]


def _no_socketcan(monkeypatch) -> list[str]:
    """``run`` on a SocketCAN config where the kernel has none (this machine and CI have
    none; patched so that a host with SocketCAN walks the same row)."""

    def no_af_can(**kwargs):
        raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")

    monkeypatch.setattr(can, "Bus", no_af_can)
    return ["run", str(ROOT / "configs" / "socketcan.toml"), *QUIET]


def _serial_never_there(tmp_path: Path) -> list[str]:
    path = tmp_path / "usb-autopilot.toml"
    path.write_text(
        f"[link]\nkind = 'mavlink'\n[link.mavlink]\nconnect = '{tmp_path / 'ttyACM0'}'\n"
        "[service]\nlink_timeout_s = 1.0\n"
    )
    return ["run", str(path), *QUIET]


def _sim_can(*settings: str) -> list[str]:
    """``run`` on configs/sim-can.toml, quiet and unrecorded, with these ``--set`` keys."""
    return ["run", SIM_CAN, *QUIET, *(arg for key in settings for arg in ("--set", key))]


CASES = [
    (0, "the trajectory finished", lambda tmp, mp: ["simulate", "--duration", "1"]),
    (
        0,
        "a lock-step run that finished",
        lambda tmp, mp: _sim_can("service.clock=lockstep", "trajectory.duration_s=1"),
    ),
    (1, "a bad config file", lambda tmp, mp: _bad_gain(tmp)),
    (1, "a kernel without SocketCAN", lambda tmp, mp: _no_socketcan(mp)),
    (2, "a flag's value out of range", lambda tmp, mp: ["simulate", "--rate", "5"]),
    (2, "a negative duration", lambda tmp, mp: ["simulate", "--duration", "-3"]),
    (2, "a malformed --set", lambda tmp, mp: ["simulate", "--set", "foo"]),
    (2, "a --set out of range", lambda tmp, mp: ["simulate", "--set", "service.rate_hz=5"]),
    (
        3,
        "a bus that can never reach a vehicle",
        lambda tmp, mp: _sim_can("simulator.in_process=false", "service.clock=realtime"),
    ),
    (3, "a serial device that never appeared", lambda tmp, mp: _serial_never_there(tmp)),
    (
        4,
        "a start farther than max_start_distance_m",
        lambda tmp, mp: _sim_can("service.clock=lockstep", "simulator.initial_x_m=10.0"),
    ),
    (130, "Ctrl-C outside a run", lambda tmp, mp: _interrupted(mp)),
]


@pytest.mark.parametrize(("code", "why", "argv"), CASES, ids=[c[1] for c in CASES])
def test_each_row_of_the_exit_code_table(tmp_path, monkeypatch, capsys, code, why, argv) -> None:
    assert main(argv(tmp_path, monkeypatch)) == code, capsys.readouterr().err


def test_the_table_lists_exactly_the_codes_walked() -> None:
    assert sorted(set(_table_codes())) == sorted({code for code, _, _ in CASES})


def test_an_unknown_flag_is_argparse_s_usage_error_2(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--bogus"])
    assert info.value.code == 2 and "unrecognized arguments: --bogus" in capsys.readouterr().err
