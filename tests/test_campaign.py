"""Campaigns on a real Dask ``LocalCluster`` (two single-threaded worker processes on
127.0.0.1, shared by the tests of this module): the results equal ``sweep``'s in one
process, a killed worker's task is rescheduled, a re-run resumes, a failing task is
retried and reported."""

import csv
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from benchmarks import tracking_suite
from rover_driver.app.campaign import load_campaign, open_client, plan, run_campaign
from rover_driver.app.log_report import report
from rover_driver.cli import main
from rover_driver.control.drivetrain import DrivetrainParams
from rover_driver.errors import ConfigError, UsageError

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = """
config = "{config}"
seeds = 2
task_rovers = 4
duration_s = 4.0
[grid]
k3 = [2.0, 10.0, 3]
eta3 = [0.1, 0.5, 2]
[[scenario]]
name = "noisy at 50 Hz"
rate_hz = 50.0
disturbance = {{ omega_noise_std_radps = 0.2, pose_noise_xy_m = 0.01 }}
[[scenario]]
name = "late"
pose_latency_s = 0.02
"""


#: the threads of the Dask cluster this module's tests share (tests/conftest.py's leak
#: guard leaves them be): they outlive each test by design
SHARED_THREADS = ("Dask-", "AsyncProcess Dask", "QueueFeederThread", "TCP-Executor")


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2) as opened:
        yield opened


def _campaign_file(tmp_path: Path, text: str = CAMPAIGN, **values: str) -> Path:
    path = tmp_path / "campaign.toml"
    config = ROOT / "configs" / "paper-aperiodic.toml"
    path.write_text(textwrap.dedent(text.format(config=config, **values)), encoding="utf-8")
    return path


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_a_campaign_on_two_workers_equals_sweep_in_one_process(tmp_path, client) -> None:
    campaign = load_campaign(_campaign_file(tmp_path))
    tasks = plan(campaign)
    # the baseline (the config's gains) and 6 combinations × 2 seeds = 14 rows per
    # scenario, 4 per task: 4 tasks per scenario
    assert [t.key for t in tasks][3:5] == ["s000-t000003", "s001-t000000"]
    assert tasks[0].rows[0] == (-1, {"k3": 3.0, "eta3": 0.5}, 0)  # the config: the paper's
    result = run_campaign(campaign, tmp_path / "out", client)
    assert (result.tasks, result.run, result.failed) == (8, 8, {})
    rows = _read(tmp_path / "out" / "campaign.csv")
    sweep = tmp_path / "sweep.csv"
    argv = ["sweep", str(ROOT / "configs" / "paper-aperiodic.toml"), "--seeds", "2"]
    argv += ["--grid", "k3=2:10:3", "--grid", "eta3=0.1:0.5:2", "--duration", "4", "--rate", "50"]
    argv += ["--disturbance", "omega_noise_std_radps=0.2", "--disturbance", "pose_noise_xy_m=0.01"]
    assert main([*argv, "--score-after", "0", "-o", str(sweep)]) == 0  # the campaign's: all
    noisy = [r for r in rows if r["scenario"] == "noisy at 50 Hz" and r["combination"] != "-1"]
    expected = _read(sweep)
    assert len(noisy) == len(expected) == 12
    for got, want in zip(noisy, expected, strict=True):  # the same code, bit for bit
        assert {k: got[k] for k in want} == want
    # per combination: the worst of its 4 runs (2 scenarios × 2 seeds), most robust first
    table = _read(tmp_path / "out" / "robustness.csv")
    assert [int(r["runs"]) for r in table] == [4] * 7
    worst = [float(r["worst_rms_m"]) for r in table]
    assert worst == sorted(worst)
    first = [r for r in rows if r["combination"] == table[0]["combination"]]
    assert worst[0] == max(float(r["rms_error_m"]) for r in first)
    # against the baseline (the config's gains), scenario by scenario by the mean over
    # the seeds; the baseline ties with itself
    verdicts = {r["combination"]: (r["wins"], r["ties"], r["losses"]) for r in table}
    assert verdicts["-1"] == ("0", "2", "0")
    assert all(sum(map(int, v)) == 2 for v in verdicts.values())

    def scenario_mean(combination: str, scenario: str) -> float:
        runs = [r for r in rows if r["combination"] == combination and r["scenario"] == scenario]
        return sum(float(r["rms_error_m"]) for r in runs) / len(runs)

    for combination, (wins, _, losses) in verdicts.items():
        gaps = [
            scenario_mean(combination, s) - scenario_mean("-1", s)
            for s in ("noisy at 50 Hz", "late")
        ]
        assert (int(wins), int(losses)) == (
            sum(g < -1e-4 for g in gaps),
            sum(g > 1e-4 for g in gaps),
        )


