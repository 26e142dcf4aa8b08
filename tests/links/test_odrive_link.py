"""The ODrive link against the simulated ODrive axes on a virtual bus, in lock-step (the
link's clock and the simulation's advance together, both ends polled)."""

import itertools
import math
import threading
from dataclasses import replace

import can
import pytest
from rover_driver.control.angles import wrap_to_pi
from rover_driver.links.base import LinkSetup
from rover_driver.links.can import CanLinkParams
from rover_driver.links.odrive import OdriveLinkParams
from rover_driver.links.odrive_codec import Command
from rover_driver.links.odrive_link import OdriveLink, _Axis
from rover_driver.types import WheelSpeeds
from sim_bridge.config import OdriveNodeParams
from sim_bridge.odrive_node import WATCHDOG_TIMER_EXPIRED, OdriveSimNode
from sim_bridge.plant import DisturbanceParams, PlantParams, SimulatedRover

_channels = itertools.count()
R, B = 0.1, 0.5
DRV_FAULT = 1 << 5
PLANT = PlantParams(wheel_radius_m=R, track_width_m=B, max_wheel_speed_radps=100.0)
DT = 0.01


class Bench:
    """The link and the simulated axes on one virtual channel, stepped together."""

    def __init__(
        self, plant: PlantParams = PLANT, role: str = "full", **link_params: object
    ) -> None:
        channel = f"odrive-link-{next(_channels)}"
        self.params = OdriveLinkParams(interface="virtual", channel=channel, **link_params)
        self.node = OdriveSimNode(
            SimulatedRover(plant),
            CanLinkParams(interface="virtual", channel=channel),
            self.params,
            OdriveNodeParams(watchdog_timeout_s=0.2),
            drives_plant=role == "full",  # (a pose link's axes are driven by another node)
        )
        self.now = 0.0
        setup = LinkSetup(
            clock=lambda: self.now,
            receive="poll",
            wheel_radius_m=R,
            track_width_m=B,
            role=role,
        )
        self.link = OdriveLink(self.params, setup)
        self.node.open(poll=True)
        self.link.open()

    def close(self) -> None:
        self.link.close()
        self.node.close()

    def step(self, command: WheelSpeeds | None = WheelSpeeds(0.0, 0.0)) -> str:  # noqa: B008
        """One period: the axes publish, the link reads and sends ``command`` (zero by
        default, as the service sends while it waits: it feeds the axes' watchdogs; None:
        nothing), the axes take it and advance; the link's readiness."""
        self.node.publish_due()
        self.truth = self.node.rover.state  # what the published estimates say
        self.link.poll()
        ready = self.link.readiness()
        if command is not None:
            self.link.send(command)
        self.node.poll()
        if not self.node.drives_plant:  # another controller drives the wheels
            self.node.rover.advance(DT)
        self.node.advance(DT)
        self.now += DT
        return ready

    def start(self, periods: int = 50) -> list[str]:
        """Periods until the link is ready (its readiness each period)."""
        said = []
        for _ in range(periods):
            said.append(self.step())
            if not said[-1]:
                break
        return said


@pytest.fixture
def bench():
    made = Bench()
    yield made
    made.close()


def test_start_up_goes_through_velocity_control_to_closed_loop(bench) -> None:
    assert bench.link.readiness() == (
        "ODrive left (node 0): no heartbeat yet; ODrive right (node 1): no heartbeat yet"
    )
    said = bench.start()
    # the first heartbeats: no error to clear, velocity control and closed loop asked for
    assert said[0] == (
        "ODrive left (node 0): waiting for closed loop (IDLE); "
        "ODrive right (node 1): waiting for closed loop (IDLE)"
    )
    assert said[-1] == "" and len(said) <= 12  # confirmed by the next heartbeat (10 Hz)
    assert bench.node.left.state == bench.node.right.state == 8  # CLOSED_LOOP_CONTROL
    assert (bench.node.left.control_mode, bench.node.left.input_mode) == (2, 2)  # VEL, VEL_RAMP
    assert bench.node.received["Clear_Errors"] == 0  # no error to clear
    assert bench.link.disobedience() == "" and bench.link.problem() == ""


