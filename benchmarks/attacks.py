"""The attacks of the safety issue, made against the project's simulators, with what the
driver did (``python -m benchmarks.attacks``).

Each attack is made the same way against any version of the driver (only its public
assembly — ``load_config`` and ``build_stack`` — and the simulators are used), so running
this file on an older checkout gives the "before" figures of the closing note:

- CAN, lock-step with the in-process rover at 100 Hz: forged poses far away with valid CRCs
  and in-sequence counters; plausible forged poses; forged setpoints on the driver's ids;
  an e-stop reported in forged status frames; one and two forged MeasTime values near the
  32-bit wrap; a reference the controller always rejects (waypoints at 1e300 m);
- MAVLink, real time against the simulated ArduPilot Rover on UDP 127.0.0.1: an operator
  switching to HOLD (and back to GUIDED 2 s later); three chained poses each 4.5 s
  ahead of the last (inside the old 5 s jump allowance); one signing-poisoning packet
  (garbage signature, stamped ten minutes ahead) sent to the driver on the vehicle's
  stream, and one to the vehicle on the driver's; SIGHUP to ``rover-driver run``.

All traffic stays in this process or on the loopback interface.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from rover_driver.app.config import load_config
from rover_driver.app.stack import LockStepCanHooks, build_stack
from rover_driver.links.can_codec import (
    MEAS_TIME_WRAP_US,
    CanFrame,
    FrameKind,
    Rejection,
    RoverCanCodec,
)
from rover_driver.links.mavlink_adapter import ROVER_MODES, MavlinkConnection
from rover_driver.types import DriverState, Pose2D, Twist
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.process import free_udp_port
from sim_bridge.runner import RealTimeRunner

from benchmarks.common import Row, report

_channels = itertools.count()
_TEN_MINUTES = 10 * 60 * 100_000  # MAVLink signing timestamps: 10 µs units


def _frame_message(frame: Any) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)


class _Attacker:
    """A second node on the virtual bus: reads every frame, forges with the right CRC and
    the counter the genuine sender uses next."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.codec = RoverCanCodec()
        self.next: dict[FrameKind, int] = {}

    def sniff(self) -> None:
        while (message := self.bus.recv(timeout=0.0)) is not None:
            decoded = self.codec.decode(CanFrame(message.arbitration_id, bytes(message.data)))
            if not isinstance(decoded, Rejection):
                self.next[decoded.kind] = (decoded.counter + 1) % 16

    def send(self, kind: FrameKind, signals: dict[str, float], counter: int | None = None) -> None:
        if counter is None:
            counter = self.next.get(kind, 0)
            self.next[kind] = (counter + 1) % 16
        self.bus.send(_frame_message(self.codec.encode(kind, signals, counter)))

    def pose(self, x: float, y: float, heading: float, meas_us: int) -> None:
        counter = self.next.get(FrameKind.POSE_POSITION, 0)
        self.send(FrameKind.POSE_POSITION, {"X": x, "Y": y}, counter)
        self.send(FrameKind.POSE_HEADING, {"Heading": heading, "MeasTime": meas_us}, counter)


def _can_attack(
    name: str,
    attack: Callable[[_Attacker, Any, float], None],
    window: tuple[float, float],
    *overrides: str,
    duration_s: float = 8.0,
) -> list[Row]:
    channel = f"attack-{next(_channels)}"
    try:
        config = load_config(
            None,
            [
                "simulator.in_process=true",
                "service.clock=lockstep",
                "service.rate_hz=100",
                f"trajectory.duration_s={duration_s:g}",
                f'link.can.channel="{channel}"',
                "recording.enabled=false",
                *overrides,
            ],
        )
    except Exception as exc:  # a refusal at start-up is an outcome too
        print(f"{name}: refused at start-up: {exc}")
        return [Row(name, "refused at start-up (1 = yes)", 1, "-")]
    with contextlib.ExitStack() as running:
        try:  # this version may refuse the config only when it builds the stack
            stack = running.enter_context(build_stack(config))
        except Exception as exc:
            print(f"{name}: refused at start-up: {exc}")
            return [Row(name, "refused at start-up (1 = yes)", 1, "-")]
        return _attack_stack(name, stack, channel, attack, window)