def test_a_worker_killed_mid_campaign_leaves_the_result_complete(tmp_path, client) -> None:
    campaign = load_campaign(_campaign_file(tmp_path))
    killed = []

    def kill_a_worker(done: int, total: int) -> None:
        if not killed:  # after the first task: one worker process dies (SIGKILL)
            victim = min(client.run(os.getpid).values())
            os.kill(victim, 9)
            killed.append(victim)

    result = run_campaign(campaign, tmp_path / "out", client, on_done=kill_a_worker)
    clean = run_campaign(campaign, tmp_path / "clean", client)
    assert killed and result.failed == {} and len(result.rows) == 28
    assert result.rows == clean.rows


def test_a_rerun_resumes_from_the_tasks_on_disk(tmp_path, client) -> None:
    campaign = load_campaign(_campaign_file(tmp_path))
    first = run_campaign(campaign, tmp_path / "out", client)
    (tmp_path / "out" / "tasks" / "s001-t000002.csv").unlink()  # as if it never finished
    again = run_campaign(campaign, tmp_path / "out", client)
    assert (again.tasks, again.run) == (8, 1)
    assert again.rows == first.rows


def test_another_campaigns_directory_is_refused(tmp_path, client) -> None:
    run_campaign(load_campaign(_campaign_file(tmp_path)), tmp_path / "out", client)
    other = load_campaign(_campaign_file(tmp_path, CAMPAIGN.replace("seeds = 2", "seeds = 1")))
    with pytest.raises(UsageError, match="holds the results of another campaign"):
        run_campaign(other, tmp_path / "out", client)


def test_a_task_that_fails_is_retried_and_reported_not_dropped(tmp_path, client) -> None:
    # the waypoint file the config names is gone when the workers read it: every attempt
    # of every task fails, and the campaign says which and why instead of a short table
    waypoints = tmp_path / "path.csv"
    waypoints.write_text("0,0,0\n2,1,0\n4,2,1\n", encoding="utf-8")
    config = tmp_path / "rover.toml"
    config.write_text(
        f'[trajectory]\nname = "waypoints"\n[trajectory.waypoints]\nfile = "{waypoints}"\n',
        encoding="utf-8",
    )
    path = tmp_path / "campaign.toml"
    path.write_text(f'config = "{config}"\nretries = 1\n[grid]\nk3 = [2.0, 4.0, 2]\n')
    campaign = load_campaign(path)
    waypoints.unlink()
    result = run_campaign(campaign, tmp_path / "out", client)
    assert list(result.failed) == ["s000-t000000"]
    assert "TrajectoryError" in result.failed["s000-t000000"]
    assert not (tmp_path / "out" / "campaign.csv").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("seeds = 0\n[grid]\nk3 = [1.0, 2.0, 2]\n", r"\[campaign\] seeds = 0: must be >= 1"),
        (
            "[grid]\nk3 = [1.0, 2.0]\n",
            r"\[grid\] k3 = \[1.0, 2.0\]: expected \[start, stop, count\]",
        ),
        ("[grid]\ngain = [1.0, 2.0, 2]\n", "unknown gain"),
        ("[grid]\n", r"\[grid\] needs at least one gain"),
        (
            "[grid]\nk3 = [1.0, 2.0, 2]\n[[scenario]]\npose_latency_s = 0.015\n",
            "a whole number of periods",
        ),
        (
            "[grid]\nk3 = [1.0, 2.0, 2]\n[[scenario]]\ndisturbance = { wind = 1.0 }\n",
            "unknown disturbance 'wind'",
        ),
        (
            "[grid]\nk3 = [1.0, 2.0, 2]\n[[scenario]]\ndrivetrain = { lag_s = 0.1 }\n",
            r"\[scenario 1.drivetrain\].*lag_s",
        ),
        (
            "[grid]\nk3 = [1.0, 2.0, 2]\n[[scenario]]\ndrivetrain = { speed_gain = -1.0 }\n",
            "speed_gain",
        ),
        (  # before: it passed and died of MemoryError building 10¹² combinations
            "[grid]\nk1 = [0.1, 3.0, 10000]\nk2 = [0.1, 3.0, 10000]\nk3 = [1.0, 9.0, 10000]\n",
            r"10000 k1 × 10000 k2 × 10000 k3 × 1 \(scenarios × seeds\) = "
            r"1,000,000,000,000 runs, more than 1,000,000: fewer values, or raise max_runs",
        ),
        (
            "max_runs = 10\nseeds = 3\n[grid]\nk3 = [1.0, 2.0, 4]\n",
            "= 12 runs, more than 10",
        ),
    ],
)
def test_a_bad_campaign_file_is_refused_naming_the_key(tmp_path, text, message) -> None:
    path = tmp_path / "campaign.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_campaign(path)


