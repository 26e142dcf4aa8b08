"""``rover-driver identify``: a rover's actuator response from recorded data, and the
config fragment that tells the driver about it.

Where the data comes from (each a :class:`Dataset`: per channel, named parts, each with the
samples the fit uses and the samples held out to score it):

* :func:`from_csv_dir`: a folder of sequence files in the layout of
  ``../shared/data/ardupilot-rover-skid/`` (``sequences.csv`` + ``seq_*.csv``: ``cmd`` rows,
  a zero-order hold of the setpoints; ``pose`` rows at ``t_vehicle_s``). A channel is
  fitted on the sequences named ``*steps*`` that exercise it (for speed: with the turn
  command at zero) and scored on every other sequence that exercises it — the layout of
  ``summary.md``'s section 1. A sequence with a gap in its setpoints is left out (the
  vehicle's own timeout acts in it, which the model does not know);
* :func:`from_log`: an MCAP log of ``run`` (or of a live ``identify``): the commands sent
  (``/rover/control``'s v and ω at each period) and the rates from the poses
  (:func:`~rover_driver.control.identification.rates_from_poses`) at the time each was
  measured on the run's clock. The first :data:`FIT_SHARE` of the run is fitted, the rest
  held out.

:func:`identify` fits both channels (:mod:`rover_driver.control.identification`);
:func:`fragment_toml` writes what ``run`` accepts (``--config base.toml --config
FRAGMENT.toml``); :func:`identify_figure` draws measured against model.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from rover_driver.app.config import Config
from rover_driver.app.wheel_traffic import WHEELS, wheel_traces
from rover_driver.control.excitation import ExcitationPlan, plan_excitation
from rover_driver.control.identification import (
    ChannelFit,
    ChannelModel,
    Recording,
    fit_channel,
    rates_from_poses,
    respond,
    score,
)
from rover_driver.control.kinematics import VehicleParams
from rover_driver.errors import ConfigError, RecordingError
from rover_driver.extras import need
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_link import FEEDBACK_TOLERANCE_FRACTION
from rover_driver.recording.reader import LogContents

__all__ = [
    "CHANNELS",
    "Dataset",
    "Identified",
    "Part",
    "can_feedback_window_s",
    "config_fragment",
    "format_identified",
    "fragment_of",
    "fragment_toml",
    "from_csv_dir",
    "from_log",
    "identified_as_dict",
    "identify",
    "identify_figure",
    "values_toml",
]

#: the two channels: forward speed (first-order lag) and turn rate (second order)
CHANNELS = ("speed", "turn")
#: a second-order lag is kept only if it brings the fit's RMS to this share of the first's
SECOND_ORDER_GAIN = 0.9
#: ... and only if it rings below this (rad/s): one at the fit's bound fits sampling noise
RINGING_MAX_RADPS = 200.0
#: each wheel's own response, where the command link reports wheel speeds (from a log)
WHEEL_CHANNELS = tuple(f"{wheel} wheel" for wheel in WHEELS)
_UNITS = {
    "speed": ("m/s", "m/s²"),
    "turn": ("rad/s", "rad/s²"),
    **{channel: ("rad/s", "rad/s²") for channel in WHEEL_CHANNELS},
}
#: a log without segments is fitted on its first share of time and scored on the rest
FIT_SHARE = 0.6
#: how the event that records a live identify's plan begins (JSON follows)
PLAN_EVENT = "identify excitation plan: "
#: the fragment's limits are this share of the measured ones: the driver's limiter, not
#: the rover's, is the one that acts
LIMIT_MARGIN = 0.95
#: the CSV columns of each channel: (command, reported response, simulator truth)
_CSV_COLUMNS = {
    "speed": ("cmd_vx_mps", "v_body_mps", "truth_v_body_mps"),
    "turn": ("cmd_yaw_rate_radps", "yawspeed_radps", "truth_yaw_rate_radps"),
}


@dataclass(frozen=True)
class Part:
    """A named stretch of one channel's data: ``fit`` marks the samples the fit uses,
    ``held_out`` the samples that score it (never both)."""

    name: str
    recording: Recording
    fit: np.ndarray
    held_out: np.ndarray


@dataclass(frozen=True)
class Dataset:
    source: str
    channels: dict[str, list[Part]]


def _load_csv_sequence(path: Path, source: str) -> dict[str, Recording] | None:
    """Both channels of one sequence file; None if its setpoint stream has a gap. A file
    that is not one (missing, a column missing, a value not a number, times out of order)
    is a RecordingError naming it."""
    try:
        return _read_csv_sequence(path, source)
    except (OSError, KeyError, ValueError, IndexError) as exc:
        raise RecordingError(f"{path}: not a sequence file of this layout: {exc!r}") from exc


def _read_csv_sequence(path: Path, source: str) -> dict[str, Recording] | None:
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if any(r["row_type"] == "cmd" and r["sending"] != "1" for r in rows):
        return None
    result = {}
    for channel, (command_key, reported_key, truth_key) in _CSV_COLUMNS.items():
        key = truth_key if source == "truth" else reported_key
        commands = [
            (float(r["t_s"]), float(r[command_key] or 0.0)) for r in rows if r["row_type"] == "cmd"
        ]
        samples = [
            (float(r["t_vehicle_s"]), float(r[key]))
            for r in rows
            if r["row_type"] == "pose" and r[key] and r["t_vehicle_s"]
        ]
        c, s = np.array(commands), np.array(samples)
        result[channel] = Recording(c[:, 0], c[:, 1], s[:, 0], s[:, 1])
    return result


def from_csv_dir(directory: Path, source: str = "estimate") -> Dataset:
    """The sequences of a recording folder (``source``: ``estimate``, what the autopilot
    reports, or ``truth``, the simulator's state)."""
    if source not in ("estimate", "truth"):
        raise ConfigError(f"--source {source}: 'estimate' or 'truth'")
    index = directory / "sequences.csv"
    if not index.is_file():
        raise RecordingError(f"{directory}: no sequences.csv (not a recording folder)")
    channels: dict[str, list[Part]] = {c: [] for c in CHANNELS}
    with index.open(newline="") as handle:
        entries = list(csv.DictReader(handle))
    for entry in entries:
        if "sequence" not in entry or "file" not in entry:
            raise RecordingError(f"{index}: needs the columns 'sequence' and 'file'")
        name = entry["sequence"]
        sequence = _load_csv_sequence(directory / entry["file"], source)
        if sequence is None:
            continue
        turn_commanded = bool(np.ptp(sequence["turn"].command) > 0.0)
        for channel, rec in sequence.items():
            if not np.ptp(rec.command) > 0.0:
                continue  # held at zero: only the estimate's noise
            fitted = "steps" in name and (channel == "turn" or not turn_commanded)
            every = np.ones(len(rec.sample_t), bool)
            channels[channel].append(Part(name, rec, every & fitted, every & (not fitted)))
    for channel, parts in channels.items():
        if not any(p.fit.any() for p in parts):
            raise RecordingError(f"{directory}: no '*steps*' sequence exercises the {channel}")
    return Dataset(f"{directory} ({source})", channels)


def from_log(contents: LogContents) -> Dataset:
    """The commands and pose-derived rates of a run's log (see the module's docstring).
    The log of a live ``identify`` carries its plan (:data:`PLAN_EVENT`): each channel is
    then fitted on its steps and scored on its chirp."""
    rows = contents.control
    commands = np.array([(r.t, r.v, r.omega) for r in rows], dtype=float)
    seen: dict[float, tuple[float, float, float, float, float]] = {}
    for r in rows:
        if None in (r.pose_t, r.pose_age_s, r.x, r.y, r.theta) or r.pose_t in seen:
            continue
        assert r.pose_age_s is not None and r.x is not None and r.y is not None
        assert r.pose_t is not None and r.theta is not None
        plan_t = math.nan if r.trajectory_t is None else r.trajectory_t
        seen[r.pose_t] = (r.t - r.pose_age_s, r.x, r.y, r.theta, plan_t)
    poses = np.array(sorted(seen.values()))
    if len(commands) < 10 or len(poses) < 10:
        raise RecordingError(f"{contents.path}: too few control periods or poses to fit")
    poses = poses[np.concatenate([[True], np.diff(poses[:, 0]) > 0.0])]
    finite = np.all(np.isfinite(poses[:, :4]), axis=1)
    poses, commands = poses[finite], commands[np.all(np.isfinite(commands), axis=1)]
    if len(commands) < 10 or len(poses) < 10:
        raise RecordingError(f"{contents.path}: too few finite control periods or poses")
    t, plan_t = poses[:, 0], poses[:, 4]
    speed, turn = rates_from_poses(t, poses[:, 1], poses[:, 2], poses[:, 3])
    plan = plan_of_log(contents)
    channels = {}
    for channel, column, response in (("speed", 1, speed), ("turn", 2, turn)):
        rec = Recording(commands[:, 0], commands[:, column], t, response, differenced=True)
        if plan is None:
            split = t[0] + FIT_SHARE * (t[-1] - t[0])
            channels[channel] = [Part("log", rec, t <= split, t > split)]
            continue
        roles = _roles(plan, channel, plan_t)
        nothing = np.zeros(len(t), bool)
        channels[channel] = [
            Part(f"{channel} steps", rec, roles == "fit", nothing),
            Part(f"{channel} chirp", rec, nothing, roles == "check"),
        ]
        if not channels[channel][0].fit.any():
            raise RecordingError(f"{contents.path}: the log has none of the {channel} steps")
    channels.update(_wheel_channels(contents, plan))
    return Dataset(str(contents.path), channels)


def _wheel_channels(contents: LogContents, plan: ExcitationPlan | None) -> dict[str, list[Part]]:
    """Each wheel's setpoints and reported speeds (:func:`wheel_traces`, from the log's
    wire traffic) on the run's clock. A live identify's wheels are fitted on the speed
    steps (both wheels step together, forward and back, from rest) and scored on both
    chirps, a sample's plan time being that of the control period it arrived in (fitting
    the turn steps too would run the model through the speed chirp between them on every
    evaluation: 50× the time for the same parameters); a run's log as its speed is."""
    traces = wheel_traces(contents)
    if not traces or not contents.control:
        return {}
    # the log's times on the run's clock (the control periods carry both)
    log_s = np.array(contents.control_ns, dtype=np.int64)
    run_s = np.array([r.t for r in contents.control], dtype=float)
    origin_ns = int(log_s[0])
    offset_s = float(np.median(run_s - (log_s - origin_ns) * 1e-9))
    plan_of_period = np.array(
        [math.nan if r.trajectory_t is None else r.trajectory_t for r in contents.control]
    )
    channels = {}
    for channel, trace in zip(WHEEL_CHANNELS, traces, strict=True):
        command_t = trace.command_t - origin_ns * 1e-9 + offset_s
        t = trace.sample_t - origin_ns * 1e-9 + offset_s
        rec = Recording(command_t, trace.command, t, trace.response)
        if plan is None:
            split = t[0] + FIT_SHARE * (t[-1] - t[0])
            channels[channel] = [Part("log", rec, t <= split, t > split)]
            continue
        period = np.searchsorted(run_s, t, side="right") - 1
        plan_t = np.where(period >= 0, plan_of_period[np.maximum(period, 0)], math.nan)
        speed, turn = (_roles(plan, exercised, plan_t) for exercised in CHANNELS)
        nothing = np.zeros(len(t), bool)
        channels[channel] = [
            Part("speed steps", rec, speed == "fit", nothing),
            Part("chirps", rec, nothing, (speed == "check") | (turn == "check")),
        ]
    return channels


def _roles(plan: ExcitationPlan, channel: str, plan_t: np.ndarray) -> np.ndarray:
    """Each sample's role on ``channel``: ``fit``, ``check`` or ``""`` (another channel's
    segment, a rest, or not tracking). A sample's segment is the one its plan time is in."""
    roles = np.full(len(plan_t), "", dtype=object)
    for segment in plan.segments:
        if segment.channel == channel:
            inside = (plan_t >= segment.start_s) & (plan_t < segment.end_s)
            roles[inside] = segment.role
    # the rest after a step shows the return to zero: it belongs to the step before it
    for before, rest in zip(plan.segments, plan.segments[1:], strict=False):
        if rest.channel == "rest" and before.channel == channel:
            roles[(plan_t >= rest.start_s) & (plan_t < rest.end_s)] = before.role
    return roles


def excitation_for(config: Config) -> ExcitationPlan:
    """The excitation of ``config``'s vehicle: within its ``[vehicle]`` limits and
    ``[identify]``, and within what the command link takes for obeying (the CAN link's
    wheel-feedback check: a step larger than it would read as impersonation on a slow
    rover, and stop the run)."""
    params = config.link.params
    if isinstance(params, CanLinkParams) and config.link.kind == "can":
        tolerance, fraction = params.feedback_tolerance_radps, FEEDBACK_TOLERANCE_FRACTION
    else:
        tolerance, fraction = math.inf, 0.0
    return plan_excitation(config.vehicle, config.identify, tolerance, fraction)


def plan_event(plan: ExcitationPlan) -> str:
    """The event a live ``identify`` records at its start: the plan, as JSON."""
    return PLAN_EVENT + json.dumps({"area_m": plan.area_m, "segments": plan.as_records()})


def plan_of_log(contents: LogContents) -> ExcitationPlan | None:
    """The excitation plan a live ``identify`` recorded in its log (None: a ``run`` log)."""
    for _, _, text in contents.logs:
        if text.startswith(PLAN_EVENT):
            try:
                data = json.loads(text[len(PLAN_EVENT) :])
                return ExcitationPlan.from_records(data["segments"], float(data["area_m"]))
            except (ValueError, KeyError, TypeError) as exc:
                raise RecordingError(f"{contents.path}: unreadable excitation plan: {exc}") from exc
    return None


@dataclass(frozen=True)
class ChannelResult:
    fit: ChannelFit
    held_out: dict[str, float]  # part → RMS share of its range, on held-out samples

    @property
    def model(self) -> ChannelModel:
        return self.fit.model


@dataclass(frozen=True)
class Identified:
    source: str
    channels: dict[str, ChannelResult]

    @property
    def speed(self) -> ChannelModel:
        return self.channels["speed"].model

    @property
    def turn(self) -> ChannelModel:
        return self.channels["turn"].model


def identify(data: Dataset) -> Identified:
    """Both channels fitted on their fit samples and scored on the held-out ones. Each is
    fitted with a first-order lag and with a second-order one; the second is kept only if
    it oscillates (ζ < 1: an overdamped one is a first-order lag and a shorter dead time;
    ωn below :data:`RINGING_MAX_RADPS`)
    and its RMS is at most :data:`SECOND_ORDER_GAIN` of the first's (a wheel's lag is first
    order, ArduPilot's turn-rate loop second)."""
    results = {}
    for channel, parts in data.channels.items():
        try:
            fits = [
                fit_channel([(p.recording, p.fit) for p in parts], second_order=second)
                for second in (False, True)
            ]
        except ValueError as exc:  # too few samples to fit on
            raise RecordingError(f"{data.source}: the {channel} cannot be fitted: {exc}") from exc
        second = fits[1].model
        oscillates = second.damping < 1.0 and second.natural_frequency_radps < RINGING_MAX_RADPS
        better = fits[1].rms <= SECOND_ORDER_GAIN * fits[0].rms
        fit = fits[1] if oscillates and better else fits[0]
        held_out = {
            p.name: score(p.recording, fit.model, p.held_out) for p in parts if p.held_out.sum() > 2
        }
        results[channel] = ChannelResult(fit, held_out)
    return Identified(data.source, results)


def _limit_text(value: float, unit: str) -> str:
    return "none seen" if math.isinf(value) else f"{value:.3g} {unit}"


def describe(channel: str, model: ChannelModel) -> str:
    """One line: the model's parameters with units."""
    accel_unit = _UNITS[channel][1]
    lag = (
        f"ωn {model.natural_frequency_radps:.3g} rad/s, ζ {model.damping:.3g}"
        if model.second_order
        else f"τ {model.time_constant_s:.3g} s"
    )
    return (
        f"dead time {model.delay_s * 1e3:.0f} ms, accel {_limit_text(model.accel, accel_unit)},"
        f" decel {_limit_text(model.decel, accel_unit)}, gain {model.gain:.3f}, {lag}"
    )


def format_identified(result: Identified) -> str:
    """The fits as the command prints them."""
    lines = [f"identified from {result.source}"]
    for channel, item in result.channels.items():
        unit = _UNITS[channel][0]
        order = "second" if item.model.second_order else "first"
        lines.append(
            f"  {channel}: dead time → slew limit → gain → {order}-order lag: "
            f"{describe(channel, item.model)}"
        )
        lines.append(f"    fit: RMS {item.fit.rms:.4f} {unit} ({item.fit.share:.1%} of the range)")
        if item.held_out:
            scores = ", ".join(f"{name} {share:.1%}" for name, share in item.held_out.items())
            lines.append(f"    held out (RMS / range): {scores}")
        else:
            lines.append("    held out: no samples (nothing scored the fit)")
    return "\n".join(lines)


def identified_as_dict(
    result: Identified, fragment: dict[str, dict[str, float]] | None = None
) -> dict[str, Any]:
    """The fits as plain data (``identify --json``): per channel the model's parameters
    (SI; a slew limit never reached is null), the fit's RMS and share, the held-out shares;
    and the ``fragment`` written (default :func:`fragment_values`)."""
    out: dict[str, Any] = {"source": result.source}
    for channel, item in result.channels.items():
        model = {
            key: (None if isinstance(value, float) and math.isinf(value) else value)
            for key, value in dataclasses.asdict(item.model).items()
        }
        model["order"] = 2 if item.model.second_order else 1
        out[channel] = {
            "model": model,
            "fit_rms": item.fit.rms,
            "fit_share": item.fit.share,
            "held_out_share": item.held_out,
        }
    out["fragment"] = fragment if fragment is not None else fragment_values(result)
    return out


def _limit(value: float) -> float | None:
    return None if math.isinf(value) else round(LIMIT_MARGIN * value, 4)


def fragment_values(result: Identified) -> dict[str, dict[str, float]]:
    """The config keys the fit sets: ``[vehicle]`` acceleration limits (the rover's own,
    :data:`LIMIT_MARGIN` of them) and ``[controller] actuator_delay_s`` (the turn channel's
    dead time plus its lag's delay: what the controller's lead and the mismatch monitor
    take as the rover's response)."""
    return fragment_of(result.speed, result.turn)


def fragment_of(speed: ChannelModel, turn: ChannelModel) -> dict[str, dict[str, float]]:
    """:func:`fragment_values` of two channel models (fitted, or known)."""
    vehicle: dict[str, float] = {}
    for key, value in (
        ("max_accel_mps2", _limit(speed.accel)),
        ("max_decel_mps2", _limit(speed.decel)),
        ("max_yaw_accel_radps2", _limit(min(turn.accel, turn.decel))),
    ):
        if value is not None:
            vehicle[key] = value
    controller = {"actuator_delay_s": round(turn.equivalent_delay_s, 4)}
    return {"vehicle": vehicle, "controller": controller}


def values_toml(values: dict[str, dict[str, float]]) -> str:
    """Config values as TOML tables (no comments)."""
    lines: list[str] = []
    for section, keys in values.items():
        if keys:
            lines += [f"[{section}]", *(f"{key} = {value!r}" for key, value in keys.items()), ""]
    return "\n".join(lines)


def can_feedback_window_s(speed: ChannelModel, vehicle: VehicleParams) -> float:
    """How long the CAN link should let the wheels contradict their setpoint before it
    calls it impersonation (``[link.can] feedback_window_s``): twice the time a wheel
    needs to settle after a command (dead time + 3 × its lag's delay), plus the time its
    own ramp takes to the largest wheel speed; at least the default 0.5 s."""
    lag_s = speed.equivalent_delay_s - speed.delay_s
    settle_s = speed.delay_s + 3.0 * lag_s
    ramp_s = 0.0
    if math.isfinite(speed.accel):
        ramp_s = vehicle.max_wheel_speed_radps * vehicle.wheel_radius_m / speed.accel
    return max(0.5, round(2.0 * settle_s + ramp_s, 2))


def config_fragment(result: Identified, config: Config | None) -> dict[str, dict[str, float]]:
    """:func:`fragment_values`, and on the project's CAN link (``config`` known: a live
    identify) the wheel-feedback window its lagging wheels need."""
    values = fragment_values(result)
    if config is not None and config.link.kind == "can":
        window_s = can_feedback_window_s(result.speed, config.vehicle)
        values["link.can"] = {"feedback_window_s": window_s}
    return values


def fragment_toml(
    result: Identified,
    *,
    values: dict[str, dict[str, float]] | None = None,
    when: datetime | None = None,
) -> str:
    """The TOML fragment: ``values`` (default :func:`fragment_values`), and the whole fit
    as comments (the model forms have no config keys of their own)."""
    stamp = (when or datetime.now(UTC)).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"# rover-driver identify, {stamp}: {result.source}",
        "# use: rover-driver run --config base.toml --config THIS.toml",
    ]
    for channel, item in result.channels.items():
        lines.append(f"# {channel}: {describe(channel, item.model)}")
        held = ", ".join(f"{n} {s:.1%}" for n, s in item.held_out.items()) or "none"
        lines.append(f"#   fit {item.fit.share:.1%} of the range; held out: {held}")
    values = values if values is not None else fragment_values(result)
    notes = {
        "feedback_window_s": "the wheels' settling and ramp time (impersonation check)",
        "max_accel_mps2": f"{LIMIT_MARGIN:g} × the speed's measured accel limit",
        "max_decel_mps2": f"{LIMIT_MARGIN:g} × its measured decel limit",
        "max_yaw_accel_radps2": f"{LIMIT_MARGIN:g} × the turn rate's measured limit",
        "actuator_delay_s": "turn: dead time + the lag's delay (2ζ/ωn or τ)",
    }
    for section, keys in values.items():
        if not keys:
            continue
        lines += ["", f"[{section}]"]
        lines += [f"{key} = {value!r}  # {notes[key]}" for key, value in keys.items()]
    return "\n".join(lines) + "\n"


