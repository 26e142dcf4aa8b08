"""``rover-driver sweep`` on a small grid: the CSV, the best rows, the shards."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.trajectory_catalog import build_trajectory
from rover_driver.cli import main
from rover_driver.cli.sweep import parse_start_offset
from rover_driver.control.batch import BatchDisturbance, BatchGains, simulate_batch
from rover_driver.control.drivetrain import DrivetrainParams

ROOT = Path(__file__).resolve().parents[2]

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GRID = ["--grid", "k3=1:5:3", "--grid", "eta=0.1:0.5:2", "--duration", "4", "--rate", "50"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_small_sweep_writes_every_combination_and_picks_the_best(tmp_path: Path, capsys) -> None:
    out, plot = tmp_path / "sweep.csv", tmp_path / "sweep.png"
    argv = [
        "sweep",
        *GRID,
        "--seeds",
        "2",
        "--disturbance",
        "v_noise_std_mps=0.05",
        "-o",
        str(out),
        "--plot",
        str(plot),
        "--top",
        "1",
    ]
    assert main(argv) == 0
    rows = _rows(out)
    assert len(rows) == 3 * 2 * 2  # k3 × eta3 × seeds
    assert set(rows[0]) == {
        "combination",
        "k3",
        "eta3",
        "seed",
        "rms_error_m",
        "max_error_m",
        "final_error_m",
        "max_abs_omega_radps",
        "saturated_s",
    }
    assert {(float(r["k3"]), float(r["eta3"])) for r in rows} == {
        (k, e) for k in (1.0, 3.0, 5.0) for e in (0.1, 0.5)
    }
    means: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        means.setdefault((r["k3"], r["eta3"]), []).append(float(r["rms_error_m"]))
    (k3, eta3), best = min(
        ((key, sum(v) / len(v)) for key, v in means.items()), key=lambda item: item[1]
    )
    out_text = capsys.readouterr().out
    assert f"k3 = {float(k3):g}, eta3 = {float(eta3):g}: {best:.6g} m" in out_text
    assert plot.read_bytes().startswith(PNG_MAGIC)


def test_shards_cover_the_grid_exactly_once(tmp_path: Path, capsys) -> None:
    seen: list[str] = []
    for index in range(3):
        out = tmp_path / f"shard-{index}.csv"
        assert main(["sweep", *GRID, "--shard", f"{index}/3", "-o", str(out)]) == 0
        seen += [r["combination"] for r in _rows(out)]
    capsys.readouterr()
    assert sorted(seen, key=int) == [str(i) for i in range(6)]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--grid", "gain=1:2:3"], "unknown gain"),
        (["--grid", "k3=1:2"], "expected NAME=START:STOP:COUNT"),
        (["--grid", "k3=0:2:3"], "k3 must be > 0"),
        (["--grid", "k3=1:2:3", "--shard", "3/3"], "need 0 <= I < N"),
        (["--grid", "k3=1:2:3", "--disturbance", "wind=3"], "use one of v_bias_mps"),
        (["--grid", "k3=1:2:3", "--pose-latency", "0.055"], "a whole number of periods"),
        (["--grid", "k3=1:2:3", "--start-offset", "two"], "expected M or M,RAD"),
        (["--grid", "k3=1:2:3", "--start-offset", "1,5"], "within ±1000 m and ±π rad"),
        (["--grid", "k3=1:2:3", "--score-after", "-1"], "must be >= 0"),
        (["--grid", "k3=1:2:3", "--disturbance", "pose_noise_xy_m=-1"], "standard deviation"),
        (
            ["--grid", "k1=1:2:10000", "--grid", "k2=1:2:10000", "--grid", "k3=1:2:10000"],
            "= 1,000,000,000,000 runs, more than 1,000,000: fewer values, or --shard",
        ),
    ],
)
def test_bad_sweep_arguments_are_clear_errors(argv, message, capsys) -> None:
    assert main(["sweep", *argv]) == 2  # a usage error
    assert message in capsys.readouterr().err


def test_the_suites_knobs_reach_the_batch_simulator(tmp_path: Path, capsys) -> None:
    """A far start, 60 ms late poses, a heading disturbance and pose noise, scored after
    10 s: the CSV holds what the batch simulator gives for the same scenario."""
    out = tmp_path / "scenario.csv"
    argv = ["sweep", "--config", str(ROOT / "configs" / "figure-eight.toml"), "--grid", "k3=5:5:1"]
    argv += ["--duration", "20", "--rate", "50", "--pose-latency", "0.06", "--score-after", "10"]
    argv += ["--start-offset", "2,2.5", "--seeds", "2", "-o", str(out)]
    argv += ["--disturbance", "omega_sine_amplitude_radps=0.4"]
    argv += ["--disturbance", "pose_noise_xy_m=0.01"]
    assert main(argv) == 0
    capsys.readouterr()
    rows = _rows(out)
    config = load_config(ROOT / "configs" / "figure-eight.toml", ["service.rate_hz=50"])
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    disturbance = BatchDisturbance.none(2)
    disturbance.seeds = np.array([0, 1])
    disturbance.omega_sine_amplitude_radps, disturbance.pose_noise_xy_m = 0.4, 0.01
    start = parse_start_offset("2,2.5", trajectory)
    batch = simulate_batch(
        trajectory,
        20.0,
        50.0,
        BatchGains.uniform(config.controller, 2),
        config.vehicle,
        start=start,
        disturbance=disturbance,
        score_after_s=10.0,
        pose_latency_s=0.06,
    )
    assert [float(r["rms_error_m"]) for r in rows] == pytest.approx(batch.rms_error_m.tolist())
    ref = trajectory.sample(0.0)  # 2 m to the left of the start, heading 2.5 rad off
    assert math.hypot(start[0] - ref.x, start[1] - ref.y) == pytest.approx(2.0)
    assert batch.max_error_m.max() < 0.5  # the far start is not scored


def test_the_drivetrain_knobs_reach_the_batch_simulator(tmp_path: Path, capsys) -> None:
    """A rover behind a 0.15 s lag and a 1 m/s² ramp the config does not mention: the CSV
    holds what the batch simulator gives behind the same drivetrain, and it differs from
    the ideal rover's."""
    out = tmp_path / "lagging.csv"
    argv = ["sweep", "--config", str(ROOT / "configs" / "figure-eight.toml"), "--grid", "k3=5:5:1"]
    argv += ["--duration", "12", "--rate", "50", "-o", str(out), "--score-after", "0"]
    argv += ["--drivetrain", "time_constant_s=0.15", "--drivetrain", "accel_mps2=1.0"]
    assert main(argv) == 0
    capsys.readouterr()
    config = load_config(ROOT / "configs" / "figure-eight.toml", ["service.rate_hz=50"])
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    pose = config.simulator.start_pose()
    drivetrain = DrivetrainParams(time_constant_s=0.15, accel_mps2=1.0)
    runs = {
        name: simulate_batch(
            trajectory,
            12.0,
            50.0,
            BatchGains.uniform(config.controller, 1),
            config.vehicle,
            start=(pose.x, pose.y, pose.theta),
            drivetrain=d,
        ).rms_error_m[0]
        for name, d in (("lagging", drivetrain), ("ideal", None))
    }
    (row,) = _rows(out)
    assert float(row["rms_error_m"]) == pytest.approx(runs["lagging"], abs=1e-12)
    assert runs["lagging"] != pytest.approx(runs["ideal"], abs=1e-6)


