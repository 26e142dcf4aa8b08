"""Every error a user can cause on the command line: one ``error:`` line, the documented
exit code (1 config or other, 2 usage, 3 link or vehicle), never a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest
from rover_driver.cli import main as rover_driver
from rover_driver.errors import RecordingError
from sim_bridge.cli import main as sim_bridge

ROOT = Path(__file__).resolve().parents[2]
GRID = ["--grid", "k3=1:2:2", "--duration", "0.5", "--rate", "20"]

BAD = [
    # (entry point, argv, exit code, what the one error line says)
    (rover_driver, ["run"], 2, "a config file is needed"),
    (rover_driver, ["run", "a.toml", "--config", "b.toml"], 2, "two config files given"),
    (rover_driver, ["run", "--config", "no-such.toml"], 1, "no-such.toml: config file not found"),
    (rover_driver, ["check-config", "no-such.toml"], 1, "config file not found"),
    (
        rover_driver,
        ["simulate", "--set", "controller.k1=-1"],
        2,  # a command-line value out of range (OverrideError): usage
        "--set controller.k1=-1: [controller] k1 = -1: must be > 0",
    ),
    (rover_driver, ["simulate", "--rate", "5"], 2, "--rate 5.0: [service] rate_hz = 5.0"),
    (rover_driver, ["sweep", *GRID, "--disturbance", "v_bias_mps=abc"], 2, "'abc' is not a number"),
    (rover_driver, ["sweep", *GRID, "--seeds", "0"], 2, "--seeds 0: must be 1..1000"),
    (
        rover_driver,
        [
            "link-check",
            "--set",
            "link.kind=mavlink",
            "--set",
            'link.mavlink.connect="udpin:127.0.0.1:70000"',
        ],
        1,  # the link's protocol check (after the config parsed): a config error
        "port '70000' must be a number in 1..65535",
    ),
    (rover_driver, ["link-check", "--duration", "-1"], 2, "--duration must be within 0..3600 s"),
    (
        rover_driver,
        ["link-check", "--guided"],
        2,
        "--guided and --arm need [link] kind = 'mavlink'",
    ),
    (rover_driver, ["info", "no-such.mcap"], 1, "no-such.mcap: cannot open the log"),
    (
        rover_driver,
        ["--debug", "info", "no-such.mcap", "--log-file", "/no/such/dir/x.log"],
        1,
        "cannot open the log file",
    ),
    (sim_bridge, ["mavlink", "--connect", "udpout:127.0.0.1:70000"], 2, "port '70000' must be"),
    (sim_bridge, ["mavlink", "--connect", "foo:bar"], 2, "is not a connection pymavlink can open"),
    (sim_bridge, ["open-loop", "--duration", "-1"], 2, "--duration and --rate must be > 0"),
]


@pytest.mark.parametrize(("entry", "argv", "code", "says"), BAD, ids=[" ".join(b[1]) for b in BAD])
def test_a_bad_invocation_is_one_error_line_with_its_exit_code(
    entry, argv, code, says, capsys
) -> None:
    if "--debug" in argv:  # --debug re-raises: this one checks the flag after the command
        argv = [a for a in argv if a != "--debug"]
    assert entry(argv) == code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and says in lines[0], err
    assert "Traceback" not in err


def test_an_empty_shard_writes_a_header_and_says_so(tmp_path: Path, capsys) -> None:
    out = tmp_path / "shard.csv"
    assert rover_driver(["sweep", *GRID, "--shard", "3/4", "-o", str(out)]) == 0
    assert "shard 3/4: no combinations (the grid has 2)" in capsys.readouterr().out
    assert out.read_text().splitlines() == [
        "combination,k3,seed,rms_error_m,max_error_m,final_error_m,max_abs_omega_radps,saturated_s"
    ]


def test_a_reader_that_goes_away_is_not_an_error() -> None:
    # `rover-driver simulate --json | head -c 1`: the pipe closes before we are done
    process = subprocess.Popen(
        [sys.executable, "-m", "rover_driver", "simulate", "--duration", "2", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )
    assert process.stdout is not None and process.stderr is not None
    process.stdout.close()  # nobody reads
    err = process.stderr.read().decode()
    assert process.wait(timeout=60) == 0
    assert "Traceback" not in err and "BrokenPipeError" not in err


def test_debug_and_log_level_work_after_the_subcommand_too(tmp_path: Path, capsys) -> None:
    log_file = tmp_path / "run.log"
    argv = ["simulate", "--duration", "1", "--rate", "20", "--log-level", "debug"]
    assert rover_driver([*argv, "--log-file", str(log_file)]) == 0
    assert log_file.exists()
    with pytest.raises(RecordingError):  # --debug after the subcommand: the exception itself
        rover_driver(["info", str(tmp_path / "missing.mcap"), "--debug"])
