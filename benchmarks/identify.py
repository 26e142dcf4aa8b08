"""``rover-driver identify`` in closed loop (``python -m benchmarks.identify``).

Per simulated rover (the in-process CAN rover in lock-step, ``[simulator.plant]`` response
parameters the driver is not told), the shipped ``configs/sim-can.toml`` run three ways on
its paper trajectory (RMS over its second half): with the config's own values
(**defaults**: no dead time, the config's acceleration limits), with the fragment
``identify`` wrote after driving its excitation (**identified**), and with the fragment the
true parameters give by the same rule (**true**:
:func:`rover_driver.app.identify.fragment_of`). Beside each, what identify recovered.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from rover_driver.app.config import load_config
from rover_driver.app.identify import can_feedback_window_s, fragment_of, values_toml
from rover_driver.app.stack import build_stack
from rover_driver.cli import main as cli
from rover_driver.control.identification import ChannelModel
from rover_driver.service import ExitReason

from benchmarks.common import Row, format_table

ROOT = Path(__file__).resolve().parents[1]
SIM_CAN = ROOT / "configs" / "sim-can.toml"
#: rovers the config does not describe (wheel-level dead time, lag, ramp, gain)
ROVERS = {
    "lagging (0.1 s + τ 0.2 s)": {
        "command_delay_s": 0.1,
        "wheel_time_constant_s": 0.2,
        "max_wheel_accel_radps2": 10.0,
        "wheel_gain": 1.0,
    },
    "slow ramp (6 rad/s²), gain 0.9": {
        "command_delay_s": 0.05,
        "wheel_time_constant_s": 0.1,
        "max_wheel_accel_radps2": 6.0,
        "wheel_gain": 0.9,
    },
    "late (0.15 s), gain 1.1": {
        "command_delay_s": 0.15,
        "wheel_time_constant_s": 0.05,
        "max_wheel_accel_radps2": 30.0,
        "wheel_gain": 1.1,
    },
    "nearly as configured (20 ms)": {
        "command_delay_s": 0.02,
        "wheel_time_constant_s": 0.03,
        "max_wheel_accel_radps2": 30.0,
        "wheel_gain": 1.0,
    },
}
QUICK = ("lagging (0.1 s + τ 0.2 s)",)
#: the CAN link's wheel-feedback check reads a wheel that lags a command by more than its
#: tolerance for 0.5 s as another node driving it (impersonation): with the defaults the
#: lagging rovers end in that failsafe at once, so the defaults run with the window the
#: true parameters give (the fragments carry their own)
DEFAULTS_WINDOW = "link.can.feedback_window_s"
#: the RMS is taken from this trajectory time on (s)
SCORE_FROM_S = 10.0


def _plant_sets(plant: dict[str, float]) -> list[str]:
    return [f"simulator.plant.{k}={v!r}" for k, v in plant.items()] + ["service.clock=lockstep"]


def _true_fragment(plant: dict[str, float]) -> dict[str, dict[str, float]]:
    config = load_config(SIM_CAN)
    vehicle = config.vehicle
    r, b = vehicle.wheel_radius_m, vehicle.track_width_m
    a = plant["max_wheel_accel_radps2"]
    common = {
        "delay_s": plant["command_delay_s"],
        "gain": plant["wheel_gain"],
        "time_constant_s": plant["wheel_time_constant_s"],
    }
    speed = ChannelModel(accel=r * a, decel=r * a, **common)
    turn = ChannelModel(accel=2 * r * a / b, decel=2 * r * a / b, **common)
    values = fragment_of(speed, turn)
    values["link.can"] = {"feedback_window_s": can_feedback_window_s(speed, vehicle)}
    return values


def _identify(plant: dict[str, float], fragment: Path) -> dict:
    argv = ["identify", "--config", str(SIM_CAN), "--quiet", "--json", "-o", str(fragment)]
    for item in _plant_sets(plant):
        argv += ["--set", item]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert cli(argv) == 0
    return json.loads(out.getvalue().strip().splitlines()[-1])


def _rms(plant: dict[str, float], layers: list[Path], sets: tuple[str, ...] = ()) -> float:
    """RMS position error over the run's second half (the paper's start is 1.4 m off the
    reference: the first seconds measure the approach, not the tracking); nan if it did
    not finish."""
    config = load_config(
        SIM_CAN, [*_plant_sets(plant), "recording.enabled=false", *sets], layers=layers
    )
    with build_stack(config, keep_trace=True) as stack:
        result = stack.service.run()
    trace = result.trace
    if result.reason is not ExitReason.FINISHED or trace is None:
        return math.nan
    late = trace.t >= SCORE_FROM_S
    return float(np.sqrt(np.mean(trace.position_error_m[late] ** 2)))


@functools.cache  # the suite's two tests of it share one measurement
def measure(names: tuple[str, ...]) -> list[dict]:
    cells = []
    with tempfile.TemporaryDirectory() as scratch:
        for k, name in enumerate(names):
            plant = ROVERS[name]
            identified = Path(scratch) / f"identified{k}.toml"
            fit = _identify(plant, identified)
            true = Path(scratch) / f"true{k}.toml"
            true_values = _true_fragment(plant)
            true.write_text(values_toml(true_values))
            window = true_values["link.can"]["feedback_window_s"]
            cells.append(
                {
                    "rover": name,
                    "plant": plant,
                    "fit": fit,
                    "defaults_m": _rms(plant, [], (f"{DEFAULTS_WINDOW}={window!r}",)),
                    "identified_m": _rms(plant, [identified]),
                    "true_m": _rms(plant, [true]),
                }
            )
    return cells


def table(cells: list[dict]) -> str:
    head = (
        "| rover | defaults RMS | identified RMS | true RMS | identified / true | "
        "defaults / identified | identified: dead time, τ, speed accel, gain |"
    )
    lines = [head, "|---|---|---|---|---|---|---|"]
    for c in cells:
        speed = c["fit"]["speed"]["model"]
        lines.append(
            f"| {c['rover']} | {c['defaults_m'] * 1e3:.1f} mm | {c['identified_m'] * 1e3:.1f} mm"
            f" | {c['true_m'] * 1e3:.1f} mm | {c['identified_m'] / c['true_m']:.2f} | "
            f"{c['defaults_m'] / c['identified_m']:.1f}× | {speed['delay_s'] * 1e3:.0f} ms, "
            f"{speed['time_constant_s']:.3f} s, {speed['accel']:.2f} m/s², {speed['gain']:.3f} |"
        )
    return "\n".join(lines)


def run(quick: bool = False) -> list[Row]:
    cells = measure(QUICK if quick else tuple(ROVERS))
    rows = []
    for c in cells:
        for key in ("defaults_m", "identified_m", "true_m"):
            rows.append(Row("identify", f"{c['rover']}: RMS with {key[:-2]}", c[key], "m"))
        rows.append(
            Row(
                "identify", f"{c['rover']}: identified / true", c["identified_m"] / c["true_m"], "×"
            )
        )
    return rows


def main() -> None:
    cells = measure(tuple(ROVERS))
    print(table(cells))
    rows = []
    for c in cells:
        rows.append(
            Row(
                "identify", f"{c['rover']}: identified / true", c["identified_m"] / c["true_m"], "×"
            )
        )
    print(format_table(rows))


if __name__ == "__main__":
    main()
