"""MAVLink 2 signing between the link and the simulated vehicle (separate processes, UDP on
127.0.0.1): signed traffic works, unsigned and replayed traffic is ignored, keys are
guarded."""

import json
import math
from pathlib import Path

import pytest
from rover_driver.app.config import config_as_dict, load_config
from rover_driver.errors import ConfigError, LinkError
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_adapter import MavlinkConnection, VerifyFirstMAVLink, mavlink
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.links.signing import load_signing_key
from rover_driver.types import Twist
from sim_bridge.process import mavlink_sim

TIMEOUT_S = 5.0


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "rover.key"
    path.write_text("correct horse battery staple\n")
    path.chmod(0o600)
    return path


def _signed_driving(connect: str, key: Path) -> MavlinkLinkParams:
    """A signing link that puts the vehicle in GUIDED and arms it."""
    return MavlinkLinkParams(
        connect=connect,
        signing_key_file=str(key),
        set_guided=True,
        arm=True,
        connect_timeout_s=TIMEOUT_S,
    )


def _sim_args(key: Path) -> list[str]:
    # the ideal vehicle: a setpoint is exactly 0.01 s of its speed
    return [
        "--lockstep",
        "0.01",
        "--set",
        f'simulator.mavlink.signing_key_file="{key}"',
        "--set",
        "simulator.mavlink.ideal=true",
    ]


def test_a_key_readable_by_others_is_refused(key_file: Path) -> None:
    key_file.chmod(0o644)
    with pytest.raises(
        ConfigError, match=r"accessible by group or others \(mode -rw-r--r--\); chmod 600"
    ):
        load_signing_key(key_file)


def test_hex_keys_and_passphrases_are_both_accepted(tmp_path: Path, key_file: Path) -> None:
    hex_file = tmp_path / "hex.key"
    hex_file.write_text("ab" * 32)
    hex_file.chmod(0o600)
    assert load_signing_key(hex_file) == bytes([0xAB]) * 32
    assert len(load_signing_key(key_file)) == 32


def test_signed_link_and_vehicle_work_together(tmp_path: Path, key_file: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *_sim_args(key_file)) as sim,
        MavlinkLink(_signed_driving(sim.connect, key_file)) as link,
    ):
        link.wait_until_ready(TIMEOUT_S)
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        for _ in range(10):
            link.send(Twist(1.0, 0.0))
            pose = link.wait_for_pose(pose.t, TIMEOUT_S).pose
        assert pose.x == pytest.approx(0.1, abs=1e-4)  # 10 signed setpoints, 0.01 s each
        assert link.health().rejected.get("bad_signature", 0) == 0


def test_a_vehicle_that_requires_signing_ignores_an_unsigned_driver(
    tmp_path: Path, key_file: Path
) -> None:
    with mavlink_sim(tmp_path / "sim.log", *_sim_args(key_file)) as sim:
        params = MavlinkLinkParams(
            connect=sim.connect, set_guided=True, connect_timeout_s=TIMEOUT_S, command_timeout_s=0.3
        )
        link = MavlinkLink(params)  # no key: its mode change goes unanswered
        with pytest.raises(LinkError, match="no COMMAND_ACK"):
            link.open()


def test_unsigned_and_replayed_packets_are_rejected_by_the_link(
    tmp_path: Path, key_file: Path, wait_until
) -> None:
    with mavlink_sim(tmp_path / "sim.log", *_sim_args(key_file)) as sim:
        params = MavlinkLinkParams(
            connect=sim.connect, signing_key_file=str(key_file), connect_timeout_s=TIMEOUT_S
        )
        with MavlinkLink(params) as link:
            link.wait_for_pose(-math.inf, TIMEOUT_S)
            impostor = MavlinkConnection(f"udpout:127.0.0.1:{sim.port}", 115200, 1, 1)
            signer = MavlinkConnection(f"udpout:127.0.0.1:{sim.port}", 115200, 1, 1)
            signer.setup_signing(load_signing_key(key_file), require=True, link_id=7)
            try:
                impostor.mav.local_position_ned_send(1, 99.0, 99.0, 0, 0, 0, 0)  # unsigned
                message = signer.mav.local_position_ned_encode(2, 98.0, 98.0, 0, 0, 0, 0)
                packet = message.pack(signer.mav)
                signer.write(packet)  # signed, new: accepted as a message from the vehicle
                signer.write(packet)  # the same signed bytes again: a replay
                assert wait_until(lambda: link.health().rejected.get("bad_signature", 0) >= 2)
            finally:
                impostor.close()
                signer.close()


