"""Config files: typed sections, defaults with ranges, and messages that say what is wrong."""

from pathlib import Path

import pytest
from rover_driver.app.config import check_link, load_config
from rover_driver.app.trajectory_catalog import build_trajectory, resolve_duration_s
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import Circle, WaypointPath
from rover_driver.errors import ConfigError
from rover_driver.params import apply_overrides

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _write(tmp_path: Path, text: str, name: str = "rover.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_no_file_gives_the_documented_defaults() -> None:
    config = load_config(None)
    assert config.controller.k3 == 5.0 and config.controller.mode == "full"
    assert config.trajectory.name == "paper_aperiodic"
    assert config.service.rate_hz == 100.0
    assert config.source == "<defaults>"


def test_a_file_sets_each_section(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        """
        [controller]
        mode = "paper"
        k1 = 1
        [controller.differentiator]
        bandwidth_R = 50.0
        [vehicle]
        max_speed_mps = 0.8
        [trajectory]
        name = "circle"
        duration_s = 12.5
        [trajectory.circle]
        radius_m = 4.0
        clockwise = true
        [service]
        rate_hz = 200
        [simulator]
        initial_theta_rad = 1.0
        """,
    )
    config = load_config(path)
    assert config.controller.mode == "paper"
    assert config.controller.k1 == 1.0 and isinstance(config.controller.k1, float)
    assert config.controller.differentiator.bandwidth_R == 50.0
    assert config.vehicle.max_speed_mps == 0.8
    assert config.trajectory.params == Circle(radius_m=4.0, clockwise=True)
    assert config.trajectory.duration_s == 12.5
    assert config.service.rate_hz == 200.0
    assert config.simulator.initial_theta_rad == 1.0
    assert config.base_dir == tmp_path.resolve()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[controller]\nk1 = -0.3", r"\[controller\] k1 = -0.3: must be > 0 and <= 100 \(1/s\)"),
        ("[controller]\nmode = 'sideways'", r"mode = 'sideways': must be one of 'paper', 'full'"),
        ("[controller]\nk3 = 'fast'", r"k3 = 'fast': must be a number"),
        ("[controller]\ngain = 1", r"\[controller\] unknown key 'gain'; allowed: mode, k1"),
        ("[vehicle]\nmax_speed_mps = inf", r"max_speed_mps = inf: must be > 0 and <= 50"),
        ("[vehicle]\nmax_speed_mps = nan", r"max_speed_mps = nan: must be > 0"),
        ("[service]\nrate_hz = 5", r"rate_hz = 5: must be >= 10 and <= 1000 \(Hz\)"),
        ("[controller]\nproject_speed_on_heading = 1", r"must be true or false"),
        ("[controller.differentiator]\ndiscretisation = 'euler'", r"must be one of 'zoh'"),
        ("[trajectory]\nname = 'spiral'", r"name = 'spiral': must be one of 'paper_aperiodic'"),
        ("[trajectory]\nduration_s = -2", r"duration_s = -2: must be >= 0"),
        ("[trajectory]\nspeed = 2", r"\[trajectory\] unknown key 'speed'"),
        ("[trajectory.circle]\nradius_m = 0", r"\[trajectory.circle\] radius_m = 0: must be > 0"),
        ("[logging]\nlevel = 'debug'", r"unknown section \[logging\]"),
        (
            "[vehicle]\nmax_speed_mps = 5\nmax_wheel_speed_radps = 20",
            r"max_speed_mps = 5: must be <= 2 \(m/s\), what wheels of 0.1 m at 20 rad/s",
        ),
        (
            "[vehicle]\nmax_yaw_rate_radps = 20\nmax_wheel_speed_radps = 20",
            r"max_yaw_rate_radps = 20: must be <= 8 \(rad/s\), spinning on the spot",
        ),
        (
            "[service]\nrate_hz = 1000\n[link.can]\nbitrate = 125000",
            r"rate_hz = 1000: needs about 3060 CAN frames/s, more than 70 % of what",
        ),
        (
            "[service]\nrate_hz = 200\n[link]\nkind = 'mavlink'\n"
            "[link.mavlink]\nconnect = '/dev/null'\nbaud = 57600",  # a device that exists
            r"setpoints need about 126200 bit/s, more than 80 % of \[link.mavlink\] baud = 57600",
        ),
        (
            "[link]\nkind = 'mavlink'\n[link.mavlink]\nconnect = 'udp:127.0.0.1'",
            r"connect = 'udp:127.0.0.1': udp: needs HOST:PORT",
        ),
        (
            "[link]\nkind = 'mavlink'\n[link.mavlink]\nconnect = 'udpin:127.0.0.1:70000'",
            r"port '70000' must be a number in 1..65535",
        ),
        (
            "[link]\nkind = 'mavlink'\n[link.mavlink]\nconnect = 'foo:bar'",
            r"'foo:bar' is not a connection pymavlink can open; expected udpin:HOST:PORT",
        ),
        (
            "[controller]\nboundary_layer = 0.1",
            r"unknown key 'boundary_layer' \(did you mean 'boundary_layer_rad'\?\)",
        ),
        ("[controler]\nk1 = 1.0", r"unknown section \[controler\] \(did you mean 'controller'\?\)"),
        ("[link]\nkind = 'serial'", r"\[link\] kind = 'serial': must be one of 'can'"),
        ("[link.can]\nbitrate = -5", r"\[link.can\] bitrate = -5: must be >= 0"),
        ("[link.can.ids]\nbase_id = 4096", r"\[link.can.ids\] base_id = 4096: must be >= 0"),
        ("[link.can]\nmax_counter_delta = 2.5", r"max_counter_delta = 2.5: must be a whole number"),
        ("[simulator.plant]\nseed = -1", r"\[simulator.plant\] seed = -1"),
        ("[trajectory.spiral]\nturns = 3", r"\[trajectory.spiral\] is not a known table"),
        ("controller = 3", r"controller = 3: must be a table"),
    ],
)
def test_a_bad_value_names_the_file_the_key_the_value_and_what_is_allowed(
    tmp_path: Path, text: str, expected: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=expected) as info:
        check_link(load_config(path))  # the link's protocol checks are part of the check
    assert str(path) in str(info.value)


