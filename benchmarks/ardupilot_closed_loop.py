"""The simulated ArduPilot against the real one in closed loop
(``python -m benchmarks.ardupilot_closed_loop [--write-docs]``).

The data: the three real runs of :mod:`benchmarks.ardupilot_runs` (rover-driver e7d9e3f
against ArduPilot Rover 4.8 SITL). Per run, two comparisons:

* **closed loop**: the run's trajectory against the simulated vehicle
  (:class:`~sim_bridge.mavlink_node.MavlinkSimVehicle` with its defaults, no connection) in
  virtual time with the real run's timing: the vehicle loop at 50 Hz, poses at 40 Hz
  (20/20/20/40 ms) arriving ``LATENCY_MS`` after the loop, the driver's 50 Hz loop
  ``DRIVER_PHASE_MS`` after the vehicle's (the real runs' pose ages: 2 / 22 / 42 ms), its
  pose ages honest, each setpoint used by the next vehicle loop; the same RMS metric as the
  real run's. Twice: with the controller and config that drove the real runs (e7d9e3f's
  ``rover_driver`` and ``configs/``, taken from git and run in a child process: the fair
  comparison, the *ratio*), and with today's driver and shipped config (what a user of the
  simulator gets; the real vehicle would now plan within its ATC_STR_ACC_MAX, so the
  aperiodic run's limit cycle is gone).
* **replay**: the recorded setpoints played into the simulated vehicle at their arrival,
  its reported position against the recorded one, the vehicle placed at the recorded pose
  every ``REPLAY_WINDOW_S`` (its speed and turn rate as its controllers built them from the
  setpoints). Beside it the *floor*: the real estimate's own position and velocity
  disagree, so even the recorded velocity integrated over the same windows misses the
  recorded positions by that much (:func:`benchmarks.ardupilot_runs.estimate_floor`); and
  the drift of one window over the whole run.

The simulated vehicle's fits use the open-loop recording with ground truth
(``../shared/data/ardupilot-rover-skid/``) only: every figure here is on data no fit used.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rover_driver.app.config import load_config
from rover_driver.cli.simulate import setup_from_config
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.cycle import ControlCycle
from rover_driver.types import Pose2D, Twist
from sim_bridge.calibration import guided_vehicle
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle

from benchmarks.ardupilot_runs import (
    ROOT,
    SCORE_AFTER_S,
    SETPOINT_LATENCY_MS,
    Run,
    estimate_floor,
    load_runs,
)
from benchmarks.common import Row, report

CONFIG = ROOT / "configs" / "ardupilot-sitl.toml"
DOCS = ROOT / "docs" / "mavlink.md"
NAME = "ardupilot_closed_loop"
#: the commit whose driver made the real runs
RECORDED_DRIVER = "e7d9e3f"
VEHICLE_LOOP_MS = 20
STREAM_MS = (20, 20, 20, 40)  # a 40 Hz stream out of a 50 Hz loop
LATENCY_MS = 2
DRIVER_PHASE_MS = 3
REPLAY_WINDOW_S = 2.0
#: how long the replay drives the vehicle before its first window
WARM_UP_S = 1.0


# --- the simulated vehicle, stepped in virtual time ---------------------------------------


def closed_loop(
    run: Run, params: MavlinkVehicleParams | None = None, config: Path = CONFIG
) -> tuple[float, np.ndarray]:
    """The run's trajectory with ``config`` against the simulated vehicle, in virtual time
    with the real run's timing: (RMS for trajectory t > 10 s, the ω commanded then)."""
    cfg = load_config(config, run.overrides)
    setup = setup_from_config(cfg, vehicle_limits=True)
    period_ms = round(1000.0 / cfg.service.rate_hz)
    cycle = ControlCycle(setup.trajectory, cfg.controller, cfg.vehicle, period_ms / 1000.0)
    vehicle = guided_vehicle(Pose2D(0.0, *run.start), params)
    in_flight: deque[tuple[int, Pose2D]] = deque()
    setpoints: deque[tuple[int, Twist]] = deque()
    pose: Pose2D | None = None
    t0_s: float | None = None
    last_s: float | None = None
    next_pose_ms, stream_index = 0, 0
    errors, omegas = [], []
    for t_ms in range(round((setup.duration_s + 2.0) * 1000)):
        if t_ms % VEHICLE_LOOP_MS == 0:
            while setpoints and setpoints[0][0] <= t_ms:
                vehicle.apply_setpoint(setpoints.popleft()[1])
            vehicle.loop_once(VEHICLE_LOOP_MS / 1000.0)
            if t_ms >= next_pose_ms:
                reported, _, _ = vehicle.reported_motion()
                in_flight.append((t_ms + LATENCY_MS, reported))
                next_pose_ms += STREAM_MS[stream_index % len(STREAM_MS)]
                stream_index += 1
        if t_ms % period_ms != DRIVER_PHASE_MS:
            continue
        while in_flight and in_flight[0][0] <= t_ms:
            pose = in_flight.popleft()[1]
        if pose is None:
            continue
        now_s = t_ms / 1000.0
        if t0_s is None:
            t0_s = pose.t
            cycle.restart()
        trajectory_t = pose.t - t0_s
        if trajectory_t >= setup.duration_s:
            break
        loop_dt_s = period_ms / 1000.0 if last_s is None else now_s - last_s
        last_s = now_s
        row = cycle.track(now_s, pose, now_s - pose.t, trajectory_t, loop_dt_s)
        setpoints.append((t_ms + SETPOINT_LATENCY_MS, Twist(row.v, row.omega)))
        if trajectory_t > SCORE_AFTER_S and row.x_ref is not None:
            errors.append(math.hypot(row.x - row.x_ref, row.y - row.y_ref))
            omegas.append(row.omega)
    return float(np.sqrt(np.mean(np.square(errors)))), np.asarray(omegas)