def test_an_axis_in_error_is_cleared_first_then_armed(bench) -> None:
    bench.node.left.error = DRV_FAULT
    said = bench.start()
    assert said[0].startswith("ODrive left (node 0): waiting for clear errors (IDLE, DRV_FAULT);")
    assert said[-1] == "" and bench.node.received["Clear_Errors"] == 1


def test_an_axis_that_refuses_closed_loop_keeps_the_link_waiting_with_its_error(bench) -> None:
    bench.node.left.refuse_closed_loop = DRV_FAULT
    said = bench.start(periods=30)
    assert said[-1].startswith("ODrive left (node 0): waiting for")
    assert "DRV_FAULT" in " ".join(said)
    assert bench.node.right.state == 8  # the other axis is ready


def test_wheel_speeds_become_motor_turns_with_direction_and_gear() -> None:
    bench = Bench(gear_ratio=2.0)
    try:
        bench.start()
        bench.step(WheelSpeeds(math.pi, math.pi))  # half a wheel turn a second each
        # × 2 (gear) / 2π: 1 turn/s at the motor, the right one mirrored
        assert (bench.node.left.input_vel, bench.node.right.input_vel) == pytest.approx((1.0, -1.0))
    finally:
        bench.close()


def test_odometry_follows_the_plant_and_drifts_with_what_the_wheels_cannot_see() -> None:
    results = {}
    for name, slip_radps in (("no slip", 0.0), ("slip", 0.05)):
        # slip: the body turns 0.05 rad/s more than the wheels say (a side slope)
        bench = Bench(
            replace(PLANT, disturbance=DisturbanceParams(omega_constant_radps=slip_radps))
        )
        try:
            bench.start()
            for _ in range(500):  # 5 s: 1 m/s and 0.4 rad/s (wheels 8 and 12 rad/s)
                bench.step(WheelSpeeds(8.0, 12.0))
            pose, truth = bench.link.latest_pose().pose, bench.truth
            results[name] = (
                math.hypot(pose.x - truth.x, pose.y - truth.y),
                wrap_to_pi(pose.theta - truth.theta),
            )
        finally:
            bench.close()
    # without slip the odometry is the plant, to the wire's float32 (turns: 1e-7 relative)
    assert results["no slip"][0] < 1e-5 and abs(results["no slip"][1]) < 1e-5
    # a slip of 0.05 rad/s the wheels do not see: the heading is 0.25 rad off after 5 s
    assert results["slip"][1] == pytest.approx(-0.25, abs=0.02)


def test_an_axis_error_is_disobedience_with_odrives_name(bench) -> None:
    bench.start()
    bench.node.set_error(0, WATCHDOG_TIMER_EXPIRED)
    for _ in range(12):  # the next heartbeat (10 Hz)
        bench.step()
    assert bench.link.disobedience() == "ODrive left (node 0): WATCHDOG_TIMER_EXPIRED"
    assert not bench.link.health().obeying


def test_an_axis_that_leaves_closed_loop_is_disobedience(bench) -> None:
    bench.start()
    bench.node.left.state = 1  # somebody set IDLE (odrivetool, a button)
    for _ in range(12):  # the next heartbeat (10 Hz)
        bench.step()
    assert bench.link.disobedience() == "ODrive left (node 0): left closed loop (IDLE)"


def test_another_node_commanding_the_axes_is_impersonation_for_a_second(bench) -> None:
    # somebody else's Set_Input_Vel to the right axis (odrivetool, a second driver): the
    # axes no longer do only what this link says
    bench.start()
    other = can.Bus(interface="virtual", channel=bench.params.channel)
    try:
        frame = bench.link.codec.encode(1, Command.SET_INPUT_VEL, {"Input_Vel": 3.0})
        other.send(
            can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
        )
    finally:
        other.shutdown()
    bench.step()
    said = "impersonation: another node sent Set_Input_Vel to ODrive right (node 1)"
    assert bench.link.disobedience() == said
    assert bench.link.health().rejected == {"impersonation": 1}
    for _ in range(100):  # IMPERSONATION_HOLD_S later, with no more of it
        bench.step()
    assert bench.link.disobedience() == ""