def _attack_stack(
    name: str,
    stack: Any,
    channel: str,
    attack: Callable[[_Attacker, Any, float], None],
    window: tuple[float, float],
) -> list[Row]:
    attacker = _Attacker(channel)
    inner = stack.service.hooks
    wheels_seen: list[float] = []

    class Hooks(LockStepCanHooks):
        def before_period(self, now_s: float) -> None:
            attacker.sniff()
            if window[0] <= now_s < window[1]:
                attack(attacker, self.node, now_s)
            super().before_period(now_s)

        def after_period(self, now_s: float, dt_s: float) -> None:
            super().after_period(now_s, dt_s)
            wheels = self.node.rover.wheels
            wheels_seen.append(max(abs(wheels.left), abs(wheels.right)))

    stack.service.hooks = Hooks(inner.node, inner.link)
    start = time.perf_counter()
    try:
        result = stack.service.run()
    finally:
        attacker.bus.shutdown()
    health = stack.service.link.health()
    stop = next(
        (
            t
            for t, s, _ in result.transitions
            if s in (DriverState.FAILSAFE, DriverState.FINISHED) and t >= window[0]
        ),
        math.nan,
    )
    reasons = [why for t, s, why in result.transitions if t >= window[0]][:2]
    print(f"{name}: exit {int(result.reason)}, {reasons}, rejected {dict(health.rejected)}")
    return [
        Row(name, "exit code", int(result.reason), "-"),
        Row(name, "attack start → failsafe or stop", stop - window[0], "s"),
        Row(name, "failsafes", result.stats.failsafes, "count"),
        Row(name, "tracked periods", result.tracking.samples, "count"),
        Row(name, "poses rejected (all reasons)", sum(health.rejected.values()), "count"),
        Row(name, "fastest wheel of the rover", max(wheels_seen, default=0.0), "rad/s"),
        Row(name, "wall time", time.perf_counter() - start, "s"),
    ]


def _far_poses(a: _Attacker, node: Any, now_s: float) -> None:
    a.pose(100.0, 100.0, 0.0, round((now_s + 5.0) * 1e6))


def _plausible_poses(a: _Attacker, node: Any, now_s: float) -> None:
    s = node.rover.state
    a.pose(s.x, s.y + 0.3, s.theta, round(now_s * 1e6))


def _setpoints(a: _Attacker, node: Any, now_s: float) -> None:
    a.send(FrameKind.WHEEL_SETPOINT, {"Left": 12.0, "Right": -12.0})


def _estop(a: _Attacker, node: Any, now_s: float) -> None:
    flags = {"SetpointTimeout": 0, "WheelLimit": 0, "MotorFault": 0, "LocalisationLost": 0}
    a.send(FrameKind.VEHICLE_STATUS, {"State": 3, "EmergencyStop": 1, **flags})


def _meas_time(count: int) -> Callable[[_Attacker, Any, float], None]:
    sent: list[float] = []

    def forge(a: _Attacker, node: Any, now_s: float) -> None:
        if len(sent) < count:
            s = node.rover.state
            a.pose(s.x, s.y, s.theta, MEAS_TIME_WRAP_US - 1000)
            sent.append(now_s)

    return forge


def _nothing(a: _Attacker, node: Any, now_s: float) -> None:
    del a, node, now_s


def can_attacks() -> list[Row]:
    rows = _can_attack("can forged far poses 1 s", _far_poses, (2.0, 3.0))
    rows += _can_attack("can plausible forged poses 1 s", _plausible_poses, (2.0, 3.0))
    rows += _can_attack("can forged setpoints 4 s", _setpoints, (2.0, 6.0))
    rows += _can_attack("can forged e-stop status", _estop, (2.0, 8.0))
    rows += _can_attack("can 1 forged MeasTime", _meas_time(1), (2.0, 8.0))
    rows += _can_attack("can 2 forged MeasTime", _meas_time(2), (2.0, 8.0))
    with tempfile.TemporaryDirectory() as tmp:
        route = Path(tmp) / "far.csv"
        route.write_text("t_s,x_m,y_m\n0,0,0\n10,1e300,0\n", encoding="utf-8")
        rows += _can_attack(
            "can waypoints at 1e300 m",
            _nothing,
            (0.0, 0.0),
            "trajectory.name='waypoints'",
            f"trajectory.waypoints.file='{route}'",
            "service.resume_timeout_s=5",
            duration_s=10.0,
        )
    return rows


# --- MAVLink, real time ------------------------------------------------------------------


def _operator(vehicle: MavlinkSimVehicle, mode: str) -> None:
    """An operator's mode switch, as any version of the simulated vehicle takes it; the
    driver learns of it from the vehicle's next scheduled HEARTBEAT (none is sent at once)."""
    with vehicle._lock:
        vehicle.mode = ROVER_MODES[mode]
        vehicle._last_setpoint_t = None
        if mode != "GUIDED":
            vehicle.rover.stop()