def identify_figure(data: Dataset, result: Identified) -> Any:
    """Measured against model, one row per channel, one column per part (fitted parts
    first); the held-out samples drawn darker. The caller saves and closes it."""
    matplotlib = need("matplotlib", "plot", "identify --plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    columns = max(len(parts) for parts in data.channels.values())
    fig, axes = plt.subplots(
        len(data.channels),
        columns,
        figsize=(3.6 * columns, 3.0 * len(data.channels)),
        squeeze=False,
        constrained_layout=True,
    )
    for row, channel in enumerate(data.channels):
        model = result.channels[channel].model
        unit = _UNITS[channel][0]
        parts = sorted(data.channels[channel], key=lambda p: not p.fit.any())
        for column in range(columns):
            ax = axes[row][column]
            if column >= len(parts):
                ax.axis("off")
                continue
            part = parts[column]
            rec = part.recording
            ax.step(rec.command_t, rec.command, "0.6", where="post", label="command")
            ax.plot(rec.sample_t, rec.response, "C0.", ms=1.5, label="measured")
            ax.plot(rec.sample_t, respond(rec, model), "C3-", lw=1.0, label="model")
            role = "fitted" if part.fit.all() else ("held out" if part.held_out.all() else "")
            ax.set(title=f"{channel}: {part.name} {role}".strip(), xlabel="t (s)")
            ax.set_xlim(rec.sample_t[0], rec.sample_t[-1])
            if column == 0:
                ax.set_ylabel(f"{channel} ({unit})")
                ax.legend(fontsize="small")
    return fig
