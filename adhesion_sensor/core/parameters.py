"""The observer's parameters: one table for the node's declarations, the replay tool's ROS 2
parameter YAML files and the README (namespace ``adhesion_observer``)."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import yaml

from adhesion_sensor.core.checks import checked_number
from adhesion_sensor.core.estimator import ESTIMATORS, EstimatorConfig, estimator_name
from adhesion_sensor.core.gains import PER_AXLE, SmoGains
from adhesion_sensor.core.input_gate import GateConfig
from adhesion_sensor.core.paths import SOURCE_ROOT, share_candidates
from adhesion_sensor.core.peak import PeakFlagConfig

NODE_NAME = "adhesion_observer"


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default, unit/description and allowed range."""

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    required: bool = False


_FLAG_DOCS = {
    "mu_rate_threshold": "[1/s] |d(mu)/dt| counted as evidence for the peak flag",
    "creep_accel_threshold": "[m/s^2] |creep acceleration| counted as evidence",
    "dwell": "[s] evidence needed before the flag rises or clears",
    "steady_clear_time": "[s] steady operation that clears the flag",
    "reference_time_constant": "[s] lag of the train-acceleration reference (which rises only "
                               "as fast as the adhesion allows)",
    "stall_time": "[s] the creep growing while |mu| does not (a flat peak) raises the flag after "
                  "this long; the test weighs about the last this long of growth",
    "torque_rate_blanking": "[1/s] torque rate (mu units) above which clearing waits",
    "relative_threshold": "[-] evidence also needs |d(mu)/dt| above this share of its recent peak",
    "envelope_time_constant": "[s] decay time of that recent peak",
    "train_accel_margin": "[-] share of g beyond |mu| g that the train's acceleration may reach "
                          "(gradient, drag, other axles)",
    "direction_threshold": "[-] |mu| above which its sign sets traction/braking for the flag",
    "settle_time": "[s] after the estimate turns valid, the flag's reference and noise levels "
                   "settle before evidence counts",
    "noise_factor": "[-] evidence must exceed this many measured noise levels of d(mu)/dt and "
                    "creep acceleration (0: fixed thresholds only)",
}

#: [low, high] of each flag setting: within a factor of 3 of its default on times and
#: thresholds, so that no accepted change can hold the flag back by more than its detection
#: bar (campaign p95 ~0.1 s) or keep it from ever clearing.
_FLAG_RANGES = {
    "mu_rate_threshold": (0.0, 0.015), "creep_accel_threshold": (0.0, 0.9),
    "dwell": (0.0, 0.03), "steady_clear_time": (0.07, 0.6),
    "reference_time_constant": (0.017, 0.15), "torque_rate_blanking": (0.07, 0.6),
    "relative_threshold": (0.0, 0.5), "envelope_time_constant": (0.1, 0.9),
    "train_accel_margin": (0.0, 0.09), "direction_threshold": (0.007, 0.06),
    "settle_time": (0.1, 0.9), "noise_factor": (0.0, 6.0), "stall_time": (0.017, 0.15),
}
#: [rad/s] the slowest observer_bandwidth a user may set (0 asks for the designed one)
MIN_BANDWIDTH = 1.0
#: the shortest gap_threshold in nominal sample periods: a shorter one takes the jitter of
#: ordinary samples for gaps and re-initialises the axles on every few samples
GAP_PERIODS = 3.0


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("joints", [], "axle motor joints to observe (empty: those of the first message)"),
    ParamSpec("estimator", "smo", "; ".join(f"{e.name}: {e.summary}" for e in ESTIMATORS)),
    ParamSpec("motor_inertia", 0.0, "[kg m^2] J_m at the motor shaft (rotor + reflected "
              "wheelset); one value, or one per joint (joints order)", 1e-6, 1e6,
              required=True),
    ParamSpec("gear_ratio", 0.0, "[-] R_g, motor turns per wheel turn", 1e-3, 1e3,
              required=True),
    ParamSpec("wheel_radius", 0.0, "[m] r; one value, or one per joint (joints order)", 0.05,
              5.0, required=True),
    ParamSpec("axle_load", 0.0, "[kg] W, mass on the axle; one value, or one per joint "
              "(joints order)", 1.0, 1e6, required=True),
    ParamSpec("gravity", 9.81, "[m/s^2] g", 9.7, 9.9),
    ParamSpec("load_transfer", [], "[kg per kN] weight transfer: per joint (joints order, "
              "which must then be set), the load the axle gains per kN of the observed axles' "
              "total adhesion force, signed in the vehicle's frame (a leading axle that "
              "unloads in traction: negative); mu is then taken on each axle's dynamic load. "
              "Empty: none"),
    ParamSpec("train_mass_per_axle", 0.0, "[kg] the whole train's mass (locomotive and load) "
              "per driven axle, >= axle_load; bounds the train's acceleration for the peak "
              "flag. 0: unknown (a light engine, as fast as mu g)", 0.0, 1e8),
    ParamSpec("max_load_torque", 0.0, "[N m] |T_L| bound of conditions (27), (46); 0: mu = 0.6",
              0.0, 1e9),
    ParamSpec("max_load_torque_rate", 0.0, "[N m/s] |dT_L/dt| bound of condition (51); 0: "
              "d(mu)/dt = 5 /s", 0.0, 1e12),
    ParamSpec("observer_bandwidth", 0.0, "[rad/s] omega_o; 0: min(50, 0.2 / h); else at least "
              "1 rad/s (slower estimates would lag by seconds)", 0.0, 1e5),
    ParamSpec("expected_rate", 1000.0, "[Hz] nominal joint_states rate (sample period h of "
              "the gain design)", 1.0, 100_000.0),
    ParamSpec("gap_threshold", 0.1, "[s] silence of a joint that re-initialises it (at least "
              "3 sample periods of expected_rate); also how long the node goes without "
              "estimates before /diagnostics says so", 1e-4, 1.0),
    ParamSpec("time_reset_threshold", 0.5, "[s] backwards stamp jump that resets all axles",
              1e-4, 3600.0),
    ParamSpec("max_abs_torque", 1e6, "[N m] larger efforts are rejected as implausible (at "
              "least max_load_torque, and above the efforts of the last seconds)", 1.0,
              1e9),
    ParamSpec("unwrap_period", 0.0, "[rad] encoder wrap period to unwrap (2 pi for +-pi "
              "angles); 0: off", 0.0, 1e9),
    *(ParamSpec(f"gains.{f.name}", 0.0, f"override of the designed {f.name} (0: designed)",
                0.0, 1e15) for f in fields(SmoGains)),
    *(ParamSpec(f"peak.{f.name}", f.default, _FLAG_DOCS[f.name], *_FLAG_RANGES[f.name])
      for f in fields(PeakFlagConfig)),
    ParamSpec("lock_parameters", False, "(node, start-up only) true: every runtime parameter "
              "change is refused (the launch file's production profile)"),
)

