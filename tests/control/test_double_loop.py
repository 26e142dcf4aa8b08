"""The double-loop controller: the paper's laws, its section 5 cases, and the full mode."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.control.differentiator import DifferentiatorParams
from rover_driver.control.double_loop import (
    ControllerParams,
    DoubleLoopController,
    heading_gains,
    paper_heading,
    saturation,
    turn_accel_gain_scale,
)
from rover_driver.control.trajectories import Circle, FigureEight, PaperAperiodic, PaperPeriodic
from rover_driver.tracking import summarize
from rover_driver.types import Pose2D, Reference

PAPER = ControllerParams.paper()
#: the full heading law with the paper's gains and none of the extensions: its mechanics
FULL = ControllerParams.paper(mode="full")


def test_the_paper_preset_is_the_papers_gains_and_law() -> None:
    p = ControllerParams.paper()
    assert (p.k1, p.k2, p.k3, p.eta3, p.boundary_layer_rad) == (0.30, 0.30, 3.0, 0.50, 0.10)
    assert p.differentiator.bandwidth_R == 100.0
    assert (p.mode, p.theta_d_dot_source) == ("paper", "differentiator")


def test_the_defaults_are_full_mode_with_its_extensions() -> None:
    p = ControllerParams()
    assert (p.mode, p.k1, p.k2, p.k3, p.eta3) == ("full", 2.0, 2.0, 5.0, 0.25)
    assert p.theta_d_dot_source == "analytic"
    assert p.heading_gain_bound == 0.5 and p.stopping_bound
    assert (p.disturbance_observer_radps, p.disturbance_bound_radps) == (5.0, 0.5)
    assert (p.speed_observer_s, p.pose_filter_s, p.heading_filter_s) == (10.0, 0.3, 0.05)
    assert p.response_monitor and p.divergence_error_m == 2.0
    assert p.pose_age_compensation and p.half_step_lead
    assert p.actuator_delay_s == 0.0  # vehicle-specific: off


def test_one_step_matches_the_equations_worked_by_hand() -> None:
    # pose (1, 2, 0.5), reference (0.5, 1, v=(1, 0.5)):
    #   x_e = 0.5, y_e = 1, u1 = 1 − 0.3·0.5 = 0.85, u2 = 0.5 − 0.3·1 = 0.2
    #   θd = atan(0.2/0.85) = 0.2310907, v = 0.85/cos θd = √(0.85² + 0.2²) = 0.8732125
    #   s3 = 0.5 − 0.2310907 = 0.2689093 > φ, so sat = 1
    #   θ̇d = 0 (differentiator initialised on the first input)
    #   ω = 0 − 3·0.2689093 − 0.5·1 = −1.3067280
    params = ControllerParams.paper(
        differentiator=DifferentiatorParams(initial_state="first_input")
    )
    out = DoubleLoopController(params).step(
        Pose2D(0.0, 1.0, 2.0, 0.5), Reference(0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0), 0.01
    )
    assert (out.x_e, out.y_e, out.u1, out.u2) == pytest.approx((0.5, 1.0, 0.85, 0.2))
    assert out.theta_d == pytest.approx(0.2310907, abs=1e-7)
    assert out.v == pytest.approx(0.8732125, abs=1e-7)
    assert out.s3 == out.theta_e == pytest.approx(0.2689093, abs=1e-7)
    assert out.theta_d_dot == 0.0
    assert out.omega == pytest.approx(-1.3067280, abs=1e-7)
    assert out.valid


def test_saturation_is_linear_inside_the_boundary_layer_and_clipped_outside() -> None:
    assert [saturation(z) for z in (-5.0, -1.0, -0.25, 0.0, 0.5, 1.0, 7.0)] == [
        -1.0,
        -1.0,
        -0.25,
        0.0,
        0.5,
        1.0,
        1.0,
    ]


@given(
    st.floats(-100, 100).filter(lambda u: abs(u) > 1e-6),
    st.floats(-100, 100),
)
def test_paper_heading_is_arctan_and_v_is_u1_over_cos_theta_d(u1: float, u2: float) -> None:
    theta_d, v = paper_heading(u1, u2)
    assert theta_d == pytest.approx(math.atan(u2 / u1))
    assert -math.pi / 2 <= theta_d <= math.pi / 2
    assert v == pytest.approx(u1 / math.cos(theta_d), rel=1e-9)


def test_paper_heading_at_u1_zero_is_the_limit_from_positive_u1() -> None:
    assert paper_heading(0.0, 2.0) == (math.pi / 2, 2.0)
    assert paper_heading(0.0, -2.0) == (-math.pi / 2, 2.0)
    assert paper_heading(0.0, 0.0) == (0.0, 0.0)
    near_theta, near_v = paper_heading(1e-12, 2.0)
    assert paper_heading(0.0, 2.0) == pytest.approx((near_theta, near_v))


# --- the paper's section 5.1: aperiodic trajectory, start [0 0 0] -------------------------


@pytest.fixture(scope="module")
def paper_aperiodic_trace():
    return simulate(SimulationSetup(PaperAperiodic(), 20.0, 1000.0, PAPER))


def test_paper_aperiodic_error_decays_at_the_outer_loop_rate(paper_aperiodic_trace) -> None:
    # once θ tracks θd, ẏe = −k2·ye (eq. 12–15): ln|ye| falls with slope −k2 = −0.3
    tr = paper_aperiodic_trace
    window = (tr.t >= 3.0) & (tr.t <= 15.0)
    slope = np.polyfit(tr.t[window], np.log(np.abs(tr.y[window] - tr.y_ref[window])), 1)[0]
    assert slope == pytest.approx(-0.30, rel=0.03)
    x_e = np.abs(tr.x - tr.x_ref)
    assert np.max(x_e[tr.t >= 3.0]) < 0.01  # x_e(0) = 0 and stays small


def test_paper_aperiodic_theta_d_stays_inside_the_open_half_plane(paper_aperiodic_trace) -> None:
    summary = summarize(paper_aperiodic_trace)
    assert summary.max_abs_theta_d_rad < math.pi / 2
    assert summary.max_abs_theta_d_rad == pytest.approx(0.9526, abs=0.05)  # paper: 0.9526
    assert summary.final_error_m < 0.005  # e^{−0.3·20} ≈ 2.5 mm of the initial 1 m remain


def test_paper_aperiodic_inner_loop_converges_much_faster_than_the_outer(
    paper_aperiodic_trace,
) -> None:
    tr = paper_aperiodic_trace
    assert np.max(np.abs(tr.theta_e[tr.t >= 1.0])) < 0.01


# --- the paper's section 5.2: periodic trajectory ---------------------------------------


@pytest.fixture(scope="module")
def periodic_traces():
    return {
        mode: simulate(
            SimulationSetup(PaperPeriodic(), 20.0, 1000.0, ControllerParams.for_mode(mode))
        )
        for mode in ("paper", "full")
    }


def test_paper_mode_theta_d_jumps_by_pi_where_u1_changes_sign(periodic_traces) -> None:
    tr = periodic_traces["paper"]
    jumps = np.flatnonzero(np.abs(np.diff(tr.theta_d)) > 2.0)
    assert jumps.size >= 5  # ẋd = 2 sin t + 2t cos t changes sign about every π s
    assert np.allclose(np.abs(np.diff(tr.theta_d)[jumps]), math.pi, atol=0.05)
    assert tr.t[jumps[0]] == pytest.approx(2.03, abs=0.05)  # first root of tan t = −t
    assert summarize(tr).max_abs_omega_radps > 100.0  # θ̇d of a π step through R = 100


def test_full_mode_keeps_theta_d_continuous_and_omega_bounded_on_the_periodic_case(
    periodic_traces,
) -> None:
    tr = periodic_traces["full"]
    assert np.max(np.abs(np.diff(tr.theta_d))) < 0.05  # at 1 kHz: no jumps
    summary = summarize(tr)
    assert summary.max_abs_omega_radps < 10.0
    assert summary.final_error_m < 0.05
    # the 1 m start error decays at k = 0.3/s while the reference speeds up to 30 m/s
    assert np.max(tr.position_error_m[tr.t >= 12.0]) < 0.05
    assert np.min(tr.v) >= 0.0


# --- the full mode on shapes the paper's law cannot follow -------------------------------


@pytest.mark.parametrize(
    "trajectory",
    [Circle(radius_m=2.0, speed_mps=1.0), FigureEight(period_s=30.0)],
    ids=["circle", "figure_eight"],
)
def test_full_mode_tracks_shapes_with_any_heading(trajectory) -> None:
    tr = simulate(SimulationSetup(trajectory, 40.0, 100.0, FULL))
    assert np.max(tr.position_error_m[tr.t >= 10.0]) < 0.01
    assert np.max(np.abs(np.diff(tr.theta_d))) < 0.1
    assert np.min(tr.v) >= 0.0


def test_full_mode_theta_d_is_continuous_through_many_turns() -> None:
    circle = Circle(center_y_m=1.0, radius_m=1.0, speed_mps=1.0)  # from the origin, 2π s a lap
    tr = simulate(SimulationSetup(circle, 4 * 2 * math.pi, 100.0, FULL))
    assert tr.theta_d[-1] - tr.theta_d[0] == pytest.approx(4 * 2 * math.pi, abs=0.1)
    assert np.all(np.diff(tr.theta_d) > -1e-6)


def test_full_mode_turns_round_before_driving_when_started_facing_backwards() -> None:
    setup = SimulationSetup(
        Circle(radius_m=2.0, speed_mps=0.5),
        30.0,
        100.0,
        FULL,
        initial_pose=Pose2D(0, 0, 0, math.pi),
    )
    tr = simulate(setup)
    assert np.min(tr.v) >= 0.0
    assert tr.v[0] == 0.0  # θe = π: cos θe < 0, so no speed until it has turned
    assert np.max(tr.position_error_m[tr.t >= 15.0]) < 0.01


def test_analytic_theta_d_dot_agrees_with_the_differentiator_on_a_circle() -> None:
    # on a circle of radius 2 at 1 m/s, once converged θ̇d = 0.5 rad/s
    ref_circle = Circle(radius_m=2.0, speed_mps=1.0)
    for source in ("analytic", "differentiator"):
        tr = simulate(
            SimulationSetup(ref_circle, 20.0, 100.0, ControllerParams(theta_d_dot_source=source))
        )
        assert np.allclose(tr.theta_d_dot[tr.t > 10.0], 0.5, atol=1e-3)


# --- bad input and timing ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "reference"),
    [
        (Pose2D(0.0, math.nan, 0.0, 0.0), Reference(0, 0, 0, 1, 0, 0, 0)),
        (Pose2D(0.0, 0.0, 0.0, math.inf), Reference(0, 0, 0, 1, 0, 0, 0)),
        (Pose2D(0.0, 0.0, 0.0, 0.0), Reference(0, 0, 0, math.nan, 0, 0, 0)),
        (Pose2D(0.0, 1e308, -1e308, 0.0), Reference(0, -1e308, 1e308, 1e308, 0, 0, 0)),
    ],
)
def test_bad_input_gives_an_invalid_zero_command_and_leaves_the_state_alone(pose, reference):
    good_pose, good_ref = Pose2D(0.0, 0.0, 0.0, 0.0), Reference(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    clean, disturbed = DoubleLoopController(), DoubleLoopController()
    for controller in (clean, disturbed):
        controller.step(good_pose, good_ref, 0.01)
    bad = disturbed.step(pose, reference, 0.01)
    assert (bad.v, bad.omega, bad.valid) == (0.0, 0.0, False)
    assert disturbed.step(good_pose, good_ref, 0.01) == clean.step(good_pose, good_ref, 0.01)


def test_a_long_gap_restarts_the_differentiator_instead_of_spiking() -> None:
    controller = DoubleLoopController(FULL)
    ref = Reference(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    controller.step(Pose2D(0.0, 0.0, 0.0, 0.0), ref, 0.01)
    # after 5 s away the desired heading has moved by 0.8 rad: no derivative of that step
    turned = Reference(5.0, 0.0, 0.0, math.cos(0.8), math.sin(0.8), 0.0, 0.0)
    out = controller.step(Pose2D(5.0, 0.0, 0.0, 0.8), turned, 5.0)
    assert out.theta_d_dot == 0.0


@settings(max_examples=300, deadline=None)
@given(
    pose=st.builds(Pose2D, st.floats(), st.floats(), st.floats(), st.floats()),
    ref=st.builds(
        Reference,
        st.floats(),
        st.floats(),
        st.floats(),
        st.floats(),
        st.floats(),
        st.floats(),
        st.floats(),
    ),
    dt=st.floats(),
    mode=st.sampled_from(["paper", "full"]),
    source=st.sampled_from(["differentiator", "analytic"]),
)
def test_any_float_input_gives_a_finite_command(pose, ref, dt, mode, source) -> None:
    controller = DoubleLoopController(ControllerParams.for_mode(mode, theta_d_dot_source=source))
    for _ in range(2):
        out = controller.step(pose, ref, dt)
        assert math.isfinite(out.v)
        assert math.isfinite(out.omega)


def test_full_mode_holds_its_heading_over_a_millimetre_residual_at_rest() -> None:
    # the reference has stopped at (0, 0); the rover stopped 2 mm past it, facing +x. The
    # error points behind it: atan2(u2, u1) = atan2(0, −0.3·0.002) = π, a half turn for
    # 2 mm. Within hold_radius_m (5 cm) θd holds the heading (0) and v is the signed
    # projection of u on it: u1·cos 0 = −0.0006 m/s (back up slowly), ω = 0.
    controller = DoubleLoopController(FULL)
    at_rest = Reference(30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = controller.step(Pose2D(30.0, 0.002, 0.0, 0.0), at_rest, 0.02)
    assert (out.theta_d, out.theta_e) == (0.0, 0.0)
    assert out.v == pytest.approx(-0.0006, abs=1e-15) and out.omega == 0.0


def test_full_mode_turns_towards_a_residual_beyond_the_hold_radius() -> None:
    # 10 cm past the stopped reference is a real error: θd = atan2(0, −0.03) = π
    controller = DoubleLoopController(ControllerParams())
    at_rest = Reference(30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = controller.step(Pose2D(30.0, 0.1, 0.0, 0.0), at_rest, 0.02)
    assert out.theta_d == pytest.approx(math.pi)


def test_the_shipped_waypoint_square_ends_facing_its_way_without_a_spin() -> None:
    from rover_driver.app.config import load_config  # noqa: PLC0415
    from rover_driver.cli.simulate import setup_from_config  # noqa: PLC0415

    config = load_config(Path(__file__).resolve().parents[2] / "configs" / "waypoints.toml")
    summary = summarize(simulate(setup_from_config(config, vehicle_limits=False)))
    # before the hold: final heading error −3.125 rad, |ω| up to 206 rad/s at the end
    assert abs(summary.final_heading_error_rad) < 0.01
    assert summary.final_error_m < 0.003


# --- full-mode extensions (docs/controller.md, "Controller extensions") -------------------


def test_the_heading_gain_is_bounded_by_the_control_period() -> None:
    params = ControllerParams(k3=3.0, eta3=0.5, boundary_layer_rad=0.1, heading_gain_bound=0.5)
    # K = 3 + 0.5/0.1 = 8; at 10 Hz at most 0.5/0.1 s = 5: both scaled by 5/8
    assert heading_gains(params, 0.1) == pytest.approx((1.875, 0.3125))
    assert heading_gains(params, 0.01) == (3.0, 0.5)  # 100 Hz allows 50
    assert heading_gains(FULL, 0.1) == (3.0, 0.5)  # bound off
    paper = ControllerParams.paper(heading_gain_bound=0.5)
    assert heading_gains(paper, 0.1) == (3.0, 0.5)  # paper mode stays the paper


def test_the_stopping_bound_turns_no_faster_than_it_can_stop() -> None:
    params = ControllerParams(stopping_bound=True, k3=3.0, eta3=0.5)
    controller = DoubleLoopController(params, max_yaw_accel_radps2=2.0)
    # at rest facing +x, the reference 1 m ahead along +y: θ_d = π/2, θ_e = −π/2
    reference = Reference(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    out = controller.step(Pose2D(0.0, 0.0, 0.0, 0.0), reference, 0.02)
    # k3·|θ_e| + η3 = 5.21 rad/s unbounded; √(2·2·π/2) = 2.507 rad/s bounded
    assert out.theta_e == pytest.approx(-math.pi / 2)
    assert out.omega == pytest.approx(math.sqrt(2.0 * math.pi) + out.theta_d_dot)
    # the fallback lowers the acceleration to a ramp it measured: √(2·0.5·π/2) = 1.2533
    controller.reset()
    controller.set_yaw_accel(0.5)
    out = controller.step(Pose2D(0.0, 0.0, 0.0, 0.0), reference, 0.02)
    assert out.omega == pytest.approx(math.sqrt(0.5 * math.pi) + out.theta_d_dot)


def test_the_turn_acceleration_gain_scale_has_the_worked_values() -> None:
    # K = 8 behind a = 2 rad/s²: at most √(2·2/0.4) = √10 = 3.1623, the factor 0.39528
    assert turn_accel_gain_scale(8.0, 2.0) == pytest.approx(math.sqrt(10.0) / 8.0)
    assert turn_accel_gain_scale(8.0, 12.8) == 1.0  # √64 = 8: within it
    assert turn_accel_gain_scale(8.0, math.inf) == 1.0
    many = turn_accel_gain_scale(np.array([8.0, 8.0]), np.array([2.0, math.inf]), np)
    np.testing.assert_allclose(many, [math.sqrt(10.0) / 8.0, 1.0])


def test_an_estimated_disturbance_is_subtracted_from_omega() -> None:
    reference = Reference(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    pose = Pose2D(0.0, 0.0, 0.0, 0.0)
    plain = DoubleLoopController(ControllerParams()).step(pose, reference, 0.02)
    biased = DoubleLoopController(ControllerParams()).step(pose, reference, 0.02, 0.3)
    assert biased.omega == pytest.approx(plain.omega - 0.3)