def replay(
    run: Run, params: MavlinkVehicleParams | None = None, window_s: float = REPLAY_WINDOW_S
) -> float:
    """RMS distance of the simulated vehicle's reported position from the recorded one,
    the recorded setpoints played in at their arrival, the vehicle placed at the recorded
    pose at the start of every ``window_s`` (``math.inf``: one window, the whole run's dead
    reckoning). Its controllers run on from ``WARM_UP_S`` before the first window, so each
    window starts with the speed and turn rate the setpoints had built up."""
    poses, setpoints = run.poses, run.setpoints
    moving = np.nonzero(np.abs(setpoints[:, 1]) + np.abs(setpoints[:, 2]) > 0.0)[0][0]
    start_s = float(setpoints[moving, 0])
    loop_s = VEHICLE_LOOP_MS / 1000.0
    vehicle = guided_vehicle(Pose2D(0.0, *poses[0, 1:4]), params)
    now = start_s - WARM_UP_S
    next_setpoint = int(np.searchsorted(setpoints[:, 0], now))
    window_end = start_s
    sim: list[tuple[float, float, float]] = []
    squares: list[float] = []
    while now < poses[-1, 0]:
        if now >= window_end - 1e-9:
            _score(sim, poses, squares)
            _place(vehicle, poses, now)
            sim = []
            window_end = now + window_s
        while next_setpoint < len(setpoints) and setpoints[next_setpoint, 0] <= now:
            vehicle.apply_setpoint(Twist(*setpoints[next_setpoint, 1:]))
            next_setpoint += 1
        vehicle.loop_once(loop_s)
        now += loop_s
        reported, _, _ = vehicle.reported_motion()
        sim.append((now, reported.x, reported.y))
    _score(sim, poses, squares)
    return float(np.sqrt(np.mean(squares)))


#: how long the replay drives the vehicle before its first window
WARM_UP_S = 1.0


def _place(vehicle: MavlinkSimVehicle, poses: np.ndarray, t: float) -> None:
    """Move the vehicle so that it reports the recorded pose at ``t``; its speed and turn
    rate stay as its controllers have them."""
    x, y, theta = (float(np.interp(t, poses[:, 0], poses[:, k])) for k in (1, 2, 3))
    reported, _, _ = vehicle.reported_motion()
    state = vehicle.rover.state
    turn = wrap_to_pi(theta - reported.theta)
    vehicle.rover.state = dataclasses.replace(state, x=x, y=y, theta=state.theta + turn)


def _score(
    sim: Sequence[tuple[float, float, float]], poses: np.ndarray, squares: list[float]
) -> None:
    """The squared distances of a window's reported positions from the recorded ones."""
    if len(sim) < 2:
        return
    t, x, y = np.asarray(sim).T
    inside = (poses[:, 0] > t[0]) & (poses[:, 0] <= t[-1])
    dx = np.interp(poses[inside, 0], t, x) - poses[inside, 1]
    dy = np.interp(poses[inside, 0], t, y) - poses[inside, 2]
    squares.extend((dx**2 + dy**2).tolist())


# --- the table ----------------------------------------------------------------------------


def step_jitter(omegas: np.ndarray) -> float:
    """RMS of ω's step-to-step change (rad/s): an ω oscillation shows here."""
    return float(np.sqrt(np.mean(np.diff(omegas) ** 2))) if len(omegas) > 1 else 0.0


def real_jitter(run: Run) -> float:
    """The real run's ω step-to-step change over its setpoints (trajectory t > 10 s)."""
    moving = np.nonzero(np.abs(run.setpoints[:, 1]) > 0.0)[0][0]
    after = run.setpoints[:, 0] > run.setpoints[moving, 0] + SCORE_AFTER_S
    return step_jitter(run.setpoints[after, 2])


def closed_loops(runs: Sequence[Run], config: Path = CONFIG) -> list[tuple[float, float]]:
    """(RMS, ω jitter) of each run's closed loop with ``config``."""
    results = []
    for run in runs:
        rms, omegas = closed_loop(run, config=config)
        results.append((rms, step_jitter(omegas)))
    return results


