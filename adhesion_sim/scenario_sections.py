"""A scenario file's sections (``scenario.parse_scenario``): their types (torque profiles,
rail changes, the sensor model) and parsers (axles, vehicle, torque, rail changes, sensors,
route, publishing start), each validated with a ``ScenarioError`` naming the file and the
field."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields

import numpy as np

from adhesion_sim.route import Route
from adhesion_sim.vehicle import Vehicle

TORQUE_TYPES = ("constant", "ramp", "steps", "piecewise_linear")


class ScenarioError(ValueError):
    """A scenario file that does not describe a valid scenario."""

    def __init__(self, source: str, field_name: str, message: str):
        super().__init__(f"{source}: field '{field_name}': {message}")
        self.source, self.field, self.detail = source, field_name, message


@dataclass(frozen=True)
class TorqueProfile:
    """Motor torque T_m(t) [N m] as a piecewise-linear function of scenario time [s]."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))


@dataclass(frozen=True)
class RailChange:
    """A rail condition change at a time [s] (under the leading affected axle) or position [m]."""

    condition: str
    at_time: float | None = None
    at_position: float | None = None
    axles: tuple[str, ...] | None = None


@dataclass(frozen=True)
class SensorModel:
    """Measurement model: encoder quantisation, torque noise, a transport delay."""

    encoder_counts: int = 0               # counts per motor revolution; 0 = ideal angle
    torque_noise_rms: float = 0.0         # [N m], white Gaussian
    torque_noise_relative: float = 0.0    # RMS as a fraction of |T_m|
    delay: float = 0.0                    # [s] measured values lag the plant by this much
    stamp_jitter: float = 0.0             # [s] RMS deviation of the sampling instants from
    #                                       the nominal grid (clipped to 0.4 of the period);
    #                                       the stamps carry the true instants
    seed: int = 0


def default_joint_names(n_axles: int) -> tuple[str, ...]:
    """REP-144 style joint names of the axles' motor shafts: axle_1_motor_joint, ..."""
    return tuple(f"axle_{i + 1}_motor_joint" for i in range(n_axles))


def publish_from(data: dict, duration: float, source: str, number) -> float:
    value = number("publish_from", data.get("publish_from", 0.0), 0.0)
    if value >= duration:
        raise ScenarioError(source, "publish_from", f"must be below duration {duration}, got "
                            f"{value}")
    return value


_ROUTE_FIELDS = ("points", "start", "heading", "start_distance", "altitude", "rate", "noise",
                 "seed")