def test_the_key_is_never_in_the_recorded_config(key_file: Path) -> None:
    config = load_config(None, ["link.kind=mavlink", f'link.mavlink.signing_key_file="{key_file}"'])
    recorded = json.dumps(config_as_dict(config))
    assert str(key_file) in recorded
    assert "correct horse" not in recorded
    assert load_signing_key(key_file).hex() not in recorded


# --- the signing denial of service: a garbage signature stamped in the future ------------

#: MAVLink signing timestamps count 10 µs units since 2015-01-01
_TEN_MINUTES = 10 * 60 * 100_000


def _signed_mav(key: bytes, *, link_id: int, system: int, component: int, verify_first: bool):
    cls = VerifyFirstMAVLink if verify_first else mavlink.MAVLink
    mav = cls(None, srcSystem=system, srcComponent=component)
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = 1  # raised to "now" by the first packet it signs
    return mav


def _heartbeat(mav) -> bytes:
    message = mav.heartbeat_encode(
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
    )
    return bytes(message.pack(mav))


def _received(receiver, packet: bytes) -> str:
    messages = receiver.parse_buffer(packet) or []
    return ",".join(m.get_type() for m in messages)


@pytest.mark.parametrize("verify_first", [False, True], ids=["pymavlink", "verify-first"])
def test_one_poisoning_packet_with_a_future_timestamp(verify_first: bool) -> None:
    """One packet with a valid CRC, the vehicle's stream ids and a garbage signature,
    stamped ten minutes ahead, before the vehicle's own first packet: pymavlink's own check
    stores its timestamp for the stream before it verifies, so every genuine packet after
    it looks replayed; verify-first ignores it. (Since pymavlink's fix of #961 the same
    happens on a stream already running; the end-to-end test below makes that attack.)"""
    key = bytes(range(32))
    genuine = _signed_mav(key, link_id=0, system=1, component=1, verify_first=False)
    forger = _signed_mav(bytes(32), link_id=0, system=1, component=1, verify_first=False)
    receiver = _signed_mav(key, link_id=1, system=1, component=191, verify_first=verify_first)
    receiver.robust_parsing = True
    _heartbeat(genuine)  # the vehicle's clock is running (not yet sent to the receiver)
    forger.signing.timestamp = genuine.signing.timestamp + _TEN_MINUTES
    assert _received(receiver, _heartbeat(forger)) == "BAD_DATA"  # refused either way
    after = [_received(receiver, _heartbeat(genuine)) for _ in range(3)]
    assert after == (["HEARTBEAT"] * 3 if verify_first else ["BAD_DATA"] * 3)


def test_the_poisoning_packet_does_not_stop_the_genuine_vehicle_reaching_the_link(
    tmp_path: Path, key_file: Path, wait_until
) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *_sim_args(key_file)) as sim,
        MavlinkLink(_signed_driving(sim.connect, key_file)) as link,
    ):
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        forger = MavlinkConnection(f"udpout:127.0.0.1:{sim.port}", 115200, 1, 1)
        forger.setup_signing(bytes(32), require=True, link_id=0)  # the vehicle's stream
        try:
            forger.mav.signing.timestamp += _TEN_MINUTES
            forger.mav.heartbeat_send(0, 0, 0, 0, 0)
            assert wait_until(lambda: link.health().rejected.get("bad_signature", 0) >= 1)
            for _ in range(10):  # the genuine vehicle's signed poses keep coming
                link.send(Twist(1.0, 0.0))
                pose = link.wait_for_pose(pose.t, TIMEOUT_S).pose
        finally:
            forger.close()
        assert link.problem() == "" and link.health().rejected["bad_signature"] == 1
