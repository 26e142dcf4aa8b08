"""Fuzzing the real links while the service runs: 100,000 random CAN frames on the bus,
1 MB of random bytes (and malformed MAVLink) at the MAVLink port. Nothing may crash, every
bad input is counted by reason, and every setpoint stays finite and within the limits."""

import itertools
import math
import random
import socket
import threading
import time
from pathlib import Path

import can
from rover_driver.app.config import load_config
from rover_driver.app.stack import LockStepCanHooks, build_stack
from rover_driver.links.can_codec import frame_checksum
from rover_driver.links.mavlink_adapter import MavlinkConnection
from rover_driver.service import ExitReason, Service
from rover_driver.types import DriverState, Twist, WheelSpeeds
from sim_bridge.process import mavlink_sim

_channels = itertools.count()
ROOT = Path(__file__).resolve().parents[2]


def _spy_on_setpoints(link) -> list:
    sent: list = []
    send = link.send

    def spy(command):
        sent.append(command)
        send(command)

    link.send = spy
    return sent


def _random_can_frame(rng: random.Random) -> can.Message:
    kind = rng.random()
    ids = [0x110, 0x111, 0x112, 0x113, 0x120, 0x121]
    frame_id = rng.choice(ids) if kind < 0.6 else rng.randrange(0x800)
    length = 8 if rng.random() < 0.7 else rng.randrange(9)
    data = bytearray(rng.randbytes(length))
    # a valid checksum reaches the range and counter checks (wheel feedback only: a valid
    # status, pose or setpoint frame from a stranger is an attack, and rightly stops the
    # run; tests/integration/test_hostile.py makes those attacks and checks the stop)
    if length == 8 and frame_id == 0x112 and rng.random() < 0.5:
        data[7] = frame_checksum(frame_id, bytes(data))
    elif length == 8 and frame_id in ids and data[7] == frame_checksum(frame_id, bytes(data)):
        data[7] ^= 0xFF  # 1 in 256 random frames would pass the check by chance
    if rng.random() < 0.02:
        return can.Message(arbitration_id=frame_id, is_error_frame=True)
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)


class FuzzingHooks(LockStepCanHooks):
    """Lock-step hooks that put 40 random frames on the bus before each period's pose."""

    def __init__(self, hooks: LockStepCanHooks, channel: str, frames: int) -> None:
        super().__init__(hooks.node, hooks.link)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.rng = random.Random(1234)
        self.left = frames
        self.sent = 0

    def before_period(self, now_s: float) -> None:
        for _ in range(min(40, self.left)):
            self.bus.send(_random_can_frame(self.rng))
            self.left -= 1
            self.sent += 1
        super().before_period(now_s)


def test_100000_random_can_frames_while_the_loop_runs() -> None:
    channel = f"fuzz-{next(_channels)}"
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=100",
            "trajectory.duration_s=25",
            f'link.can.channel="{channel}"',
            "recording.enabled=false",
        ],
    )
    with build_stack(config) as stack:
        fuzzing = FuzzingHooks(stack.service.hooks, channel, 100_000)
        stack.service.hooks = fuzzing
        setpoints = _spy_on_setpoints(stack.service.link)
        try:
            result = stack.service.run()
        finally:
            fuzzing.bus.shutdown()
        health = stack.service.link.health()
    assert fuzzing.sent == 100_000
    for reason in (
        "unknown_id",
        "wrong_length",
        "bad_checksum",
        "error_frame",
        "out_of_range",
        "stale_counter",
    ):
        assert health.rejected.get(reason, 0) > 100, (reason, health.rejected)
    assert sum(health.rejected.values()) > 50_000
    limit = config.vehicle.max_wheel_speed_radps
    assert setpoints and all(
        isinstance(c, WheelSpeeds)
        and math.isfinite(c.left)
        and math.isfinite(c.right)
        and abs(c.left) <= limit
        and abs(c.right) <= limit
        for c in setpoints
    )
    assert result.reason is ExitReason.FINISHED and result.stats.periods >= 2500


def test_a_megabyte_of_garbage_at_the_mavlink_port_while_the_loop_runs(tmp_path) -> None:
    rng = random.Random(99)
    with mavlink_sim(tmp_path / "sim.log") as sim:
        config = load_config(
            ROOT / "configs" / "sim-mavlink.toml",
            [
                f'link.mavlink.connect="{sim.connect}"',
                "trajectory.duration_s=30",  # the bound: the fuzzer ends the run sooner
                "service.pose_timeout_s=1.0",
                "recording.enabled=false",
            ],
        )
        done = threading.Event()
        stats = {"bytes": 0}

        def fuzz(service: Service) -> None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            spoof = MavlinkConnection(
                f"udpout:127.0.0.1:{sim.port}", 115200, 1, 1
            )  # the vehicle's ids
            stranger = MavlinkConnection(f"udpout:127.0.0.1:{sim.port}", 115200, 42, 1)
            try:
                while stats["bytes"] < 1_000_000 and not done.is_set():
                    blob = rng.randbytes(1000)
                    if rng.random() < 0.3:  # a MAVLink 2 start byte and a plausible header
                        blob = b"\xfd" + bytes([rng.randrange(256)]) + blob[2:]
                    sock.sendto(blob, ("127.0.0.1", sim.port))
                    stats["bytes"] += len(blob)
                    spoof.mav.local_position_ned_send(1, math.nan, math.inf, 0, 0, 0, 0)
                    stranger.mav.heartbeat_send(10, 3, 129, 15, 4)
                    done.wait(0.002)
            finally:
                sock.close()
                spoof.close()
                stranger.close()
                # the run lasts as long as the megabyte takes (on a loaded machine the
                # fuzzer is slower: a fixed 6 s run once saw only 945 kB), and has tracked
                deadline = time.monotonic() + 20.0
                tracking = DriverState.TRACKING
                while service.state is not tracking and time.monotonic() < deadline:
                    if done.wait(0.05):
                        break
                done.wait(0.5)
                service.request_stop()

        with build_stack(config) as stack:
            setpoints = _spy_on_setpoints(stack.service.link)
            stack.service.link.open()
            fuzzer = threading.Thread(target=fuzz, args=(stack.service,))
            fuzzer.start()
            result = stack.service.run()
            done.set()
            fuzzer.join(timeout=60)
            health = stack.service.link.health()
    assert stats["bytes"] >= 1_000_000, "the fuzzer could not send 1 MB within the run"
    assert result.reason is ExitReason.FINISHED
    assert any(state is DriverState.TRACKING for _, state, _ in result.transitions)
    assert health.rejected.get("non_finite", 0) > 100
    assert health.rejected.get("foreign_sender", 0) > 100
    assert health.rejected.get("bad_data", 0) + health.rejected.get("unknown_message", 0) > 100
    v = config.vehicle
    assert setpoints and all(
        isinstance(c, Twist)
        and math.isfinite(c.v)
        and math.isfinite(c.omega)
        and abs(c.v) <= v.max_speed_mps
        and abs(c.omega) <= v.max_yaw_rate_radps
        for c in setpoints
    )
