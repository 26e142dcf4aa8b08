"""Campaign throughput on an embedded Dask LocalCluster: 1 and 2 workers, and per task.

The paper's aperiodic case (100 Hz) for a grid of gains under two scenarios, cut into
tasks of ``task_rovers`` rovers: rover-steps per second of wall time (the cluster already
up), against the same rows evaluated in this process without Dask; and the overhead of a
task — many one-rover, one-step tasks, whose wall time is nearly all scheduling,
serialisation and the result's file. ``--quick``: a smaller grid, 1 worker.
"""

from __future__ import annotations

import tempfile
import textwrap
import time
from pathlib import Path

from rover_driver.app import gain_grid
from rover_driver.app.campaign import load_campaign, open_client, plan, run_campaign

from benchmarks.common import Row, report

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper-aperiodic.toml"
TASK_ROVERS = 200
CAMPAIGN = """
config = "{config}"
seeds = {seeds}
task_rovers = {task_rovers}
duration_s = {duration_s}
[grid]
k3 = [2.0, 12.0, {k3}]
eta3 = [0.1, 1.0, 10]
[[scenario]]
name = "100 Hz"
[[scenario]]
name = "noisy"
disturbance = {{ omega_noise_std_radps = 0.2, pose_noise_xy_m = 0.01 }}
"""


def _campaign(directory: Path, **values: object) -> Path:
    path = directory / "campaign.toml"
    path.write_text(textwrap.dedent(CAMPAIGN.format(config=CONFIG, **values)), encoding="utf-8")
    return path


def _throughput(
    directory: Path, workers: int, k3: int, duration_s: float
) -> tuple[float, float, int]:
    """(rover-steps/s with the cluster up, in this process without Dask, tasks)."""
    path = _campaign(directory, seeds=4, task_rovers=TASK_ROVERS, duration_s=duration_s, k3=k3)
    campaign = load_campaign(path)
    tasks = plan(campaign)
    steps = sum(len(t.rows) for t in tasks) * round(duration_s * campaign.config.service.rate_hz)
    with open_client(workers=workers) as client:
        client.submit(sum, [1]).result()  # the workers are up and have imported
        started = time.perf_counter()
        run_campaign(campaign, directory / f"out-{workers}", client)
        wall_s = time.perf_counter() - started
    started = time.perf_counter()
    for task in tasks:
        gain_grid.evaluate(campaign.config, campaign.scenarios[task.scenario], task.rows)
    local_s = time.perf_counter() - started
    return steps / wall_s, steps / local_s, len(tasks)


def _overhead_s(directory: Path) -> float:
    """Wall time per one-rover, one-period task (2 workers, the cluster up)."""
    path = _campaign(directory, seeds=1, task_rovers=1, duration_s=0.01, k3=20)
    campaign = load_campaign(path)
    count = len(plan(campaign))
    with open_client(workers=2) as client:
        client.submit(sum, [1]).result()
        started = time.perf_counter()
        run_campaign(campaign, directory / "out-overhead", client)
        return (time.perf_counter() - started) / count


def run(quick: bool = False) -> list[Row]:
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        for workers in (1,) if quick else (1, 2):
            cluster, local, tasks = _throughput(
                directory, workers, k3=2 if quick else 20, duration_s=2.0 if quick else 20.0
            )
            label = f"aperiodic 100 Hz, {tasks} tasks of {TASK_ROVERS} rovers, {workers} worker(s)"
            rows.append(Row("campaign_scaling", f"{label}: throughput", cluster, "rover-steps/s"))
            rows.append(
                Row("campaign_scaling", f"{label}: same rows in-process", local, "rover-steps/s")
            )
        if not quick:
            overhead = _overhead_s(directory)
            rows.append(Row("campaign_scaling", "one-rover task, 2 workers", overhead * 1e3, "ms"))
    return rows


if __name__ == "__main__":
    import sys

    report(run("--quick" in sys.argv), "campaign_scaling")
