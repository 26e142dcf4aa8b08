"""The split link: the pose from one link, the setpoints to another, health from both.

Two scripted halves on a fake clock (no bus): each test sets what a half reports and checks
what the split link makes of it."""

import pytest
from rover_driver.errors import LinkError
from rover_driver.links.base import LinkBase, LinkSetup
from rover_driver.links.split import SplitLink
from rover_driver.types import DriverState, Pose2D, Twist, WheelSpeeds


class Half(LinkBase):
    """A link half whose transport and vehicle say what the test sets."""

    command_type = WheelSpeeds

    def __init__(self, kind: str, role: str = "full") -> None:
        super().__init__(LinkSetup(clock=lambda: 10.0, receive="poll", role=role))
        self.kind = kind  # (an instance attribute: two kinds of one class)
        self.sent: list = []
        self.statuses: list[DriverState] = []
        self.condition = self.disobeying = self.not_ready = ""
        self.opened = self.closed = self.finished = 0
        self.fail_open = False

    def _open(self) -> None:
        if self.fail_open:
            raise LinkError(f"{self.kind} not there")
        self.opened += 1

    def _close(self) -> None:
        self.closed += 1

    def _send_command(self, command) -> None:
        self.sent.append(command)

    def _send_status(self, state: DriverState) -> None:
        self.statuses.append(state)

    def _condition(self, now: float) -> str:
        return self.condition

    def _disobedience(self, now: float) -> str:
        return self.disobeying

    def _readiness_now(self) -> str:
        return self.not_ready

    def finish(self) -> None:
        self.finished += 1

    def deliver(self, pose: Pose2D) -> None:
        self._deliver_pose(pose)


@pytest.fixture
def halves():
    pose, wheels = Half("mavlink", role="pose"), Half("odrive")
    link = SplitLink(pose, wheels)
    link.open()
    yield link, pose, wheels
    link.close()


def test_the_pose_is_the_pose_links_and_the_wheels_own_pose_is_not_used(halves) -> None:
    link, pose, wheels = halves
    wheels.deliver(Pose2D(1.0, 9.0, 9.0, 0.0))  # the ODrive's odometry: not the pose
    assert link.latest_pose() is None
    pose.deliver(Pose2D(1.0, 2.0, 3.0, 0.5))
    assert link.latest_pose().pose == Pose2D(1.0, 2.0, 3.0, 0.5)
    assert link.wait_for_pose(0.5, 0.1).pose.x == 2.0
    assert link.pose_part is pose and link.parts == (pose, wheels)


def test_setpoints_status_and_the_end_of_the_run_go_to_the_wheels_only(halves) -> None:
    link, pose, wheels = halves
    link.send(WheelSpeeds(1.0, -1.0))
    link.send_status(DriverState.TRACKING)
    link.finish()
    assert wheels.sent == [WheelSpeeds(1.0, -1.0)] and wheels.statuses == [DriverState.TRACKING]
    assert wheels.finished == 1
    assert pose.sent == [] and pose.statuses == [] and pose.finished == 0
    assert link.command_type is WheelSpeeds and link.kind == "mavlink+odrive"


def test_a_pose_only_link_refuses_setpoints_and_sends_no_status(halves) -> None:
    _, pose, _ = halves
    with pytest.raises(LinkError, match="mavlink link is the pose source only"):
        pose.send(Twist(1.0, 0.0))
    pose.send_status(DriverState.FAILSAFE)
    assert pose.statuses == []


@pytest.mark.parametrize(
    ("half", "expected"),
    [
        ("pose", "pose link (mavlink): vehicle heartbeat lost"),
        ("wheels", "wheel link (odrive): vehicle heartbeat lost"),
    ],
)
def test_a_problem_of_either_half_is_the_links_and_names_the_half(halves, half, expected) -> None:
    link, pose, wheels = halves
    assert link.problem() == ""
    (pose if half == "pose" else wheels).condition = "vehicle heartbeat lost"
    assert link.problem() == expected
    health = link.health()
    assert not health.healthy and health.detail == expected


def test_disobedience_and_readiness_come_from_both_halves(halves) -> None:
    link, pose, wheels = halves
    wheels.disobeying = "ODrive left (node 0): MOTOR_FAULT"
    pose.not_ready = "no position estimate"
    assert link.disobedience() == "wheel link (odrive): ODrive left (node 0): MOTOR_FAULT"
    assert link.readiness() == "pose link (mavlink): no position estimate"
    assert not link.health().obeying


def test_a_reconnect_reopens_only_the_unhealthy_half(halves) -> None:
    link, pose, wheels = halves
    pose.condition = "vehicle heartbeat lost"
    link.reopen()
    assert (pose.closed, pose.opened) == (1, 2)
    assert (wheels.closed, wheels.opened) == (0, 1)  # the axes keep their closed loop


def test_an_actuator_that_fails_to_open_closes_the_pose_link_again() -> None:
    pose, wheels = Half("can", role="pose"), Half("odrive")
    wheels.fail_open = True
    link = SplitLink(pose, wheels)
    with pytest.raises(LinkError, match="odrive not there"):
        link.open()
    assert (pose.opened, pose.closed) == (1, 1)


def test_health_sums_both_halves_counters_and_takes_the_pose_from_the_pose_link(halves) -> None:
    link, pose, wheels = halves
    pose.deliver(Pose2D(1.0, 2.0, 3.0, 0.5))
    pose._reject("bad_data")
    wheels._reject("bad_data")
    wheels._reject("wrong_length")
    wheels._count_sent(ok=True)
    wheels._count_sent(ok=True)
    pose._set_vehicle_state("GUIDED armed")
    wheels._set_vehicle_state("left CLOSED_LOOP_CONTROL, right CLOSED_LOOP_CONTROL")
    health = link.health()
    assert health.kind == "mavlink+odrive"
    assert dict(health.rejected) == {"bad_data": 2, "wrong_length": 1}
    assert (health.poses_received, health.frames_sent) == (1, 2)
    assert health.last_pose_age_s == 0.0  # the fake clock stands at 10 s, as the pose came
    assert health.vehicle_state == (
        "pose: GUIDED armed; wheels: left CLOSED_LOOP_CONTROL, right CLOSED_LOOP_CONTROL"
    )
    assert health.healthy
    assert link.describe() == "pose link (mavlink): mavlink; wheel link (odrive): odrive"