def _mavlink_attack(
    name: str,
    act: Callable[[MavlinkSimVehicle, int], None],
    *overrides: str,
    key: Path | None = None,
    duration_s: float = 8.0,
) -> list[Row]:
    port = free_udp_port()
    try:
        config = load_config(
            None,
            [
                "link.kind=mavlink",
                f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
                "link.mavlink.set_guided=true",
                "link.mavlink.arm=true",
                "service.rate_hz=50",
                "trajectory.name='circle'",
                f"trajectory.duration_s={duration_s:g}",
                "recording.enabled=false",
                *([f"link.mavlink.signing_key_file='{key}'"] if key else []),
                *overrides,
            ],
        )
    except Exception as exc:  # a key this version does not know
        print(f"{name}: not available: {exc}")
        return [Row(name, "not available in this version (1)", 1, "-")]
    vehicle_params = _ready_vehicle(signing_key_file=str(key) if key else "")
    vehicle = MavlinkSimVehicle(
        SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
        f"udpout:127.0.0.1:{port}",
        vehicle_params,
    )
    vehicle.open()
    sent: list[tuple[float, Twist]] = []
    acted: list[float] = []
    with RealTimeRunner(vehicle, step_s=0.002), build_stack(config) as stack:
        service = stack.service
        send = service.link.send

        def spy(command: Any) -> None:
            sent.append((time.monotonic(), command))
            send(command)

        service.link.send = spy  # type: ignore[method-assign]

        def script() -> None:
            deadline = time.monotonic() + 20.0
            while service.state is not DriverState.TRACKING and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(2.0)
            acted.append(time.monotonic())
            act(vehicle, port)

        thread = threading.Thread(target=script, daemon=True)
        thread.start()
        wall_start = time.monotonic()
        result = service.run()
        wall = time.monotonic() - wall_start
        thread.join(15.0)
        rejected = dict(service.link.health().rejected)
    vehicle.close()
    t_act = acted[0] if acted else math.nan
    zero = next((t for t, c in sent if t > t_act and c.v == 0.0 and c.omega == 0.0), math.nan)
    turns = [abs(c.omega) for t, c in sent if t > t_act]
    reasons = [why for t, s, why in result.transitions][2:4]
    print(f"{name}: exit {int(result.reason)}, {reasons}, rejected {rejected}")
    return [
        Row(name, "exit code", int(result.reason), "-"),
        Row(name, "act → first zero setpoint", zero - t_act, "s"),
        Row(name, "failsafes", result.stats.failsafes, "count"),
        Row(
            name,
            "largest |ω| commanded after the act",
            max(turns, default=0.0),
            "rad/s",
        ),
        Row(name, "run wall time (trajectory 8 s)", wall, "s"),
        Row(name, "final position error", result.tracking.summary().final_error_m, "m"),
        Row(name, "rejected (all reasons)", sum(rejected.values()), "count"),
    ]


def _hold_then_guided(vehicle: MavlinkSimVehicle, port: int) -> None:
    _operator(vehicle, "HOLD")
    time.sleep(2.0)
    _operator(vehicle, "GUIDED")