def test_a_lost_heartbeat_makes_the_link_unhealthy(bench) -> None:
    bench.start()
    bench.node.silent_from_s = bench.node.rover.state.t
    for _ in range(60):  # 0.6 s > heartbeat_timeout_s 0.5
        bench.step()
    assert bench.link.problem().startswith("ODrive left (node 0): heartbeat lost (0.")


def test_a_setpoint_beyond_the_axes_limit_is_replaced_by_zero(bench) -> None:
    bench.start()
    bench.step(WheelSpeeds(1e6, math.nan))
    assert bench.node.left.input_vel == 0.0 and bench.node.right.input_vel == 0.0
    assert bench.link.health().send_errors == 1


def test_finish_sends_zero_then_idle_once_the_wheels_stopped() -> None:
    bench = Bench()
    try:
        bench.start()
        for _ in range(50):
            bench.step(WheelSpeeds(10.0, 10.0))
        # finish waits for the encoders to say "stopped": let the axes run meanwhile
        stop = threading.Event()

        def run_axes() -> None:
            while not stop.is_set():
                bench.node.poll()
                bench.node.advance(DT)
                bench.node.publish_due()
                stop.wait(0.002)

        axes = threading.Thread(target=run_axes)
        axes.start()
        try:
            bench.link.finish()
        finally:
            stop.set()
            axes.join()
        bench.node.poll()
    finally:
        bench.close()
    assert bench.node.left.state == bench.node.right.state == 1  # IDLE
    assert bench.node.rover.wheels == WheelSpeeds(0.0, 0.0)  # stopped before IDLE


def test_as_the_pose_link_it_only_listens_and_an_axis_error_is_a_problem() -> None:
    # the axes' encoders as the pose while another controller drives the wheels at 10 rad/s
    # (1 m/s with r = 0.1 m): no start-up, no setpoint, no IDLE from this link
    bench = Bench(role="pose")
    try:
        bench.node.rover.command(WheelSpeeds(10.0, 10.0))
        assert bench.step(None) == ""  # ready as soon as both heartbeats came
        for _ in range(100):
            bench.step(None)
        pose = bench.link.latest_pose().pose
        assert (pose.x, pose.y) == pytest.approx((bench.truth.x, bench.truth.y), abs=1e-3)
        assert bench.truth.x == pytest.approx(1.0, abs=0.02)
        bench.node.set_error(0, DRV_FAULT)
        for _ in range(12):  # the next heartbeat (10 Hz)
            bench.step(None)
        assert bench.link.problem() == "ODrive left (node 0): DRV_FAULT"
        assert bench.link.disobedience() == ""  # not driven by this link
        bench.link.finish()
        bench.node.poll()
        assert dict(bench.node.received) == {}  # it never sent the axes a thing
    finally:
        bench.close()


@pytest.mark.parametrize(
    ("moved_turns", "jump"),
    [
        (0.64, False),  # 2 turns/s for 0.1 s (+ 0.1 s slack) + 0.25 turns = 0.65 explained
        (0.66, True),
        (-0.66, True),  # backwards too
    ],
)
def test_an_encoder_jump_is_a_move_the_axis_velocity_cannot_explain(moved_turns, jump) -> None:
    axis = _Axis("left", 0, 1.0, position_turns=10.0, velocity_turns_per_s=2.0, estimate_s=5.0)
    why = OdriveLink()._jump(axis, 5.1, 10.0 + moved_turns, 2.0)
    assert bool(why) is jump
    if jump:
        assert f"jumped {moved_turns:+.3f} turns in 0.100 s at 2.00 turns/s" in why


def test_an_encoder_jump_needs_a_previous_estimate() -> None:
    axis = _Axis("right", 1, -1.0)
    assert OdriveLink()._jump(axis, 1.0, 1000.0, 0.0) == ""