SPEC_BY_NAME = {s.name: s for s in SPECS}


@dataclass(frozen=True)
class ObserverSettings:
    """Everything the pipeline needs, validated."""

    joints: list[str]
    estimator: EstimatorConfig
    gate: GateConfig
    expected_rate: float

    @property
    def nominal_period(self) -> float:
        return 1.0 / self.expected_rate


_GAIN_UNITS = {"k1": "rad/s", "k2": "rad/s^2", "kappa1": "rad/s", "kappa2": "rad/s^2",
               "kappa3": "N m/s", "delta1": "rad", "delta2": "rad/s", "delta3": "rad",
               "delta4": "rad/s", "delta5": "N m", "filter_bandwidth": "rad/s",
               "load_filter_bandwidth": "rad/s", "lag_compensation": "-"}

#: the parameter that sets each effective.* value (the name itself where not listed)
EFFECTIVE_SOURCE = {"sample_period": "expected_rate"}

EFFECTIVE_DOCS = {
    "observer_bandwidth": "[rad/s] omega_o in use (designed when observer_bandwidth is 0)",
    "sample_period": "[s] h of the gain design (1 / expected_rate)",
    "max_load_torque": "[N m] |T_L| bound in use",
    "max_load_torque_rate": "[N m/s] |dT_L/dt| bound in use",
    **{f"gains.{f.name}": f"[{_GAIN_UNITS[f.name]}] {f.name} in use (designed or overridden)"
       for f in fields(SmoGains)},
}


def effective_values(settings: ObserverSettings) -> dict[str, float | list[float]]:
    """The values in use, keyed as ``EFFECTIVE_DOCS``: what the node publishes as its
    read-only ``effective.*`` parameters. A value derived from per-joint parameters is a list,
    one per joint."""
    config = settings.estimator
    gains = config.gains(settings.nominal_period)
    values = {"observer_bandwidth": gains.filter_bandwidth,
              "sample_period": settings.nominal_period,
              "max_load_torque": config.max_load_torque,
              "max_load_torque_rate": config.max_load_torque_rate,
              **{f"gains.{f.name}": getattr(gains, f.name) for f in fields(SmoGains)}}
    return {k: [float(x) for x in v] if np.ndim(v) else float(v) for k, v in values.items()}


def unknown_parameter(name: str) -> str:
    """The error for a parameter name the observer does not have, with the closest names."""
    close = difflib.get_close_matches(name, SPEC_BY_NAME, n=3, cutoff=0.6)
    return (f"unknown parameter {name!r}"
            + (f": did you mean {' or '.join(repr(c) for c in close)}?" if close else
               " (the observer's parameters: adhesion_observer --help)"))


