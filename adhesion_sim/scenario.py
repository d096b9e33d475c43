"""Declarative YAML scenarios: vehicle, axles, torque profiles, rail schedule, sensors.

A scenario file is plain data (see docs/simulator.md "Scenario format"); ``load_scenario``
validates it and raises ``ScenarioError`` naming the file, the field and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from adhesion_sim.adhesion_curves import MODELS, conditions
from adhesion_sim.route import Route
from adhesion_sim.scenario_sections import (
    RailChange,
    ScenarioError,
    SensorModel,
    TorqueProfile,
    parse_axles,
    parse_change,
    parse_route,
    parse_sensors,
    parse_torque,
    parse_vehicle,
    publish_from,
)
from adhesion_sim.vehicle import Vehicle

SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True)
class Scenario:
    """Everything needed to run one simulation."""

    name: str
    duration: float
    joints: tuple[str, ...]
    vehicle: Vehicle = field(default_factory=Vehicle)
    torque: tuple[TorqueProfile, ...] = ()
    adhesion_model: str = "exponential"
    rail_initial: str = "dry"
    blend_length: float = 0.5
    rail_changes: tuple[RailChange, ...] = ()
    sensors: SensorModel = field(default_factory=SensorModel)
    publish_rate: float = 1000.0
    integration_step: float = 50e-6
    initial_speed: float = 10.0
    gradient: float = 0.0                 # [-] rise over run of the track, > 0 uphill
    publish_from: float = 0.0             # [s] samples before this time are simulated only
    route: Route | None = None            # where the track lies: GNSS fixes (``route``)
    description: str = ""
    source: str = "<scenario>"

    @property
    def n_axles(self) -> int:
        return len(self.joints)


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario name (``case1_dry_to_wet``) or a path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if shipped.exists():
        return shipped
    raise ScenarioError(str(name_or_path), "(file)",
                        "no such file or shipped scenario; shipped: "
                        + ", ".join(list_scenarios()))


def load_scenario(name_or_path: str | Path, **overrides) -> Scenario:
    """Load and validate a scenario; ``overrides`` replace top-level fields (e.g. publish_rate)."""
    path = resolve_scenario_path(name_or_path)
    source = str(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise ScenarioError(source, "(file)", "file not found") from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(source, "(file)", f"not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ScenarioError(source, "(file)", "must be a mapping of scenario fields")
    data = {**data, **{k: v for k, v in overrides.items() if v is not None}}
    return parse_scenario(data, source, default_name=path.stem)


_TOP_FIELDS = {"name", "description", "duration", "axles", "n_axles", "vehicle", "torque",
               "torque_per_axle", "adhesion_model", "rail", "sensors", "publish_rate",
               "integration_step", "initial_speed", "gradient", "publish_from", "route"}


def parse_scenario(data: dict, source: str = "<scenario>", default_name: str = "scenario"
                   ) -> Scenario:
    """Validate a scenario given as a dict (the parsed YAML)."""
    unknown = sorted(set(data) - _TOP_FIELDS)
    if unknown:
        raise ScenarioError(source, unknown[0],
                            f"unknown field; allowed: {', '.join(sorted(_TOP_FIELDS))}")

    def number(key, value, low=None, low_open=False, high=None):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ScenarioError(source, key, f"must be a finite number, got {value!r}")
        if low is not None and (value <= low if low_open else value < low):
            raise ScenarioError(source, key, f"must be {'>' if low_open else '>='} {low}, "
                                f"got {value}")
        if high is not None and value > high:
            raise ScenarioError(source, key, f"must be <= {high}, got {value}")
        return float(value)

    if "duration" not in data:
        raise ScenarioError(source, "duration", "required: scenario length in seconds (> 0)")
    duration = number("duration", data["duration"], 0.0, low_open=True)
    joints = parse_axles(data, source)
    vehicle = parse_vehicle(data.get("vehicle", {}), source)
    if vehicle.load_transfer and len(vehicle.load_transfer) != len(joints):
        raise ScenarioError(source, "vehicle.load_transfer", f"{len(vehicle.load_transfer)} "
                            f"values for {len(joints)} axles (one per axle, axle 1 leading)")
    model = data.get("adhesion_model", "exponential")
    if model not in MODELS:
        raise ScenarioError(source, "adhesion_model", f"got {model!r}; allowed: "
                            f"{', '.join(MODELS)}")
    rail = data.get("rail", {})
    if not isinstance(rail, dict):
        raise ScenarioError(source, "rail", "must be a mapping with initial, blend_length, "
                            "changes")
    allowed_conditions = conditions(model)
    rail_initial = rail.get("initial", "dry")
    if rail_initial not in allowed_conditions:
        raise ScenarioError(source, "rail.initial", f"got {rail_initial!r}; allowed for "
                            f"{model}: {', '.join(allowed_conditions)}")
    blend = number("rail.blend_length", rail.get("blend_length", 0.5), 0.0, low_open=True)
    changes = tuple(parse_change(i, c, source, allowed_conditions, joints)
                    for i, c in enumerate(rail.get("changes", []) or []))
    default_profile = parse_torque(data.get("torque", {"type": "constant", "value": 0.0}),
                                    "torque", source)
    per_axle = data.get("torque_per_axle", {}) or {}
    if not isinstance(per_axle, dict):
        raise ScenarioError(source, "torque_per_axle", "must map joint names to profiles")
    for name in per_axle:
        if name not in joints:
            raise ScenarioError(source, f"torque_per_axle.{name}",
                                f"unknown joint; joints: {', '.join(joints)}")
    torque = tuple(parse_torque(per_axle[j], f"torque_per_axle.{j}", source)
                   if j in per_axle else default_profile for j in joints)
    sensors = parse_sensors(data.get("sensors", {}) or {}, source, number)
    rate = number("publish_rate", data.get("publish_rate", 1000.0), 1.0, high=100_000.0)
    step = number("integration_step", data.get("integration_step", 50e-6), 0.0,
                  low_open=True, high=1e-3)
    if step > 1.0 / rate + 1e-15:
        raise ScenarioError(source, "integration_step",
                            f"must not exceed the publish period 1/publish_rate = {1 / rate} s")
    return Scenario(
        name=str(data.get("name", default_name)), duration=duration, joints=joints,
        vehicle=vehicle, torque=torque, adhesion_model=model, rail_initial=rail_initial,
        blend_length=blend, rail_changes=changes, sensors=sensors, publish_rate=rate,
        integration_step=step,
        initial_speed=number("initial_speed", data.get("initial_speed", 10.0), 0.0),
        gradient=number("gradient", data.get("gradient", 0.0), -0.1, high=0.1),
        publish_from=publish_from(data, duration, source, number),
        route=parse_route(data.get("route"), source, number),
        description=str(data.get("description", "")), source=source)
