"""adhesion-calibrate (issue #30, item 1): J_m from torque changes inside slips, r from GNSS
over low-creep running, plausibility findings, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from adhesion_sensor.core import calibration as cal
from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.tools.calibrate import Recording, calibrate, main
from adhesion_sensor.tools.calibration_bench import commissioning
from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.scenario import parse_scenario

VEHICLE = {"axle_load": 22000.0, "wheel_radius": 0.6, "gear_ratio": 3.5, "motor_inertia": 25.0}
DATASHEET = {"motor_inertia": 25.0 * 1.3, "wheel_radius": 0.6 * 0.96, "gear_ratio": 3.5,
             "axle_load": 22000.0}


def scenario(n_axles=2, coast=20.0, **changes) -> dict:
    data = {"name": "commissioning", "n_axles": n_axles, "publish_rate": 1000.0,
            **commissioning(VEHICLE, "polach", coast=coast, seed=4),
            "sensors": {"encoder_counts": 4096, "torque_noise_relative": 0.01, "seed": 4}}
    return {**data, **changes}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("calibration") / "commissioning"
    write_scenario_bag(parse_scenario(scenario(), "test"), path, truth=False)
    return path


def write_params(path, values) -> None:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))


def test_inertia_window_recovers_eq_3_in_closed_form():
    """theta from J_m theta'' = T_m - T_L with a torque step and a quadratic T_L: the fit
    returns J_m to 1e-6; a window without a torque change does not identify it."""
    t = np.arange(201) * 1e-3
    torque = np.where(t > 0.1, 5000.0, 6000.0)
    load = 5500.0 - 2000.0 * t + 3000.0 * t ** 2
    accel = (torque - load) / 30.0
    omega = 200.0 + np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]) * 1e-3)])
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * 1e-3)])
    j, _ = cal.inertia_window(t, theta, torque)
    assert j == pytest.approx(30.0, rel=1e-6)
    assert np.isnan(cal.inertia_window(t, theta, np.full_like(t, 6000.0))[0])


def test_calibrated_values_within_their_bars(bag, tmp_path):
    """From a datasheet 30 % off in J_m and 4 % in r, the commissioning run gives J_m within
    5 % and r within 0.5 % on both axles, each interval holding the plant's value; the params
    file keeps the rest and loads as per-joint values."""
    params = tmp_path / "datasheet.yaml"
    write_params(params, {**DATASHEET, "expected_rate": 1000.0})
    out = tmp_path / "calibrated.yaml"
    assert main([str(bag), "--params-file", str(params), "--out", str(out)]) == 0
    report = json.loads((tmp_path / "calibration.json").read_text())
    assert (tmp_path / "calibration.png").stat().st_size > 10_000
    assert report["findings"] == []
    for joint, axle in report["axles"].items():
        j, r = axle["motor_inertia"], axle["wheel_radius"]
        assert abs(j["value"] / VEHICLE["motor_inertia"] - 1) < 0.05, (joint, j)
        assert abs(j["value"] - VEHICLE["motor_inertia"]) <= j["ci95"], (joint, j)
        assert abs(r["value"] / VEHICLE["wheel_radius"] - 1) < 0.005, (joint, r)
        assert abs(r["value"] - VEHICLE["wheel_radius"]) <= r["ci95"], (joint, r)
    axle = settings_from(load_params_file(out)).estimator.axle
    assert len(axle.motor_inertia) == len(axle.wheel_radius) == 2
    assert axle.gear_ratio == 3.5 and axle.axle_load == 22000.0


def test_the_stable_branch_does_not_identify_inertia(tmp_path):
    """Torque notches on dry rail, a fine encoder, no noise: fitted over the same windows the
    notches read J_m 20-150 times too large (the load follows the torque within 1-3 ms, so
    the angle answers the train's reflected mass), which is why only windows inside slips
    count. The estimator's flag stays down, so calibrate uses none of them."""
    points = [[0, 3000], [1, 3000], [1.01, 5000], [1.5, 5000], [1.51, 3500], [2.0, 3500],
              [2.01, 6000], [2.5, 6000], [2.51, 4000], [3.0, 4000]]
    data = scenario(n_axles=1, coast=3.0, duration=3.0, rail={"initial": "dry"},
                    torque={"type": "piecewise_linear", "points": points},
                    sensors={"encoder_counts": 65536, "torque_noise_relative": 0.0, "seed": 1})
    path = tmp_path / "notches"
    write_scenario_bag(parse_scenario(data, "test"), path, truth=False)
    rec = Recording(path, "/joint_states", "/gnss/fix", [])
    half = round(0.5 * cal.WINDOW / 1e-3)
    fitted = [cal.inertia_window(rec.t[k - half:k + half + 1], rec.theta_raw[k - half:k + half + 1,
                                 0], rec.torque[k - half:k + half + 1, 0])[0]
              for k in cal.inertia_centres(rec.t, rec.torque[:, 0], np.ones(len(rec.t), bool))]
    fitted = np.array(fitted)[np.isfinite(fitted)]
    assert len(fitted) >= 2 and np.all(fitted > 20 * VEHICLE["motor_inertia"]), fitted
    result = calibrate([path], {**DATASHEET})
    assert not result["axles"]["axle_1_motor_joint"]["motor_inertia"]["calibrated"]


def test_nothing_to_calibrate_is_refused_with_the_reasons(tmp_path, capsys):
    """A run on dry rail without GNSS: no slip, no fixes; exit 2 naming both."""
    data = scenario(n_axles=1, coast=3.0, duration=4.0, rail={"initial": "dry"})
    del data["route"]
    path = tmp_path / "dry"
    write_scenario_bag(parse_scenario(data, "test"), path, truth=False)
    params = tmp_path / "p.yaml"
    write_params(params, DATASHEET)
    assert main([str(path), "--params-file", str(params), "--out", str(tmp_path / "o.yaml")]) == 2
    err = capsys.readouterr().err
    assert "nothing to calibrate from" in err and "no slip" in err and "no GNSS" in err
    assert not (tmp_path / "o.yaml").exists()


def test_plausibility_names_each_problem(bag):
    rec = Recording(bag, "/joint_states", "/gnss/fix", [])
    t, theta, torque = rec.t, rec.theta_raw[:, 0], rec.torque[:, 0]
    physics = (3.5 / (22000 * 9.81 * 0.6), 0.6 / 3.5, 9.81)

    def codes(theta_in, torque_in=torque, rate=1000.0, unwrap=0.0):
        return {f.code for f in cal.plausibility("a", t, theta_in, torque_in, rate, unwrap,
                                                  *physics)}

    assert codes(theta) == set()
    wrapped = (theta + np.pi) % (2 * np.pi) - np.pi
    assert codes(wrapped) == {"wrapped_angle"}
    assert codes(wrapped, unwrap=2 * np.pi) == set()
    assert codes(theta, rate=500.0) == {"sample_rate"}
    assert codes(-theta) == {"sign_reversed"}
    assert codes(theta, -torque) == {"sign_reversed"}
    assert codes(-theta, -torque) == set()          # both reversed: consistent
    assert cal.encoder_finding("a", 2 * np.pi / 4096) == []
    assert [f.code for f in cal.encoder_finding("a", 360 / 4096)] == ["encoder_counts"]


def test_calibrate_without_gnss_keeps_the_radius(bag, tmp_path):
    result = calibrate([bag], {**DATASHEET}, gnss_topic="/none")
    for axle in result["axles"].values():
        assert axle["motor_inertia"]["calibrated"]
        assert not axle["wheel_radius"]["calibrated"]
        assert "no GNSS topic /none" in axle["wheel_radius"]["reason"]


def node_diagnostics(bag, inertia, lane_on: bool):
    """The commissioning bag through the node's paths (the compiled lane, or the message path
    alone) with J_m = ``inertia``; the axle statuses of a report every second of stamps."""
    from adhesion_sensor.core.diagnostics import HealthReporter
    from adhesion_sensor.core.pipeline import AdhesionPipeline
    from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, decode_joint_state
    from adhesion_sensor.io.bagio.reading import _raw_messages
    from adhesion_sensor.io.message_lane import MessageLane
    pipeline = AdhesionPipeline(settings_from({**DATASHEET, "motor_inertia": inertia,
                                               "wheel_radius": 0.6}), watch_inertia=True)
    lane = MessageLane(pipeline)
    reporter = HealthReporter(pipeline, "/obs", 0.0)
    statuses, lane_taken, next_report = [], 0, 1.0
    for _, _, raw, _ in _raw_messages(bag, [JOINT_STATES_TOPIC]):   # as the node gets them
        raw = bytes(raw)
        taken = lane.process(raw) if lane_on else None
        sample = decode_joint_state(raw)
        if taken is None:
            pipeline.process(sample.stamp, sample.name, sample.position, sample.effort)
            if lane_on:
                lane.learn(raw)
        else:
            lane_taken += 1
        if sample.stamp >= next_report:
            statuses = reporter.report(next_report)[1:]
            next_report += 1.0
    return statuses, lane_taken


@pytest.mark.parametrize("lane_on", [True, False])
def test_the_node_warns_when_the_data_contradict_its_inertia(bag, lane_on):
    """30 % off: each axle's status turns WARN naming the J_m the slips suggest (within 5 % of
    the plant's); right: no such warning. Through the lane as through the message path."""
    wrong, taken = node_diagnostics(bag, 25.0 * 1.3, lane_on)
    assert (taken > 10_000) == lane_on and len(wrong) == 2
    for status in wrong:
        assert status.level == 1 and "motor_inertia 32.5 kg m^2 contradicted" in status.message
        value = float(dict(status.values)["motor_inertia_from_data"].split()[0])
        assert abs(value / 25.0 - 1) < 0.05
    right, _ = node_diagnostics(bag, 25.0, lane_on)
    assert len(right) == 2
    for status in right:
        assert "contradicted" not in status.message
        assert dict(status.values)["motor_inertia_from_data"]