def parse_route(raw, source: str, number) -> Route | None:
    """``route``: ``points`` [[lat, lon], ...] or ``start`` [lat, lon] plus ``heading`` [deg],
    and optionally start_distance [m], altitude [m], rate [Hz], noise [m], seed."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ScenarioError(source, "route", "must be a mapping with points, or start and "
                            "heading")
    unknown = sorted(set(raw) - set(_ROUTE_FIELDS))
    if unknown:
        raise ScenarioError(source, f"route.{unknown[0]}", f"unknown; allowed: "
                            f"{', '.join(_ROUTE_FIELDS)}")

    def point(key, value):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ScenarioError(source, key, f"must be [latitude, longitude] in degrees, got "
                                f"{value!r}")
        lat = number(f"{key}[0]", value[0], -90.0, high=90.0)
        lon = number(f"{key}[1]", value[1], -180.0, high=180.0)
        return lat, lon

    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(source, "route.seed", f"must be an integer >= 0, got {seed!r}")
    options = {
        "start_distance": number("route.start_distance", raw.get("start_distance", 0.0), 0.0),
        "altitude": number("route.altitude", raw.get("altitude", 0.0)),
        "rate": number("route.rate", raw.get("rate", 10.0), 0.0, low_open=True, high=1000.0),
        "noise": number("route.noise", raw.get("noise", 0.0), 0.0, high=100.0),
        "seed": seed}
    if ("points" in raw) == ("start" in raw):
        raise ScenarioError(source, "route", "give either points or start (with heading)")
    try:
        if "points" in raw:
            points = raw["points"]
            if not isinstance(points, list) or len(points) < 2:
                raise ScenarioError(source, "route.points", "must list at least two "
                                    "[latitude, longitude] points")
            return Route(tuple(point(f"route.points[{i}]", p) for i, p in enumerate(points)),
                         **options)
        if "heading" not in raw:
            raise ScenarioError(source, "route.heading", "required with start: degrees "
                                "clockwise from north")
        return Route.straight(point("route.start", raw["start"]),
                              number("route.heading", raw["heading"]), **options)
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(source, "route.points", str(exc)) from exc


def parse_axles(data: dict, source: str) -> tuple[str, ...]:
    if "axles" in data:
        axles = data["axles"]
        if not isinstance(axles, list) or not axles or not all(
                isinstance(a, str) and a for a in axles):
            raise ScenarioError(source, "axles", "must be a non-empty list of joint names")
        if len(set(axles)) != len(axles):
            raise ScenarioError(source, "axles", "joint names must be unique")
        return tuple(axles)
    n = data.get("n_axles", 1)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 16:
        raise ScenarioError(source, "n_axles", f"must be an integer 1..16, got {n!r}")
    return default_joint_names(n)


def _check_fields(raw, source: str, key: str, cls) -> None:
    """``raw`` must be a mapping whose keys are fields of the dataclass ``cls``."""
    if not isinstance(raw, dict):
        raise ScenarioError(source, key, f"must be a mapping of {key} parameters")
    allowed = [f.name for f in fields(cls)]
    for name in raw:
        if name not in allowed:
            raise ScenarioError(source, f"{key}.{name}", f"unknown; allowed: "
                                f"{', '.join(allowed)}")


def parse_vehicle(raw, source: str) -> Vehicle:
    _check_fields(raw, source, "vehicle", Vehicle)
    try:
        return Vehicle(**raw)
    except ValueError as exc:
        name = str(exc).split()[0]
        raise ScenarioError(source, name, str(exc)) from exc


def parse_torque(raw, key: str, source: str) -> TorqueProfile:
    if not isinstance(raw, dict) or raw.get("type") not in TORQUE_TYPES:
        got = raw.get("type") if isinstance(raw, dict) else raw
        raise ScenarioError(source, f"{key}.type", f"got {got!r}; allowed: "
                            f"{', '.join(TORQUE_TYPES)}")

    def num(name, default=None):
        value = raw.get(name, default)
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ScenarioError(source, f"{key}.{name}", f"must be a finite number, got "
                                f"{value!r}")
        return float(value)

    kind = raw["type"]
    if kind == "constant":
        value = num("value")
        return TorqueProfile((0.0, 1.0), (value, value))
    if kind == "ramp":
        start, rate, t0 = num("start", 0.0), num("rate"), num("t0", 0.0)
        limit = raw.get("max")
        t_end = t0 + 1e6
        end_value = start + rate * 1e6
        if limit is not None:
            limit = num("max")
            if rate == 0 or (limit - start) / rate <= 0:
                raise ScenarioError(source, f"{key}.max", "must be reached by the ramp")
            t_end, end_value = t0 + (limit - start) / rate, limit
        return TorqueProfile((t0, t_end), (start, end_value))
    points_key = "steps" if kind == "steps" else "points"
    points = raw.get(points_key)
    if not isinstance(points, list) or not points or not all(
            isinstance(p, (list, tuple)) and len(p) == 2 for p in points):
        raise ScenarioError(source, f"{key}.{points_key}", "must be a list of [time, value] pairs")
    try:
        times = [float(p[0]) for p in points]
        values = [float(p[1]) for p in points]
    except (TypeError, ValueError) as exc:
        raise ScenarioError(source, f"{key}.{points_key}", "times and values must be numbers"
                            ) from exc
    if not all(math.isfinite(x) for x in times + values):
        raise ScenarioError(source, f"{key}.{points_key}", "times and values must be finite")
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ScenarioError(source, f"{key}.{points_key}", "times must increase strictly")
    if kind == "piecewise_linear":
        return TorqueProfile(tuple(times), tuple(values))
    initial = num("initial", 0.0)
    step_t, step_v, level = [], [], initial
    for t, v in zip(times, values):
        step_t += [t - 1e-9, t]
        step_v += [level, v]
        level = v
    return TorqueProfile(tuple([min(times) - 1.0, *step_t]), tuple([initial, *step_v]))


def parse_change(i: int, raw, source: str, allowed: tuple[str, ...], joints) -> RailChange:
    key = f"rail.changes[{i}]"
    if not isinstance(raw, dict):
        raise ScenarioError(source, key, "must be a mapping with condition and at_time or "
                            "at_position")
    if raw.get("condition") not in allowed:
        raise ScenarioError(source, f"{key}.condition", f"got {raw.get('condition')!r}; "
                            f"allowed: {', '.join(allowed)}")
    has_time, has_pos = "at_time" in raw, "at_position" in raw
    if has_time == has_pos:
        raise ScenarioError(source, key, "give exactly one of at_time [s] or at_position [m]")
    when_key = "at_time" if has_time else "at_position"
    when = raw[when_key]
    if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when) \
            or when < 0:
        raise ScenarioError(source, f"{key}.{when_key}", f"must be a number >= 0, got {when!r}")
    axles = raw.get("axles")
    if axles is not None:
        if not isinstance(axles, list) or not axles or any(a not in joints for a in axles):
            raise ScenarioError(source, f"{key}.axles", f"must list joints among: "
                                f"{', '.join(joints)}")
        axles = tuple(axles)
    unknown = set(raw) - {"condition", "at_time", "at_position", "axles"}
    if unknown:
        raise ScenarioError(source, f"{key}.{sorted(unknown)[0]}", "unknown; allowed: "
                            "condition, at_time, at_position, axles")
    return RailChange(raw["condition"], float(when) if has_time else None,
                      None if has_time else float(when), axles)


def parse_sensors(raw, source: str, number) -> SensorModel:
    _check_fields(raw, source, "sensors", SensorModel)
    counts = raw.get("encoder_counts", 0)
    if isinstance(counts, bool) or not isinstance(counts, int) or counts < 0:
        raise ScenarioError(source, "sensors.encoder_counts",
                            f"must be an integer >= 0 (0 = ideal), got {counts!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(source, "sensors.seed", f"must be an integer >= 0, got {seed!r}")
    return SensorModel(
        encoder_counts=counts,
        torque_noise_rms=number("sensors.torque_noise_rms", raw.get("torque_noise_rms", 0.0),
                                0.0),
        torque_noise_relative=number("sensors.torque_noise_relative",
                                     raw.get("torque_noise_relative", 0.0), 0.0, high=1.0),
        delay=number("sensors.delay", raw.get("delay", 0.0), 0.0, high=1.0),
        stamp_jitter=number("sensors.stamp_jitter", raw.get("stamp_jitter", 0.0), 0.0,
                            high=0.1), seed=seed)