def test_report_summarises_a_directory_of_logs_on_the_workers(tmp_path, client, capsys) -> None:
    # two real runs (lock-step, 2 s, one of them with a pose dropout: a failsafe) and a
    # file that is not a log: a row each, the bad one saying why
    logs = tmp_path / "logs"
    results = []
    for extra in (
        [],
        [
            "--set",
            "simulator.can.faults.pose_dropout_start_s=1.0",
            "--set",
            "simulator.can.faults.pose_dropout_s=0.5",
        ],
    ):
        argv = ["run", "--config", str(ROOT / "configs" / "sim-can.toml"), "--quiet", "--json"]
        argv += ["--set", 'service.clock="lockstep"', "--set", "trajectory.duration_s=2"]
        argv += ["--set", f'recording.directory="{logs}"', *extra]
        main(argv)
        results.append(json.loads(capsys.readouterr().out))
    (logs / "broken.mcap").write_bytes(b"not an mcap file at all")
    rows = report(sorted(str(p) for p in logs.glob("*.mcap")), client)
    assert [Path(r["log"]).name == "broken.mcap" for r in rows] == [True, False, False]
    assert rows[0]["error"] and rows[0]["rms_error_m"] == ""
    runs = rows[1:]
    assert [r["rms_error_m"] for r in runs] == pytest.approx([r["rms_error_m"] for r in results])
    assert [r["failsafes"] for r in runs] == [r["failsafes"] for r in results] == [0, 1]
    assert all(r["link"] == "can" and r["pose_rate_hz"] > 50 for r in runs)


def test_report_gives_every_bit_flipped_log_a_row_and_writes_the_csv(
    tmp_path, client, capsys
) -> None:
    """Before: one bit-flipped log ended `report` with exit 1, Dask tracebacks and no CSV
    (zstandard's ZstdError and OverflowError escaped the reader)."""
    logs = tmp_path / "logs"
    argv = ["run", "--config", str(ROOT / "configs" / "sim-can.toml"), "--quiet"]
    argv += ["--set", 'service.clock="lockstep"', "--set", "trajectory.duration_s=2"]
    main([*argv, "--set", f'recording.directory="{logs}"'])
    capsys.readouterr()
    original = next(logs.glob("*.mcap"))
    data = original.read_bytes()
    rng = random.Random(7)
    for k in range(40):  # one bit flipped anywhere, 40 times
        flipped = bytearray(data)
        position = rng.randrange(len(flipped))
        flipped[position] ^= 1 << rng.randrange(8)
        (logs / f"flipped-{k:02d}.mcap").write_bytes(bytes(flipped))
    out = tmp_path / "report.csv"
    assert main(["report", str(logs), "-o", str(out), "--workers", "1"]) == 0
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert len(rows) == 41  # every file a row
    assert sum(1 for r in rows if r["error"]) >= 5  # the flips that broke something say so
    assert "Traceback" not in capsys.readouterr().err


