"""``sim-bridge open-loop``: the plant driven by a constant command, as CSV."""

import math
import socket

import pytest
from sim_bridge.cli import main


def test_open_loop_circle_closes_after_one_lap(capsys) -> None:
    # v = 1 m/s, ω = 1 rad/s: a unit circle, closed after 2π s
    assert (
        main(
            [
                "open-loop",
                "--v",
                "1",
                "--omega",
                "1",
                "--duration",
                str(2 * math.pi),
                "--rate",
                "100",
            ]
        )
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "t_s,x_m,y_m,theta_rad"
    t, x, y, _ = (float(c) for c in lines[-1].split(","))
    assert t == pytest.approx(2 * math.pi, abs=0.01)
    assert math.hypot(x, y) < 0.02
    mid = [float(c) for c in lines[1 + len(lines) // 2].split(",")]
    assert mid[2] == pytest.approx(2.0, abs=0.02)  # half way round: (0, 2)


@pytest.mark.parametrize(
    "argv", [["--v", "nan"], ["--duration", "0"], ["--rate", "-1"], ["--duration", "1e9"]]
)
def test_open_loop_refuses_bad_numbers(capsys, argv) -> None:
    assert main(["open-loop", *argv]) == 2  # a usage error
    assert capsys.readouterr().err.startswith("error: ")


def test_can_node_runs_in_real_time_for_a_bounded_duration(capsys) -> None:
    assert (
        main(["can", "--interface", "virtual", "--channel", "cli-test", "--duration", "0.2"]) == 0
    )
    captured = capsys.readouterr()
    assert captured.out.startswith("simulated 0.2") and "0 setpoints" in captured.out
    # and it says that nobody in another process can reach it on that bus
    assert "no driver in another process can see this rover" in captured.err


def test_can_node_refuses_an_interface_python_can_does_not_know(capsys) -> None:
    # a permanent error: exit 1 (not 3, which a systemd unit restarts), with the names it knows
    assert main(["can", "--interface", "no-such-interface", "--duration", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "interface 'no-such-interface' is not one python-can knows" in err
    assert "socketcan" in err and "virtual" in err


@pytest.mark.parametrize(
    ("address", "why"),
    [
        ("127.0.0.1:notaport", "'127.0.0.1:notaport': expected [HOST:]PORT"),
        ("70000", "'70000': the port must be 0 … 65535"),
    ],
)
def test_can_node_refuses_a_bad_serve_address(capsys, address, why) -> None:
    assert main(["can", "--serve-remote", address, "--duration", "0.1"]) == 2
    assert capsys.readouterr().err.startswith(f"error: {why}")


def test_can_node_reports_a_serve_port_that_is_taken(capsys) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["can", "--serve-remote", f"127.0.0.1:{port}", "--duration", "0.1"]) == 3
    assert f"cannot serve the CAN bus on 127.0.0.1:{port}" in capsys.readouterr().err


def test_odrive_axes_run_in_real_time_for_a_bounded_duration(capsys) -> None:
    argv = ["odrive", "--interface", "virtual", "--channel", "cli-odrive", "--duration", "0.2"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("simulated 0.2")
    assert "0 velocity setpoints" in captured.out and "axes left IDLE, right IDLE" in captured.out
    assert "no driver in another process can see this rover" in captured.err


def test_odrive_axes_with_their_pose_as_can_frames_share_one_bus(capsys) -> None:
    # the project's pose frames from [link.can] on the axes' bus: the pose node ignores
    # the axes' heartbeats and encoder estimates (other ids), so it rejects none
    argv = ["odrive", "--pose-link", "can", "--interface", "virtual", "--channel", "cli-split"]
    assert main([*argv, "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "axes left IDLE, right IDLE; pose node rejected none" in out


@pytest.mark.parametrize(
    ("argv", "why"),
    [
        (["--pose-link", "mavlink", "--set", 'link.mavlink.connect="/dev/null"'], "is needed"),
        (["--pose-link", "mavlink", "--pose-connect", "udpout:nowhere"], "needs HOST:PORT"),
    ],
)
def test_a_mavlink_pose_needs_a_network_connection_to_send_to(capsys, argv, why) -> None:
    base = ["odrive", "--interface", "virtual", "--channel", "cli-split-bad", "--duration", "0.1"]
    assert main([*base, *argv]) == 2
    assert why in capsys.readouterr().err