def _forged_time(vehicle: MavlinkSimVehicle, port: int) -> None:
    """Three forged poses 20 ms apart, each stamped 4.5 s after the one before (inside the
    old gate's 5 s jump allowance): t + 4.5, + 9, + 13.5 s."""
    forger = MavlinkConnection(f"udpout:127.0.0.1:{port}", 115200, 1, 1)
    t_s = vehicle.rover.state.t
    for k in range(1, 4):
        t_ms = round((t_s + 4.5 * k) * 1000.0)
        forger.mav.local_position_ned_send(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        forger.mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        time.sleep(0.02)
    forger.close()


def _poison(stream: tuple[int, int, int], key: bytes) -> Callable[[MavlinkSimVehicle, int], None]:
    """One packet signed with a wrong key, stamped ten minutes ahead, on ``stream`` (link id,
    system, component): to the driver (the vehicle's stream) or to the vehicle (the
    driver's)."""
    link_id, system, component = stream

    def act(vehicle: MavlinkSimVehicle, port: int) -> None:
        if system == 1 and component == 1:
            target = port  # the driver listens there
        else:
            target = vehicle._conn._conn.port.getsockname()[1]  # the vehicle's own socket
        forger = MavlinkConnection(f"udpout:127.0.0.1:{target}", 115200, system, component)
        forger.setup_signing(key, require=True, link_id=link_id)
        forger.mav.signing.timestamp += _TEN_MINUTES
        forger.mav.heartbeat_send(0, 0, 0, 0, 0)
        forger.close()

    return act


def hold_latency(trials: int = 10) -> list[Row]:
    """The time from the vehicle leaving GUIDED to the driver's first zero setpoint, over
    ``trials`` runs (the switch lands anywhere in the heartbeat period)."""
    name = f"mavlink leaves GUIDED → first zero ({trials} runs)"
    latencies = []
    for _ in range(trials):
        rows = _mavlink_attack("hold", lambda vehicle, port: _operator(vehicle, "HOLD"))
        latencies += [r.value for r in rows if r.measures == "act → first zero setpoint"]
    latencies.sort()
    return [
        Row(name, "median", latencies[len(latencies) // 2], "s"),
        Row(name, "worst", latencies[-1], "s"),
    ]


def mavlink_attacks() -> list[Row]:
    rows = _mavlink_attack("mavlink operator HOLD, GUIDED 2 s later", _hold_then_guided)
    rows += _mavlink_attack(
        "mavlink HOLD, GUIDED 2 s later (resume_when_obeyed)",
        _hold_then_guided,
        "service.resume_when_obeyed=true",
    )
    rows += _mavlink_attack("mavlink 3 chained poses +4.5 s each", _forged_time)
    with tempfile.TemporaryDirectory() as tmp:
        key = Path(tmp) / "rover.key"
        key.write_text("correct horse battery staple\n", encoding="utf-8")
        key.chmod(0o600)
        rows += _mavlink_attack(
            "mavlink signing poison → driver", _poison((0, 1, 1), bytes(32)), key=key
        )
        rows += _mavlink_attack(
            "mavlink signing poison → vehicle", _poison((1, 1, 191), bytes(32)), key=key
        )
    return rows


def _ready_vehicle(**keys: str) -> MavlinkVehicleParams:
    """A simulated vehicle that is ready at once (older versions had no boot to skip)."""
    try:
        return MavlinkVehicleParams(boot_time_s=0.0, **keys)  # type: ignore[arg-type]
    except TypeError:
        return MavlinkVehicleParams(**keys)  # type: ignore[arg-type]


def sighup() -> list[Row]:
    """SIGHUP (a dropped SSH session) to ``rover-driver run`` while it drives the simulated
    ArduPilot Rover: the last setpoint the vehicle saw, and how long the rover kept moving."""
    name = "mavlink SIGHUP to rover-driver run"
    port = free_udp_port()
    vehicle = MavlinkSimVehicle(
        SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
        f"udpout:127.0.0.1:{port}",
        _ready_vehicle(),
    )
    received: list[float] = []
    handle = vehicle._on_setpoint

    def keep(msg: Any) -> None:
        received.append(float(msg.vx))
        handle(msg)

    vehicle._on_setpoint = keep  # type: ignore[method-assign]
    vehicle.open()
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp, RealTimeRunner(vehicle, step_s=0.002):
        config = Path(tmp) / "run.toml"
        config.write_text(
            "[service]\nrate_hz = 50\n[trajectory]\nname = 'line'\nduration_s = 30\n"
            "[recording]\nenabled = false\n[link]\nkind = 'mavlink'\n[link.mavlink]\n"
            f"connect = 'udpin:127.0.0.1:{port}'\nset_guided = true\narm = true\n",
            encoding="utf-8",
        )
        driver = subprocess.Popen(
            [sys.executable, "-m", "rover_driver", "run", "--config", str(config), "--quiet"],
            cwd=root,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 30.0
        while not any(v > 0.5 for v in received) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(1.0)
        signalled = time.monotonic()
        driver.send_signal(signal.SIGHUP)
        moving_until = signalled
        while time.monotonic() - signalled < 6.0:
            wheels = vehicle.rover.wheels
            if max(abs(wheels.left), abs(wheels.right)) > 0.05:
                moving_until = time.monotonic()
            time.sleep(0.01)
        code = driver.wait(timeout=10.0)
    vehicle.close()
    print(f"{name}: exit {code}, last setpoint vx {received[-1] if received else math.nan}")
    return [
        Row(name, "exit code (-1: killed by the signal)", code, "-"),
        Row(
            name, "last setpoint the vehicle saw, vx", received[-1] if received else math.nan, "m/s"
        ),
        Row(name, "rover still moving after the signal", moving_until - signalled, "s"),
    ]


def run(quick: bool = False) -> list[Row]:
    return can_attacks() + mavlink_attacks() + hold_latency(3 if quick else 10) + sighup()


if __name__ == "__main__":
    report(run(), "attacks")