def recorded_driver_loops(runs: Sequence[Run]) -> list[tuple[float, float]]:
    """:func:`closed_loops` with the controller and config that drove the real runs: their
    ``rover_driver`` and ``configs`` from git (``RECORDED_DRIVER``) ahead of this checkout on
    the path, in a child process. Raises CalledProcessError without that commit."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", RECORDED_DRIVER, "rover_driver", "configs"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        # this checkout's simulated vehicle needs modules the old driver did not have yet:
        # those (and only those: no module of the old driver is replaced) come from here
        for module in (ROOT / "rover_driver").rglob("*.py"):
            there = Path(tmp) / module.relative_to(ROOT)
            if not there.exists():
                there.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(module, there)
        config = Path(tmp) / "configs" / "ardupilot-sitl.toml"
        child = subprocess.run(
            [sys.executable, "-m", "benchmarks.ardupilot_closed_loop", "--child", str(config)],
            env={**os.environ, "PYTHONPATH": os.pathsep.join((tmp, str(ROOT)))},
            cwd=tmp,
            check=True,
            capture_output=True,
            text=True,
        )
    results: list[list[float]] = json.loads(child.stdout.splitlines()[-1])
    assert len(results) == len(runs)
    return [(rms, jitter) for rms, jitter in results]


@dataclass(frozen=True)
class Result:
    run: Run
    recorded_rms_m: float  # e7d9e3f's driver and config against the simulated vehicle
    recorded_jitter_radps: float
    today_rms_m: float  # today's driver and shipped config
    replay_m: float  # REPLAY_WINDOW_S windows
    floor_m: float
    replay_5s_m: float
    floor_5s_m: float
    drift_m: float  # one window over the whole run

    @property
    def ratio(self) -> float:
        return self.recorded_rms_m / self.run.real_rms_m


def measure(
    runs: Sequence[Run], recorded: Sequence[tuple[float, float]] | None = None
) -> list[Result]:
    """Every figure of the table; ``recorded``: :func:`recorded_driver_loops` of ``runs``
    when the caller has them already (it costs a child process)."""
    recorded = recorded_driver_loops(runs) if recorded is None else recorded
    today = closed_loops(runs)
    return [
        Result(
            run,
            rms,
            jitter,
            today_rms,
            replay(run),
            estimate_floor(run, REPLAY_WINDOW_S),
            replay(run, window_s=5.0),
            estimate_floor(run, 5.0),
            replay(run, window_s=math.inf),
        )
        for run, (rms, jitter), (today_rms, _) in zip(runs, recorded, today, strict=True)
    ]


def table(results: Sequence[Result]) -> str:
    """The closed-loop and replay table (markdown)."""
    window = f"{REPLAY_WINDOW_S:g} s"
    lines = [
        "| run | real RMS | simulated, e7d9e3f's driver | ratio | ω jitter real / simulated "
        f"| today's driver, simulated | replay RMS ({window}) | floor ({window}) "
        "| replay / floor (5 s) | drift (whole run) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        lines.append(
            f"| {r.run.name} | {r.run.real_rms_m:.4f} m | {r.recorded_rms_m:.4f} m "
            f"| {r.ratio:.2f} | {real_jitter(r.run):.3f} / {r.recorded_jitter_radps:.3f} rad/s "
            f"| {r.today_rms_m:.4f} m | {r.replay_m:.4f} m | {r.floor_m:.4f} m "
            f"| {r.replay_5s_m:.3f} / {r.floor_5s_m:.3f} m | {r.drift_m:.2f} m |"
        )
    return "\n".join(lines)


#: the markers of the table in the docs (as the config and command-line references')
BEGIN = "<!-- ardupilot-closed-loop:start -->"
END = "<!-- ardupilot-closed-loop:end -->"


def with_table(text: str, table_md: str) -> str:
    """``text`` with the part between the markers replaced by ``table_md``."""
    before, _, after = text.partition(BEGIN)
    _, _, after = after.partition(END)
    return f"{before}{BEGIN}\n{table_md}\n{END}{after}"


def rows(results: Sequence[Result]) -> list[Row]:
    out = []
    for r in results:
        name = r.run.name
        out.append(Row(NAME, f"{name}: simulated / real RMS", r.ratio, "x"))
        out.append(Row(NAME, f"{name}: replay RMS, {REPLAY_WINDOW_S:g} s windows", r.replay_m, "m"))
    return out


def run() -> list[Row]:
    """``python -m benchmarks`` runs this."""
    results = measure(load_runs())
    print(table(results))
    return rows(results)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.ardupilot_closed_loop")
    parser.add_argument(
        "--write-docs", action="store_true", help=f"write the table into {DOCS.name}"
    )
    parser.add_argument("--child", type=Path, metavar="CONFIG", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    runs = load_runs()
    if args.child is not None:  # (in recorded_driver_loops: the old driver on the path)
        print(json.dumps(closed_loops(runs, args.child)))
        return
    results = measure(runs)
    table_md = table(results)
    print(table_md)
    if args.write_docs:
        DOCS.write_text(with_table(DOCS.read_text(), table_md))
        print(f"written into {DOCS}")
    report(rows(results), NAME)


if __name__ == "__main__":
    main()