def test_an_unknown_drivetrain_knob_is_a_usage_error_naming_it(capsys) -> None:
    argv = ["sweep", "--grid", "k3=5:5:1", "--drivetrain", "lag=0.1"]
    assert main(argv) == 2
    assert "lag" in capsys.readouterr().err


def test_sweep_scores_the_suite_s_window_by_default_and_marks_the_best_and_the_config(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    """Issue 27: the README's first heat map was dominated by the start transient and
    marked neither the best cell nor the config's gains. Default window: from 10 s on (or
    half the duration); the plot's legend names both marks."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out = tmp_path / "grid.csv"
    argv = ["sweep", "--config", str(ROOT / "configs" / "paper-aperiodic.toml")]
    argv += ["--grid", "k3=2:4:2", "--grid", "eta3=0.25:0.5:2", "--duration", "12", "-o", str(out)]
    figures: list = []
    real_savefig = plt.Figure.savefig

    def keep(fig, *args, **kwargs):  # the figure sweep writes, looked at before it closes
        figures.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()])
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", keep)
    assert main([*argv, "--plot", str(tmp_path / "grid.png")]) == 0
    assert "scored from 6 s" in capsys.readouterr().out  # half of 12 s: shorter than 10
    (legend,) = figures
    assert legend[0].startswith("best: ") and legend[1] == "the config's gains"