def test_every_shipped_campaign_file_loads() -> None:
    shipped = sorted((ROOT / "configs" / "campaigns").glob("*.toml"))
    assert shipped
    for path in shipped:
        campaign = load_campaign(path)
        assert campaign.scenarios and plan(campaign)


def test_the_controller_table_made_as_a_campaign_equals_the_one_made_in_process(client) -> None:
    # the scenario suite's quick cells, every (cell, law) a task on the workers
    cells = tracking_suite.quick_scenarios()
    here = tracking_suite.run_suite(cells)
    there = tracking_suite.run_suite_on(client, cells)
    assert tracking_suite.table(there) == tracking_suite.table(here)
    assert there.count() == here.count()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["report", "no-such-directory"], "no logs found in no-such-directory"),
        (["campaign", "c.toml", "--workers", "0"], "--workers 0: must be 1..256"),
        (["campaign", "c.toml", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not with"),
    ],
)
def test_bad_campaign_and_report_invocations_are_usage_errors(argv, message, capsys) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_campaign_scenario_takes_a_drivetrain_the_controller_is_not_told(tmp_path) -> None:
    path = tmp_path / "campaign.toml"
    path.write_text(
        '[grid]\nk3 = [2.0, 4.0, 2]\n[[scenario]]\nname = "lagging"\n'
        "drivetrain = { time_constant_s = 0.15, accel_mps2 = 1.0 }\n",
        encoding="utf-8",
    )
    (scenario,) = load_campaign(path).scenarios
    assert scenario.drivetrain == DrivetrainParams(time_constant_s=0.15, accel_mps2=1.0)


def test_ctrl_c_stops_a_campaign_and_its_workers_with_one_line_and_keeps_the_tasks_done(
    tmp_path,
) -> None:
    """Issue 27: Ctrl-C on `campaign` printed 27–72 lines of Dask tracebacks (the terminal
    sends SIGINT to the whole process group: here, os.killpg on the command's own group).
    Now the signal is a stop request the campaign's loop takes (a KeyboardInterrupt raised
    inside Dask's client once left the command hung on close): "SIGINT: stopping", one line
    saying what is kept, exit 130."""
    campaign = _campaign_file(
        tmp_path,
        CAMPAIGN.replace("task_rovers = 4", "task_rovers = 1")
        .replace("duration_s = 4.0", "duration_s = 20.0")
        .replace("k3 = [2.0, 10.0, 3]", "k3 = [2.0, 10.0, 20]")
        .replace("eta3 = [0.1, 0.5, 2]", "eta3 = [0.1, 0.5, 5]"),
    )
    total = len(plan(load_campaign(campaign)))  # 2 scenarios × 100 combinations × 2 seeds
    output = tmp_path / "out"
    command = [
        *(sys.executable, "-m", "rover_driver", "campaign", str(campaign)),
        *("-o", str(output), "--workers", "2"),
    ]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120.0
        while not list(output.glob("tasks/*.csv")) and time.monotonic() < deadline:
            assert process.poll() is None, process.communicate()
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    kept = len(list(output.glob("tasks/*.csv")))
    assert process.returncode == 130
    assert 1 <= kept < total
    lines = err.splitlines()
    assert lines[-1] == (
        f"interrupted: {kept} of {total} tasks are kept in {output}; run the campaign again "
        "to resume"
    )
    # no tracebacks, from the command or its workers (on a loaded machine Dask may still
    # warn that its event loop was slow: a warning line, not a traceback)
    assert not [line for line in lines if "Traceback" in line or "KeyboardInterrupt" in line], err
    assert len(lines) <= 3, lines
