"""The layout's promises that a wrong import would break: the CLI loads no transport
library, link parameters load without their transport, pymavlink is contained."""

import os
import subprocess
import sys

import pytest


def _modules_after(code: str) -> set[str]:
    """The top-level modules loaded in a fresh interpreter after running ``code``."""
    probe = f"import sys\n{code}\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=60
    )
    return set(out.stdout.split())


def test_importing_the_cli_loads_neither_pymavlink_nor_python_can() -> None:
    loaded = _modules_after("import rover_driver.cli")
    assert "rover_driver" in loaded  # the probe ran
    assert not loaded & {"pymavlink", "can", "cantools", "mcap"}


def test_config_validation_and_the_offline_simulation_need_no_transport_library() -> None:
    loaded = _modules_after(
        "from rover_driver.cli import main\n"
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['simulate', '--duration', '1', '--rate', '20'])"
    )
    assert "rover_driver" in loaded
    assert not loaded & {"pymavlink", "can"}


@pytest.mark.parametrize("kind", ["can", "mavlink"])
def test_each_link_kinds_parameters_load_without_its_transport(kind: str) -> None:
    loaded = _modules_after(
        f"from rover_driver.links.base import params_class\nparams_class({kind!r})()"
    )
    assert "rover_driver" in loaded
    assert not loaded & {"pymavlink", "can"}


def test_the_mavlink_modules_leave_the_environment_alone() -> None:
    code = (
        "import os\n"
        "import rover_driver.links.mavlink_link, sim_bridge.mavlink_node\n"
        "assert 'MAVLINK20' not in os.environ, 'MAVLINK20 was set'\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    result = subprocess.run(
        [sys.executable, "-c", code],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr


def test_a_connection_speaks_mavlink_2_without_the_environment_variable() -> None:
    from rover_driver.links.mavlink_adapter import MavlinkConnection  # noqa: PLC0415

    conn = MavlinkConnection("udpout:127.0.0.1:9", 115200, 1, 191)  # loopback, discard port
    try:
        sent: list[bytes] = []
        conn.on_sent(lambda msg: sent.append(bytes(msg.get_msgbuf())))
        conn.mav.heartbeat_send(18, 8, 0, 0, 3)
        assert sent and sent[0][0] == 0xFD  # the MAVLink 2 start byte (MAVLink 1: 0xFE)
    finally:
        conn.close()
