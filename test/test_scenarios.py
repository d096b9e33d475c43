"""Scenario files: every shipped one loads; bad ones name the file, the field, what is allowed."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sim.scenario import ScenarioError, list_scenarios, load_scenario

SHIPPED = {"case1_dry_to_wet", "case2_torque_ramp", "ramp_past_peak", "wet_recovery",
           "noisy_sensors", "six_axles"}


def test_shipped_scenarios_present_and_valid():
    assert set(list_scenarios()) >= SHIPPED
    for name in list_scenarios():
        sc = load_scenario(name)
        assert sc.duration > 0 and sc.n_axles >= 1 and sc.description


def test_paper_cases_are_described_by_data():
    c1 = load_scenario("case1_dry_to_wet")
    assert c1.rail_initial == "dry" and c1.rail_changes[0].condition == "wet"
    assert c1.rail_changes[0].at_time == 2.5 and c1.torque[0](1.0) == 6500.0
    c2 = load_scenario("case2_torque_ramp")
    assert c2.torque[0](0.0) == 0.0 and c2.torque[0](1.5) == pytest.approx(3000.0)
    noisy = load_scenario("noisy_sensors")
    assert noisy.sensors.encoder_counts == 4096 and noisy.sensors.torque_noise_relative == 0.01
    six = load_scenario("six_axles")
    assert six.n_axles == 6 and six.joints[0] == "axle_1_motor_joint"


@pytest.mark.parametrize("text, field, allowed", [
    ("duration: -1", "duration", "must be >"),
    ("duration: 1\nadhesion_model: tanh", "adhesion_model",
     "allowed: exponential, polach, polach_steep, magic"),
    ("duration: 1\nrail: {initial: icy}", "rail.initial", "allowed for exponential: dry"),
    ("duration: 1\ntorque: {type: sine}", "torque.type", "allowed: constant, ramp"),
    ("duration: 1\ntorque: {type: ramp}", "torque.rate", "finite number"),
    ("duration: 1\nsensors: {encoder_counts: -5}", "sensors.encoder_counts", "integer >= 0"),
    ("duration: 1\nsensors: {noise: 1}", "sensors.noise", "allowed: encoder_counts"),
    ("duration: 1\nvehicle: {gear_ratio: 0}", "vehicle.gear_ratio", "> 0"),
    ("duration: 1\nvehicle: {wheel_diameter: 1}", "vehicle.wheel_diameter", "allowed: axle_load"),
    ("duration: 1\nrail: {changes: [{condition: wet}]}", "rail.changes[0]",
     "exactly one of at_time"),
    ("duration: 1\npublish_rate: 1000\nintegration_step: 0.01", "integration_step",
     "<= 0.001"),
    ("duration: 1\ntorque_per_axle: {axle_9: {type: constant, value: 1}}",
     "torque_per_axle.axle_9", "unknown joint"),
    ("duratio: 1", "duratio", "unknown field"),
    ("duration: 1\ntorque: {type: piecewise_linear, points: [[1, 0], [0, 5]]}",
     "torque.points", "increase strictly"),
])
def test_bad_scenario_names_file_field_and_allowed(tmp_path, text, field, allowed):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message
    assert f"field '{field}'" in message
    assert allowed in message


def test_unreadable_yaml_and_unknown_name(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("duration: [1, 2\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match=r"shipped: .*case1_dry_to_wet"):
        load_scenario("no_such_scenario")


def test_torque_profiles_evaluate_as_written(tmp_path):
    path = tmp_path / "profiles.yaml"
    path.write_text("duration: 1\nn_axles: 2\n"
                    "torque: {type: steps, initial: 100, steps: [[0.5, 200], [0.8, -50]]}\n"
                    "torque_per_axle:\n"
                    "  axle_2_motor_joint: {type: ramp, start: 10, rate: 100, t0: 0.2, max: 40}\n")
    sc = load_scenario(path)
    steps, ramp = sc.torque
    assert [steps(t) for t in (0.0, 0.49, 0.5, 0.79, 0.9)] == [100, 100, 200, 200, -50]
    assert [ramp(t) for t in (0.0, 0.2, 0.4, 1.0)] == pytest.approx([10, 10, 30, 40])
    assert np.all(np.isfinite([ramp(5.0), steps(5.0)]))


def test_make_bags_takes_a_scenario_file_and_replaces_only_bags(tmp_path, monkeypatch, capsys):
    """``adhesion-make-bags /abs/myloco.yaml --out DIR`` (and a relative path) writes DIR/myloco,
    the bag named after the file; a non-bag in the way is refused, never deleted."""
    from adhesion_sensor.io.bagio import bag_topics
    from adhesion_sim.make_bags import main
    scenario = tmp_path / "myloco.yaml"
    scenario.write_text("duration: 0.05\nn_axles: 1\npublish_rate: 500\n"
                        "torque: {type: constant, value: 3000}\n")
    out = tmp_path / "bags"
    assert main([str(scenario), "--out", str(out)]) == 0
    assert "/joint_states" in bag_topics(out / "myloco")
    monkeypatch.chdir(tmp_path)
    assert main(["myloco.yaml", "--out", "bags"]) == 0, "an existing bag is replaced"
    assert scenario.is_file() and not (out / "myloco.yaml").exists()
    (out / "keep").mkdir()
    (out / "keep" / "notes.txt").write_text("mine")
    (tmp_path / "keep.yaml").write_text(scenario.read_text())
    assert main(["keep.yaml", "--out", "bags"]) == 2
    assert "is not a bag" in capsys.readouterr().err
    assert (out / "keep" / "notes.txt").read_text() == "mine"
    assert main(["no_such_scenario", "--out", "bags"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