def validate_value(name: str, value: object) -> object:
    """The value, type-checked and range-checked; ValueError says why not."""
    spec = SPEC_BY_NAME.get(name)
    if spec is None:
        raise ValueError(unknown_parameter(name))
    if name == "joints":
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v
                                                           for v in value):
            raise ValueError("joints must be a list of non-empty joint names")
        if len(set(value)) != len(value):
            raise ValueError("joints must not repeat a name")
        return list(value)
    if name == "estimator":
        return estimator_name(value)
    if name == "load_transfer":
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"load_transfer must be a list of numbers [kg per kN], one per "
                             f"joint, got {value!r}")
        return [checked_number("load_transfer value", v) for v in value]
    if name == "lock_parameters":
        if not isinstance(value, bool):
            raise ValueError(f"lock_parameters must be true or false, got {value!r}")
        return value
    if name in PER_AXLE and isinstance(value, (list, tuple)):
        if not value:
            raise ValueError(f"{name} must be a number or one number per joint, got []")
        return [validate_value(name, v) for v in value]
    value = checked_number(name, value)
    zero_means_default = spec.default == 0.0 and not spec.required
    if not (zero_means_default and value == 0.0):
        if spec.low is not None and value < spec.low:
            raise ValueError(f"{name}={value} is below its range [{spec.low}, {spec.high}]"
                             + (": required, set it" if spec.required and value == 0 else ""))
        if spec.high is not None and value > spec.high:
            raise ValueError(f"{name}={value} is above its range [{spec.low}, {spec.high}]")
    return value


def settings_from(values: dict) -> ObserverSettings:
    """Validated settings from a flat mapping; missing names take their defaults."""
    merged = {s.name: s.default for s in SPECS}
    for name, value in values.items():
        merged[name] = validate_value(name, value)
    merged.pop("lock_parameters")       # the node's alone: nothing to estimate with
    for spec in SPECS:
        if spec.required and not merged[spec.name]:
            raise ValueError(f"parameter {spec.name} is required: {spec.description}")
    for name in ("load_transfer", *PER_AXLE):
        values = merged[name]
        if isinstance(values, list) and values and len(values) != len(merged["joints"]):
            raise ValueError(f"{name} has {len(values)} values for "
                             f"{len(merged['joints'])} joints: one per joint, in joints order"
                             + ("" if merged["joints"] else ", so set joints too"))
    estimator_values = {k: v for k, v in merged.items()
                        if k in ("motor_inertia", "gear_ratio", "wheel_radius", "axle_load",
                                 "gravity", "load_transfer", "train_mass_per_axle",
                                 "max_load_torque", "max_load_torque_rate",
                                 "observer_bandwidth", "estimator")
                        or k.startswith(("gains.", "peak."))}
    if 0.0 < merged["observer_bandwidth"] < MIN_BANDWIDTH:
        raise ValueError(f"observer_bandwidth={merged['observer_bandwidth']} rad/s is below "
                         f"{MIN_BANDWIDTH:g} rad/s (0: designed): the estimates would lag by "
                         f"{1.0 / merged['observer_bandwidth']:.3g} s")
    period = 1.0 / merged["expected_rate"]
    if merged["gap_threshold"] < GAP_PERIODS * period:
        raise ValueError(f"gap_threshold={merged['gap_threshold']} s is shorter than "
                         f"{GAP_PERIODS:g} sample periods at expected_rate="
                         f"{merged['expected_rate']} Hz ({GAP_PERIODS * period:g} s): ordinary "
                         "samples would count as gaps and re-initialise the axles; raise "
                         "gap_threshold (at most 1 s)")
    gate = GateConfig(gap_threshold=merged["gap_threshold"],
                      time_reset_threshold=merged["time_reset_threshold"],
                      max_abs_torque=merged["max_abs_torque"],
                      unwrap_period=merged["unwrap_period"])
    estimator = EstimatorConfig.from_parameters(estimator_values)
    design_torque = float(np.max(estimator.max_load_torque))
    if merged["max_abs_torque"] < design_torque:
        raise ValueError(f"max_abs_torque={merged['max_abs_torque']} N m is below the load "
                         f"torque the observer is designed for ({design_torque:.6g} N m, "
                         "max_load_torque): the efforts of a pull near the adhesion limit "
                         "would be rejected as implausible and estimation would stop")
    return ObserverSettings(list(merged["joints"]), estimator, gate, merged["expected_rate"])


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested YAML mappings to dotted parameter names."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def load_params_file(path: str | Path) -> dict:
    """The ``adhesion_observer`` (or ``/**``) ros__parameters of a ROS 2 parameter YAML file, flat;
    ValueError naming the file when it has none."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read parameter file: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a ROS 2 parameter file (expected a mapping)")
    for key in (NODE_NAME, f"/{NODE_NAME}", "/**"):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            params = flatten(section["ros__parameters"])
            params.pop("use_sim_time", None)
            return params
    raise ValueError(f"{path}: no '{NODE_NAME}: ros__parameters:' section")


def config_path(name: str) -> Path:
    """A file of this package's config/ folder: installed share (venv or ROS prefix) or the
    source tree."""
    for candidate in share_candidates("adhesion_sensor", "config", name):
        if candidate.exists():
            return candidate
    return SOURCE_ROOT / "config" / name
