"""``rover-driver sweep`` on a small grid: the CSV, the best rows, the shards."""

import csv
from pathlib import Path

import pytest
from rover_driver.cli import main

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
    ],
)
def test_bad_sweep_arguments_are_clear_errors(argv, message, capsys) -> None:
    assert main(["sweep", *argv]) == 2  # a usage error
    assert message in capsys.readouterr().err
