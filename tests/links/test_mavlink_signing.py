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
from rover_driver.links.mavlink_adapter import MavlinkConnection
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


def _sim_args(key: Path) -> list[str]:
    return ["--lockstep", "0.01", "--set", f'simulator.mavlink.signing_key_file="{key}"']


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
    with mavlink_sim(tmp_path / "sim.log", *_sim_args(key_file)) as sim:
        params = MavlinkLinkParams(
            connect=sim.connect,
            signing_key_file=str(key_file),
            set_guided=True,
            arm=True,
            connect_timeout_s=TIMEOUT_S,
        )
        with MavlinkLink(params) as link:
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