def test_invalid_toml_and_missing_files_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[controller\nk1 = 1"))
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "missing.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(binary)


def test_overrides_take_toml_values_and_bare_words() -> None:
    table = apply_overrides(
        {"controller": {"k1": 0.3}},
        ["controller.k1=0.5", "trajectory.name=circle", "trajectory.circle.clockwise=true"],
        "test",
    )
    assert table == {
        "controller": {"k1": 0.5},
        "trajectory": {"name": "circle", "circle": {"clockwise": True}},
    }


@pytest.mark.parametrize("bad", ["k1=3", "controller.k1", "=3", "controller..k1=2"])
def test_malformed_overrides_are_refused(bad: str) -> None:
    with pytest.raises(ConfigError, match=r"expected section\.key=value"):
        apply_overrides({}, [bad], "test")


def test_overrides_are_validated_like_the_file() -> None:
    with pytest.raises(ConfigError, match=r"\[controller\] k2 = 0: must be > 0"):
        load_config(None, ["controller.k2=0"])


def test_a_typo_in_an_unselected_trajectory_table_is_still_caught(tmp_path: Path) -> None:
    path = _write(tmp_path, "[trajectory]\nname = 'line'\n[trajectory.circle]\nradius = 2")
    with pytest.raises(ConfigError, match=r"\[trajectory.circle\] unknown key 'radius'"):
        load_config(path)


def test_waypoint_files_are_found_relative_to_the_config_file(tmp_path: Path) -> None:
    (tmp_path / "route.csv").write_text("t,x,y\n0,0,0\n4,1,0\n", encoding="utf-8")
    path = _write(
        tmp_path, "[trajectory]\nname = 'waypoints'\n[trajectory.waypoints]\nfile = 'route.csv'"
    )
    config = load_config(path)
    trajectory = build_trajectory(config.trajectory.params, config.base_dir)
    assert isinstance(trajectory, WaypointPath)
    assert resolve_duration_s(config.trajectory.duration_s, trajectory) == 4.0


def test_a_waypoint_trajectory_without_a_file_is_refused() -> None:
    config = load_config(None, ["trajectory.name=waypoints"])
    with pytest.raises(ConfigError, match="a waypoint CSV must be given"):
        build_trajectory(config.trajectory.params, config.base_dir)


def test_endless_shapes_run_for_20_s_unless_told() -> None:
    assert resolve_duration_s(0.0, Circle()) == 20.0
    assert resolve_duration_s(7.0, Circle()) == 7.0


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_example_config_loads_and_builds(path: Path) -> None:
    config = load_config(path)
    build_trajectory(config.trajectory.params, config.base_dir)
    assert config.source == str(path)


def test_paper_mode_in_a_file_starts_from_the_papers_gains(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        """
        [controller]
        mode = "paper"
        k3 = 4.0
        """,
    )
    controller = load_config(path).controller
    assert (controller.k1, controller.k2, controller.k3) == (0.30, 0.30, 4.0)
    assert controller.theta_d_dot_source == "differentiator"
    assert controller == ControllerParams.paper(k3=4.0)


def test_a_pose_link_beside_the_wheels_makes_a_split_link_config(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        """
        [link]
        kind = "odrive"
        pose_link = "mavlink"
        [link.mavlink]
        connect = "udpin:127.0.0.1:14560"
        pose_rate_hz = 25.0
        [service]
        pose_timeout_s = 0.2
        """,
    )
    link = load_config(path).link
    assert (link.kind, link.pose_link, link.split) == ("odrive", "mavlink", True)
    assert link.pose_params.connect == "udpin:127.0.0.1:14560"
    assert [kind for kind, _ in link.all_params()] == ["mavlink", "odrive"]
    assert link.name == "odrive, pose from mavlink"
    # the pose timeout is checked against the pose link's rate: 2 periods of 25 Hz
    with pytest.raises(ConfigError, match=r"pose_timeout_s = 0.05: must be >= 0.08 .* 25 Hz"):
        load_config(path, ["service.pose_timeout_s=0.05"])


def test_a_pose_link_of_the_wheels_own_kind_is_the_link_itself(tmp_path: Path) -> None:
    path = _write(tmp_path, '[link]\nkind = "can"\npose_link = "can"\n')
    link = load_config(path).link
    assert not link.split and link.pose_params is None and link.name == "can"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[link]\nkind = "mavlink"\npose_link = "can"\n',
            r"pose_link = 'can' beside kind = 'mavlink': an autopilot drives on its own "
            r"estimate's pose .* kind = 'can' or 'odrive'",
        ),
        (
            '[link]\nkind = "can"\npose_link = "serial"\n',
            r"\[link\] pose_link = 'serial': must be one of '', 'can', 'mavlink', 'odrive'",
        ),
        (
            '[link]\nkind = "odrive"\npose_link = "mavlink"\n[link.mavlink]\nconnect = '
            '"/dev/null"\n[simulator]\nin_process = true\n',
            r"pose_link = 'mavlink' needs \[link.mavlink\] connect on the network",
        ),
        (
            '[link]\nkind = "odrive"\npose_link = "mavlink"\n[simulator]\nin_process = true\n'
            '[service]\nclock = "lockstep"\n',
            r"clock = 'lockstep' with \[link\] pose_link = 'mavlink'",
        ),
        (
            '[link]\nkind = "odrive"\npose_link = "can"\n[link.can]\ninterface = "socketcan"\n'
            "[simulator]\nin_process = true\n",
            r"in_process = true needs \[link.can\] interface = 'virtual' too",
        ),
    ],
)
def test_a_split_link_the_driver_cannot_make_is_refused(tmp_path, text, message) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(_write(tmp_path, text))
