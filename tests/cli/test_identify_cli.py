"""``rover-driver identify``: the recorded ArduPilot fits of summary.md reproduced, the
fragment it writes layered onto a run's config, and the excitation driven on simulated
rovers with response parameters it was not told (over the real link code, lock-step), each
recovered."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from rover_driver.app.config import load_config
from rover_driver.cli import main

ROOT = Path(__file__).resolve().parents[2]
RECORDING = ROOT / "tests" / "data" / "ardupilot-rover-skid"
SIM_CAN = ROOT / "configs" / "sim-can.toml"
SIM_ODRIVE = ROOT / "configs" / "sim-odrive.toml"

#: ../shared/data/ardupilot-rover-skid/summary.md, section 1, the truth fits (RL_FOPDT for
#: speed on sequence a, RL_SOPDT for turn rate on sequence c)
SUMMARY_SPEED = {"delay_s": 0.052, "accel": 0.973, "decel": 1.033, "time_constant_s": 0.128}
SUMMARY_TURN = {"accel": 2.138, "decel": 2.147, "natural_frequency_radps": 36.847, "damping": 0.143}


def _identify_json(capsys, *argv: str) -> dict:
    assert main(["identify", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def recorded_fit(tmp_path_factory):
    """identify --from-csv on the recording (truth), its JSON and its fragment."""
    fragment = tmp_path_factory.mktemp("fit") / "rover.toml"
    out = io.StringIO()  # (module scope: capsys is per test)
    with contextlib.redirect_stdout(out):
        code = main(
            [
                "identify",
                "--from-csv",
                str(RECORDING),
                "--source",
                "truth",
                "-o",
                str(fragment),
                "--json",
            ]
        )
    assert code == 0
    return json.loads(out.getvalue().strip().splitlines()[-1]), fragment


def test_the_recorded_ardupilot_is_fitted_as_summary_md_says_within_ten_percent(recorded_fit):
    result, _ = recorded_fit
    speed, turn = result["speed"]["model"], result["turn"]["model"]
    assert speed["order"] == 1 and turn["order"] == 2  # ArduPilot's turn loop rings
    for key, value in SUMMARY_SPEED.items():
        assert speed[key] == pytest.approx(value, rel=0.10), key
    for key, value in SUMMARY_TURN.items():
        assert turn[key] == pytest.approx(value, rel=0.10), key
    # scored on the sequences the fit did not use, as summary.md's validation columns
    held = result["speed"]["held_out_share"]
    assert set(held) == {
        "b_reverse",
        "c_turn_rate_steps",
        "e_turn_rate_chirp",
        "f_speed_chirp",
        "h_circle",
    }
    assert max(held.values()) < 0.03  # summary.md: 1.7–2.3 %
    assert max(result["turn"]["held_out_share"].values()) < 0.02  # summary.md: 0.9–1.7 %


def test_the_fragment_is_what_run_layers_on_a_base_config(recorded_fit, capsys):
    result, fragment = recorded_fit
    config = load_config(SIM_CAN, layers=[fragment])
    expected = result["fragment"]
    assert config.vehicle.max_accel_mps2 == expected["vehicle"]["max_accel_mps2"]
    assert config.vehicle.max_accel_mps2 == pytest.approx(0.95 * 0.973, rel=0.05)
    assert config.vehicle.max_yaw_accel_radps2 == pytest.approx(0.95 * 2.138, rel=0.05)
    assert config.controller.actuator_delay_s == expected["controller"]["actuator_delay_s"]
    # 2ζ/ωn of the turn loop plus its dead time: 2 · 0.143 / 36.8 = 7.8 ms
    assert config.controller.actuator_delay_s == pytest.approx(0.0078, abs=0.003)
    # the rest is the base's, and run / check-config take the same layering
    assert config.vehicle.max_speed_mps == load_config(SIM_CAN).vehicle.max_speed_mps
    assert main(["check-config", "--config", str(SIM_CAN), "--config", str(fragment)]) == 0
    assert "+ " + str(fragment) in capsys.readouterr().out


def test_offline_fits_take_no_config_and_say_so(capsys):
    code = main(["identify", str(SIM_CAN), "--from-csv", str(RECORDING)])
    assert code == 2
    assert "no config" in capsys.readouterr().err


def _random_rover(rng: np.random.Generator) -> dict[str, float]:
    return {
        "command_delay_s": float(rng.uniform(0.0, 0.12)),
        "wheel_time_constant_s": float(rng.uniform(0.05, 0.3)),
        "max_wheel_accel_radps2": float(rng.uniform(6.0, 30.0)),
        "wheel_gain": float(rng.uniform(0.8, 1.2)),
    }


#: 10 rovers the driver is not told about: 5 on the project's CAN protocol, 5 as ODrive axes
ROVERS = [
    (SIM_CAN if k < 5 else SIM_ODRIVE, _random_rover(np.random.default_rng(100 + k)))
    for k in range(10)
]
#: the excitation, shortened for the suite (the default one lasts 60 s)
SHORT = ["identify.step_s=1.5", "identify.rest_s=1.0", "identify.chirp_s=5"]


@pytest.mark.parametrize(("config", "plant"), ROVERS, ids=[f"rover{k}" for k in range(10)])
def test_identify_recovers_a_random_rovers_response_over_its_link(config, plant, capsys):
    sets = [f"simulator.plant.{key}={value!r}" for key, value in plant.items()]
    sets += [*SHORT, "service.clock=lockstep"]
    argv = ["--config", str(config), "--quiet"]
    for item in sets:
        argv += ["--set", item]
    result = _identify_json(capsys, *argv)
    loaded = load_config(config)
    radius, track = loaded.vehicle.wheel_radius_m, loaded.vehicle.track_width_m
    period_s = 1.0 / loaded.service.rate_hz
    wheel_accel = plant["max_wheel_accel_radps2"]
    expected = {
        "speed": radius * wheel_accel,  # both wheels ramp together
        "turn": 2.0 * radius * wheel_accel / track,  # in place: opposite
    }
    # the simulated rover applies a command at the first plant step (one loop period in
    # lock-step) that starts at or after its due time: the dead time it has
    effective_delay_s = math.ceil(plant["command_delay_s"] / period_s - 1e-9) * period_s
    for channel in ("speed", "turn"):
        model = result[channel]["model"]
        assert model["order"] == 1  # a wheel's lag: first order
        assert abs(model["delay_s"] - plant["command_delay_s"]) <= period_s, channel
        assert model["delay_s"] == pytest.approx(effective_delay_s, abs=0.003), channel
        assert model["time_constant_s"] == pytest.approx(plant["wheel_time_constant_s"], rel=0.1)
        assert model["gain"] == pytest.approx(plant["wheel_gain"], rel=0.1)
        assert model["accel"] == pytest.approx(expected[channel], rel=0.1), channel
        assert model["decel"] == pytest.approx(expected[channel], rel=0.1), channel
        assert result[channel]["held_out_share"]  # a chirp scored it
        assert math.isfinite(result[channel]["fit_share"])
    # each wheel on its own, from the link's wheel setpoints and reported speeds (the
    # project's RoverWheelFeedback, ODrive's encoder estimates): the plant's own figures
    for channel in ("left wheel", "right wheel"):
        model = result[channel]["model"]
        assert model["order"] == 1, channel
        assert model["delay_s"] == pytest.approx(effective_delay_s, abs=0.003), channel
        assert model["time_constant_s"] == pytest.approx(plant["wheel_time_constant_s"], rel=0.1)
        assert model["gain"] == pytest.approx(plant["wheel_gain"], rel=0.1), channel
        assert model["accel"] == pytest.approx(wheel_accel, rel=0.1), channel
        assert model["decel"] == pytest.approx(wheel_accel, rel=0.1), channel
        assert result[channel]["held_out_share"]["chirps"] < 0.05, channel


def test_a_folder_that_is_not_a_recording_is_one_clear_error(tmp_path, capsys):
    assert main(["identify", "--from-csv", str(tmp_path)]) == 1
    assert "no sequences.csv" in capsys.readouterr().err
    (tmp_path / "sequences.csv").write_text("sequence,file\na_steps,seq_a.csv\n")
    (tmp_path / "seq_a.csv").write_text("row_type,t_s\ncmd,not-a-number\n")
    assert main(["identify", "--from-csv", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "seq_a.csv: not a sequence file of this layout" in err
    assert "Traceback" not in err


def test_identify_needs_a_vehicle_or_recorded_data(capsys):
    assert main(["identify"]) == 2
    assert "a config file is needed" in capsys.readouterr().err


def test_a_rover_pushed_out_of_its_area_is_stopped_and_nothing_is_fitted(capsys):
    # a 0.4 m/s push the excitation does not command: the rover drifts towards the edge
    # of a 1 m area; the run stops it before it would leave (exit 4, the failsafe's)
    argv = ["identify", "--config", str(SIM_CAN), "--quiet"]
    for item in (
        "simulator.plant.disturbance.v_constant_mps=0.4",
        "identify.area_m=1.0",
        "service.clock=lockstep",
    ):
        argv += ["--set", item]
    assert main(argv) == 4
    out = capsys.readouterr()
    assert "would leave [identify] area_m = 1 m" in out.out + out.err
    assert "nothing fitted" in out.out
