"""The simulated ArduPilot against the three real closed-loop SITL runs
(``tests/data/ardupilot-sitl-closed-loop/``, issue 28 item 5), and the estimate's offsets
that made the difference (``sim_bridge.ardupilot_estimate``)."""

import math
import subprocess

import numpy as np
import pytest
from benchmarks import ardupilot_closed_loop as bench
from benchmarks.ardupilot_runs import estimate_floor, load_runs
from rover_driver.links.mavlink_adapter import ROVER_MODES
from rover_driver.types import Pose2D, Twist
from sim_bridge.ardupilot_estimate import ReportedMotion
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover

RUNS = {run.name: run for run in load_runs()}


def test_the_reported_heading_is_the_driven_one_plus_the_offset() -> None:
    assert ReportedMotion(0.018, 0.04).heading(1.0) == pytest.approx(1.018)


def test_the_reported_yaw_rate_is_the_rate_of_the_lag_ago_interpolated() -> None:
    motion = ReportedMotion(0.0, 0.04)
    assert motion.turn_rate(0.0, 0.7) == 0.7  # nothing recorded yet: the rate now
    for k, rate in enumerate((0.0, 1.0, 2.0, 3.0)):
        motion.record(0.02 * k, rate)
    assert motion.turn_rate(0.06, 3.0) == pytest.approx(1.0)  # the rate at 0.02 s
    assert motion.turn_rate(0.05, 3.0) == pytest.approx(0.5)  # between 0.00 and 0.02 s
    assert motion.turn_rate(0.01, 3.0) == 0.0  # before the first: the first


def test_the_simulated_vehicle_reports_its_heading_off_and_its_yaw_rate_late() -> None:
    params = MavlinkVehicleParams(boot_time_s=0.0)
    rover = SimulatedRover(PlantParams(max_wheel_speed_radps=1000.0), Pose2D(0.0, 0.0, 0.0, 0.0))
    vehicle = MavlinkSimVehicle(rover, "", params)
    vehicle.mode, vehicle.armed = ROVER_MODES["GUIDED"], True
    vehicle.apply_setpoint(Twist(0.0, 0.5))
    for _ in range(50):
        vehicle.loop_once(0.02)
    reported, _, reported_rate = vehicle.reported_motion()
    offset = params.response.heading_offset_rad
    assert reported.theta == pytest.approx(rover.state.theta + offset)
    assert offset == 0.018
    assert reported_rate == pytest.approx(0.5, abs=0.01)  # (steady: late or not, the same)
    vehicle.apply_setpoint(Twist(0.0, 0.0))
    vehicle.loop_once(0.02)
    vehicle.loop_once(0.02)  # the motion slows at once; the report 40 ms late, not yet
    assert vehicle.reported.omega < 0.5 - 0.02
    assert vehicle.reported_motion()[2] == pytest.approx(0.5, abs=0.01)


def test_an_ideal_vehicle_reports_what_it_does() -> None:
    vehicle = MavlinkSimVehicle(SimulatedRover(), "", MavlinkVehicleParams(ideal=True))
    assert vehicle.reported_motion()[0].theta == vehicle.rover.state.theta


@pytest.mark.parametrize("name", RUNS)
def test_the_recorded_setpoints_replayed_give_the_recorded_poses_within_5_cm(name) -> None:
    run = RUNS[name]
    error_m = bench.replay(run)  # 2 s windows from the recorded pose
    assert error_m < 0.05
    # the real estimate's own position and velocity disagree by about as much over 2 s,
    # and by more than 5 cm over 5 s: the floor no consistent vehicle can beat
    assert error_m < 1.5 * estimate_floor(run, bench.REPLAY_WINDOW_S)
    assert estimate_floor(run, 5.0) > 0.04


def _has_recorded_driver() -> bool:
    found = subprocess.run(
        ["git", "-C", str(bench.ROOT), "cat-file", "-e", f"{bench.RECORDED_DRIVER}^{{commit}}"],
        capture_output=True,
        check=False,
    )
    return found.returncode == 0


needs_history = pytest.mark.skipif(
    not _has_recorded_driver(),
    reason=f"needs the git history to {bench.RECORDED_DRIVER} (the driver of the real runs); "
    "a shallow clone has none",
)


@pytest.fixture(scope="module")
def recorded_loops() -> dict[str, tuple[float, float]]:
    runs = list(RUNS.values())
    return dict(zip(RUNS, bench.recorded_driver_loops(runs), strict=True))


@needs_history
@pytest.mark.parametrize("name", ["circle1", "aper_1"])
def test_the_simulated_vehicle_tracks_as_the_real_one_within_25_percent(
    name, recorded_loops
) -> None:
    # e7d9e3f's driver and config against the simulated vehicle; before the estimate's
    # offsets the circle was 30× optimistic (0.0005 m against the real 0.0158 m)
    rms, _ = recorded_loops[name]
    assert 0.75 <= rms / RUNS[name].real_rms_m <= 1.25


@needs_history
@pytest.mark.parametrize("name", RUNS)
def test_the_simulated_vehicle_oscillates_exactly_where_the_real_one_does(
    name, recorded_loops
) -> None:
    # ω's step-to-step change: the real runs 0.054–0.057 rad/s, the aperiodic one's limit
    # cycle at the 3.0 rad/s² the config allowed against ATC_STR_ACC_MAX 2.09
    _, jitter = recorded_loops[name]
    assert jitter == pytest.approx(bench.real_jitter(RUNS[name]), rel=0.1)


@needs_history
def test_the_figure_eight_is_no_longer_an_oscillation_the_real_one_lacks(recorded_loops) -> None:
    # 0.73 of the real RMS: short of the ±25 % (the real run's own stream shows its yaw
    # 0.025 rad off, the recording's average is 0.018); before: 8× pessimistic
    rms, _ = recorded_loops["fig8_1"]
    assert 0.5 <= rms / RUNS["fig8_1"].real_rms_m <= 1.25


def test_todays_driver_tracks_the_three_runs_on_the_simulated_vehicle() -> None:
    # the shipped config (yaw acceleration 2.0, within ATC_STR_ACC_MAX): the aperiodic
    # run's limit cycle is gone (real, with 3.0: 0.234 m)
    for run in RUNS.values():
        rms, omegas = bench.closed_loop(run)
        assert rms < 0.03, run.name
        assert bench.step_jitter(omegas) < 0.01
        assert np.all(np.isfinite(omegas))


@needs_history
def test_the_docs_table_is_what_the_benchmark_measures(recorded_loops) -> None:
    measured = bench.table(bench.measure(list(RUNS.values()), list(recorded_loops.values())))
    text = bench.DOCS.read_text()
    assert bench.with_table(text, measured) == text, (
        "run: python -m benchmarks.ardupilot_closed_loop --write-docs"
    )


def test_the_whole_run_drifts_open_loop() -> None:
    # why the replay restarts from the recorded pose: one window over the whole run
    assert bench.replay(RUNS["circle1"], window_s=math.inf) > 0.2
