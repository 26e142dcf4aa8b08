"""Campaigns: a gain grid × scenarios × seeds, as tasks on a Dask cluster.

A campaign file (TOML) names the driver config, the grid, the seeds, the scenarios and
the task size::

    config = "../configs/paper-aperiodic.toml"  # relative to this file; none: defaults
    seeds = 2                                   # noise seeds per combination and scenario
    task_rovers = 2000                          # rovers per task (one batch pass or a few)
    duration_s = 0                              # 0: the config's [trajectory] duration_s
    [grid]
    k3 = [2.0, 12.0, 6]                         # start, stop, count (as sweep's --grid)
    [[scenario]]
    name = "50 Hz, 20 ms late"
    rate_hz = 50.0
    pose_latency_s = 0.02
    disturbance = { omega_sine_amplitude_radps = 0.4 }

:func:`plan` cuts it into :class:`Task` s — one scenario, at most ``task_rovers`` rows of
(combination, gains, seed) — and :func:`run_campaign` runs them on a
``distributed.Client`` (an embedded ``LocalCluster`` or a scheduler's address:
:func:`open_client`), each task :func:`~rover_driver.app.gain_grid.evaluate` on a worker,
retried ``retries`` times when it fails (a worker that dies is rescheduled by Dask
itself). Each finished task is written to ``OUT/tasks/<key>.csv`` at once (atomically), so
a re-run skips what is on disk; ``OUT/campaign.json`` fingerprints the campaign, and
another campaign's directory is refused. At the end every row goes to
``OUT/campaign.csv`` (a ``scenario`` column first) and :func:`robustness` makes
``OUT/robustness.csv``: per combination the mean, median, 90th percentile and worst RMS
error over every scenario and seed, the scenario of the worst, and the scenarios it wins,
ties and loses against the baseline — the config's own gains, run beside the grid as
combination -1.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rover_driver.app import gain_grid
from rover_driver.app.config import Config, config_as_dict, load_config
from rover_driver.app.gain_grid import Row, Scenario
from rover_driver.control.batch import BatchGains
from rover_driver.control.drivetrain import DrivetrainParams
from rover_driver.errors import ConfigError, OverrideError, RoverError, UsageError
from rover_driver.extras import need
from rover_driver.params import load_toml, param, parse_section

#: the scenario used when a campaign names none
NOMINAL = Scenario()


@dataclass(frozen=True, slots=True)
class CampaignParams:
    """The scalar keys of a campaign file."""

    config: str = param("", description="the driver config, relative to the campaign file")
    seeds: int = param(1, ge=1, le=1000, description="noise seeds per combination")
    task_rovers: int = param(
        2000, ge=1, le=1_000_000, description="rovers per task (the batch simulator's pass)"
    )
    duration_s: float = param(
        0.0, unit="s", ge=0.0, le=1e5, description="0: the config's [trajectory] duration_s"
    )
    retries: int = param(2, ge=0, le=20, description="times a failed task is run again")
    max_runs: int = param(
        gain_grid.MAX_RUNS,
        ge=1,
        le=1_000_000_000,
        description="refuse a campaign of more runs (grid points × scenarios × seeds) than "
        "this, before anything is allocated",
    )


@dataclass(frozen=True, slots=True)
class ScenarioParams:
    """One ``[[scenario]]`` table (``disturbance`` is read apart: a table of numbers)."""

    name: str = param("nominal", description="how tables name the scenario")
    rate_hz: float = param(0.0, unit="Hz", ge=0.0, le=10_000.0, description="0: the config's")
    pose_latency_s: float = param(0.0, unit="s", ge=0.0, le=1.0, description="poses this late")
    start_offset_m: float = param(
        0.0, unit="m", ge=-1000.0, le=1000.0, description="start left of the path's start"
    )
    start_heading_offset_rad: float = param(
        0.0, unit="rad", ge=-math.pi, le=math.pi, description="... heading off the path's"
    )
    score_after_s: float = param(0.0, unit="s", ge=0.0, le=1e5, description="scored from here")


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign: the config, the grid, the scenarios, the seeds, the task size."""

    config: Config
    grid: dict[str, np.ndarray]
    scenarios: list[Scenario]
    seeds: int = 1
    task_rovers: int = 2000
    retries: int = 2
    source: str = "<campaign>"

    def fingerprint(self) -> str:
        """A hash of everything that decides the results (not the task size or retries)."""
        payload = {
            "config": config_as_dict(self.config),
            "grid": {name: values.tolist() for name, values in self.grid.items()},
            "scenarios": [asdict(s) for s in self.scenarios],
            "seeds": self.seeds,
        }
        text = json.dumps(payload, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One unit of work: ``rows`` of one scenario. ``key`` names its file and its future."""

    key: str
    scenario: int
    rows: list[Row] = field(repr=False)


def load_campaign(path: Path | str) -> Campaign:
    """Read and check a campaign file (ConfigError naming the file and key)."""
    path = Path(path)
    table = load_toml(path)
    source = str(path)
    scalars = {k: v for k, v in table.items() if k not in ("grid", "scenario")}
    params = parse_section(CampaignParams, scalars, source, "campaign")
    overrides = [f"trajectory.duration_s={params.duration_s!r}"] if params.duration_s else []
    config_file = (path.parent / params.config) if params.config else None
    try:
        config = load_config(config_file, overrides)
    except OverrideError as exc:  # the campaign file's duration_s: a config error, exit 1
        raise ConfigError(f"{source}: {exc}") from None
    grid = _grid(table.get("grid"), source)
    raw = table.get("scenario", [])
    if not isinstance(raw, list) or not all(isinstance(item, dict) for item in raw):
        raise ConfigError(f"{source}: [[scenario]] must be a list of tables")
    scenarios = [_scenario(item, source, i, config) for i, item in enumerate(raw)] or [NOMINAL]
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ConfigError(f"{source}: [[scenario]] names must differ: {names}")
    try:
        gain_grid.refuse_too_many_runs(
            grid,
            len(scenarios) * params.seeds,
            params.max_runs,
            f"{source}: [grid]",
            "fewer values, or raise max_runs",
        )
    except UsageError as exc:
        raise ConfigError(str(exc)) from None
    return Campaign(
        config, grid, scenarios, params.seeds, params.task_rovers, params.retries, source
    )


def _grid(table: object, source: str) -> dict[str, np.ndarray]:
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{source}: [grid] needs at least one gain = [start, stop, count]")
    grid: dict[str, np.ndarray] = {}
    for name, spec in table.items():
        where = f"{source}: [grid] {name} = {spec!r}"
        if not (isinstance(spec, list) and len(spec) == 3 and isinstance(spec[2], int)):
            raise ConfigError(f"{where}: expected [start, stop, count]")
        try:
            grid_field, values = gain_grid.grid_axis(
                name, float(spec[0]), float(spec[1]), spec[2], where
            )
        except (UsageError, TypeError, ValueError) as exc:
            raise ConfigError(str(exc)) from None
        grid[grid_field] = values
    return grid


def _scenario(table: dict[str, Any], source: str, index: int, config: Config) -> Scenario:
    section = f"scenario {index + 1}"
    items = {k: v for k, v in table.items() if k not in ("disturbance", "drivetrain")}
    p = parse_section(ScenarioParams, items, source, section)
    disturbance = table.get("disturbance", {})
    if not isinstance(disturbance, dict):
        raise ConfigError(f"{source}: [{section}] disturbance must be a table of numbers")
    values: dict[str, float] = {}
    for key, value in disturbance.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: [{section}] disturbance.{key} = {value!r}: a number")
        values[key] = float(value)
    drivetrain = table.get("drivetrain", {})
    if not isinstance(drivetrain, dict):
        raise ConfigError(f"{source}: [{section}] drivetrain must be a table")
    offset = p.start_offset_m, p.start_heading_offset_rad
    scenario = Scenario(
        p.name,
        p.rate_hz or None,
        p.pose_latency_s,
        offset if any(offset) else None,
        p.score_after_s,
        values,
        parse_section(DrivetrainParams, drivetrain, source, f"{section}.drivetrain"),
    )
    try:
        gain_grid.check_scenario(scenario, config, f"{source}: [{section}]")
    except UsageError as exc:
        raise ConfigError(str(exc)) from None
    return scenario


#: the combination index of the baseline: the config's own gains, run beside the grid
BASELINE = -1
#: a combination's scenario mean within this of the baseline's is a tie (as the suite's)
TIE_M = 1e-4


def baseline_gains(campaign: Campaign) -> dict[str, float]:
    """The config's own values of the grid's gains (what the grid is compared with)."""
    uniform = BatchGains.uniform(campaign.config.controller, 1)
    return {name: float(getattr(uniform, name)[0]) for name in campaign.grid}


def plan(campaign: Campaign) -> list[Task]:
    """Every (scenario, rows) task of the campaign, in a fixed order and with fixed keys:
    the baseline's rows (combination :data:`BASELINE`) first, then the grid's."""
    points = [(BASELINE, baseline_gains(campaign)), *gain_grid.combinations(campaign.grid)]
    rows: list[Row] = [(i, values, seed) for i, values in points for seed in range(campaign.seeds)]
    size = campaign.task_rovers
    return [
        Task(f"s{s:03d}-t{begin // size:06d}", s, rows[begin : begin + size])
        for s in range(len(campaign.scenarios))
        for begin in range(0, len(rows), size)
    ]


def run_task(config: Config, scenario: Scenario, rows: list[Row]) -> list[dict[str, float]]:
    """What a worker runs: the rows under the scenario (the same code as ``sweep``)."""
    return gain_grid.evaluate(config, scenario, rows)


#: how often the campaign's loop looks for a stop request while no task is ready (s)
_STOP_POLL_S = 0.05
#: Dask's logging says warnings and errors only; workers start from a forkserver (see
#: _start_workers_deaf_to_ctrl_c)
_DASK_CONFIG = {
    "logging": {"distributed": "warning"},
    "distributed.worker.multiprocessing-method": "forkserver",
}


def _start_workers_deaf_to_ctrl_c() -> None:
    """Start multiprocessing's forkserver with SIGINT ignored, so that every worker process
    forked from it ignores SIGINT too (the forkserver gives its children its own
    disposition). A terminal's Ctrl-C reaches the whole process group: the workers printed
    27–72 lines of KeyboardInterrupt tracebacks (issue 27). This process alone takes it and
    closes the cluster; the workers end with it (distributed's workers exit when their parent
    does). Ignored only while the forkserver starts, a fraction of a second, and only where
    signals can be handled (the main thread); a forkserver already running is kept."""
    import multiprocessing.forkserver  # noqa: PLC0415

    from distributed.utils import get_mp_context  # noqa: PLC0415

    # distributed's forkserver preload (itself, numpy, ...), set before the server starts
    get_mp_context()  # type: ignore[no-untyped-call]
    if threading.current_thread() is not threading.main_thread():
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _ctrl_c_held() -> Iterator[list[int]]:
    """Hold a Ctrl-C (SIGINT) while the embedded cluster starts and say whether one came: a
    cluster interrupted half-way up closes with pages of tracebacks (its workers' start-up
    pipes gone, distributed's exit hook asserting on a worker still starting). Where signals
    cannot be handled (not the main thread), nothing is held."""
    pressed: list[int] = []
    main_thread = threading.current_thread() is threading.main_thread()
    if not main_thread or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield pressed  # (a command's stop path has SIGINT: it only sets a flag)
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, previous)


def _quiet_cancelled_tasks() -> None:
    """Run on each worker: a task cancelled because the campaign stops ("Async instruction
    ... ended with CancelledError") is not a warning (the forkserver loaded distributed, and
    set its loggers, before the campaign's logging config could reach it)."""
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)


#: the loggers of the libraries that report a cluster closing under them
_CLOSING_LOGGERS = ("distributed", "tornado", "asyncio")


def _quiet_dask_closing() -> None:
    """The campaign stops on purpose: while the cluster closes after it, what Dask, tornado
    and asyncio say about the workers it stops (killed after Dask's 4 s grace, a heartbeat
    to a scheduler already gone, with its traceback) is not news: the tasks done are on
    disk. Here and, sent without waiting, on every worker. Dask logs some of these races at
    CRITICAL (the scheduler's "Closed comm ... while trying to write" to the client that just
    left): above it, nothing."""
    for name in _CLOSING_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


async def _quiet_worker_closing() -> None:
    """:func:`_quiet_dask_closing` on a worker (a coroutine: Dask runs it without waiting)."""
    _quiet_dask_closing()


@contextlib.contextmanager
def _quiet_when_interrupted() -> Iterator[None]:
    """A KeyboardInterrupt (a command without a stop path, e.g. ``report``): as a stop."""
    try:
        yield
    except KeyboardInterrupt:
        _quiet_dask_closing()
        raise


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (``tcp://HOST:8786``),
    or of an embedded ``LocalCluster`` on 127.0.0.1 with ``workers`` single-threaded
    worker processes (default: one per core), no dashboard. Dask's own logging (the
    workers' too) says warnings and errors only."""
    dask = need("dask", "campaign", "a campaign")  # only campaigns need Dask
    dask.config.set(_DASK_CONFIG)  # before distributed loads: it sets its loggers on import
    need("distributed", "campaign", "a campaign")
    from distributed import Client, LocalCluster  # noqa: PLC0415

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")  # type: ignore[no-untyped-call]
        except OSError as exc:
            raise RoverError(f"--scheduler {scheduler}: cannot connect: {exc}") from exc
        with client:
            yield client
        return
    count = workers or os.cpu_count() or 1
    _start_workers_deaf_to_ctrl_c()
    with _ctrl_c_held() as pressed:
        cluster = LocalCluster(  # type: ignore[no-untyped-call]  # (distributed's annotations)
            n_workers=count,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # the scheduler serves its health routes even without a dashboard: on every
            # interface at 8787 unless told (a warning when 8787 is taken): loopback, any port
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )
    with (
        cluster,
        Client(cluster) as client,  # type: ignore[no-untyped-call]
        _quiet_when_interrupted(),  # innermost: quiet before the client and cluster close
    ):
        if pressed:  # Ctrl-C while the cluster started: taken now that it can close cleanly
            raise KeyboardInterrupt
        client.run(_quiet_cancelled_tasks)
        yield client


@dataclass
class CampaignResult:
    tasks: int  # in the plan
    run: int  # submitted this time (the rest were on disk)
    rows: list[dict[str, Any]]
    failed: dict[str, str]  # task key → its error, after the retries
    directory: Path
    robust: list[dict[str, Any]]  # robustness(): per combination, most robust first
    stopped: bool = False  # a stop request ended it early; the tasks done are on disk


def run_campaign(
    campaign: Campaign,
    directory: Path,
    client: Any,
    *,
    on_done: Callable[[int, int], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> CampaignResult:
    """Run every task not on disk in ``directory`` yet on ``client``; write each as it
    finishes, then the combined table and the robustness table. ``on_done(done, total)``
    is called after each task (progress). When ``stop()`` turns true (a stop request: the
    command's signal path sets it, never an exception raised inside Dask) the tasks not
    done are cancelled and the result says ``stopped``; those done stay on disk."""
    from distributed import as_completed  # noqa: PLC0415

    tasks_dir = directory / "tasks"
    _claim(directory, campaign)
    tasks = plan(campaign)
    done = {path.stem for path in tasks_dir.glob("*.csv")}
    todo = [task for task in tasks if task.key not in done]
    # (the config travels with each task, a few kB: scattered data dies with its worker)
    futures = {
        client.submit(
            run_task,
            campaign.config,
            campaign.scenarios[task.scenario],
            task.rows,
            key=f"rover-campaign-{campaign.fingerprint()}-{task.key}",
            retries=campaign.retries,
            pure=False,
        ): task
        for task in todo
    }
    failed: dict[str, str] = {}
    finished = len(tasks) - len(todo)
    pending = as_completed(futures)  # type: ignore[no-untyped-call]
    while not pending.is_empty():  # type: ignore[no-untyped-call]
        if stop is not None and stop():
            _quiet_dask_closing()
            client.run(_quiet_worker_closing, wait=False)
            client.cancel(list(futures))
            return CampaignResult(len(tasks), len(todo), [], failed, directory, [], stopped=True)
        if not pending.has_ready():  # type: ignore[no-untyped-call]
            time.sleep(_STOP_POLL_S)
            continue
        future = next(pending)
        task = futures[future]
        try:
            task_rows = future.result()
        except Exception as exc:  # its own error after the retries, or Dask's: a worker it
            # killed each time (KilledWorker), a cancelled task
            failed[task.key] = f"{type(exc).__name__}: {exc}"
        else:
            _write_task(tasks_dir / f"{task.key}.csv", task_rows, campaign)
        finished += 1
        if on_done is not None:
            on_done(finished, len(tasks))
    rows = [] if failed else _gather(tasks_dir, tasks, campaign)
    names = list(campaign.grid)
    robust = robustness(rows, names)
    if rows:
        gain_grid.write_csv(directory / "campaign.csv", rows, names, leading=("scenario",))
        _write_robustness(directory / "robustness.csv", robust, names)
    return CampaignResult(len(tasks), len(todo), rows, failed, directory, robust)


def _claim(directory: Path, campaign: Campaign) -> None:
    """Mark ``directory`` as this campaign's, refusing another campaign's."""
    marker = directory / "campaign.json"
    fingerprint = campaign.fingerprint()
    if marker.exists():
        try:
            recorded = json.loads(marker.read_text(encoding="utf-8")).get("fingerprint")
        except (OSError, ValueError, AttributeError) as exc:
            raise RoverError(f"{marker}: unreadable ({exc}); use another -o") from exc
        if recorded != fingerprint:
            raise UsageError(
                f"{directory} holds the results of another campaign (fingerprint "
                f"{recorded}, this one {fingerprint}): use another -o or delete it"
            )
        return
    try:
        (directory / "tasks").mkdir(parents=True, exist_ok=True)
        marker.write_text(
            json.dumps({"fingerprint": fingerprint, "source": campaign.source}), encoding="utf-8"
        )
    except OSError as exc:
        raise RoverError(f"{directory}: cannot write the campaign's results: {exc}") from exc


def _write_task(path: Path, rows: Sequence[Mapping[str, float]], campaign: Campaign) -> None:
    """A finished task's rows, written whole or not at all (a temporary file renamed)."""
    temporary = path.with_suffix(".tmp")
    gain_grid.write_csv(temporary, rows, list(campaign.grid))
    os.replace(temporary, path)


def _gather(tasks_dir: Path, tasks: Sequence[Task], campaign: Campaign) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for task in tasks:
        name = campaign.scenarios[task.scenario].name
        with (tasks_dir / f"{task.key}.csv").open(newline="", encoding="utf-8") as handle:
            for row in csv.DictReader(handle):
                parsed: dict[str, Any] = {"scenario": name}
                parsed.update({k: float(v) for k, v in row.items()})
                parsed["combination"] = int(parsed["combination"])
                parsed["seed"] = int(parsed["seed"])
                rows.append(parsed)
    return rows


ROBUSTNESS_COLUMNS = (
    "runs",
    "mean_rms_m",
    "median_rms_m",
    "p90_rms_m",
    "worst_rms_m",
    "worst_scenario",
    "worst_max_error_m",
    "wins",
    "ties",
    "losses",
)


def _verdict(mean_m: float, baseline_m: float) -> str:
    """A scenario won, tied or lost against the baseline (non-finite: lost)."""
    if not math.isfinite(mean_m):
        return "loss"
    if math.isfinite(baseline_m) and abs(mean_m - baseline_m) <= TIE_M:
        return "tie"
    return "win" if not math.isfinite(baseline_m) or mean_m < baseline_m else "loss"


def _scenario_means(runs: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """A combination's mean RMS error in each scenario (over the seeds)."""
    by_scenario: dict[str, list[float]] = {}
    for run in runs:
        by_scenario.setdefault(str(run["scenario"]), []).append(float(run["rms_error_m"]))
    return {name: float(np.mean(values)) for name, values in by_scenario.items()}


def robustness(rows: Sequence[Mapping[str, Any]], names: Sequence[str]) -> list[dict[str, Any]]:
    """Per combination, over every scenario and seed: the mean, median, 90th percentile
    and worst RMS error, the scenario of the worst, the worst max error, and against the
    baseline (the config's gains) the scenarios won, tied (within 0.1 mm) and lost by the
    mean over the seeds; the most robust (lowest worst) first."""
    by_combination: dict[int, list[Mapping[str, Any]]] = {}
    for row in rows:
        by_combination.setdefault(int(row["combination"]), []).append(row)
    baseline = _scenario_means(by_combination.get(BASELINE, []))
    table = []
    for combination, runs in by_combination.items():
        rms = np.array([float(r["rms_error_m"]) for r in runs])
        worst = runs[int(np.argmax(rms))]
        means = _scenario_means(runs)
        verdicts = [_verdict(means[s], baseline[s]) for s in means if s in baseline]
        table.append(
            {
                "combination": combination,
                **{name: runs[0][name] for name in names},
                "runs": len(runs),
                "mean_rms_m": float(np.mean(rms)),
                "median_rms_m": float(np.median(rms)),
                "p90_rms_m": float(np.percentile(rms, 90)),
                "worst_rms_m": float(rms.max()),
                "worst_scenario": worst["scenario"],
                "worst_max_error_m": max(float(r["max_error_m"]) for r in runs),
                "wins": verdicts.count("win"),
                "ties": verdicts.count("tie"),
                "losses": verdicts.count("loss"),
            }
        )
    return sorted(table, key=lambda r: (r["worst_rms_m"], r["combination"]))


def _write_robustness(path: Path, table: Sequence[Mapping[str, Any]], names: Sequence[str]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=["combination", *names, *ROBUSTNESS_COLUMNS])
        writer.writeheader()
        writer.writerows(table)
