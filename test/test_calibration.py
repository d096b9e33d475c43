"""adhesion-calibrate (issue #30, item 1): J_m from torque changes inside slips, r from GNSS
over low-creep running, plausibility findings, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from adhesion_sensor.core import calibration as cal
from adhesion_sensor.core import plausibility as plaus
from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.tools.calibrate import Recording, calibrate, main
from adhesion_sim.commissioning import commissioning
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
    """theta from J_m theta'' = T_m - T_L (fine RK4 steps) with a torque step and T_L linear
    in time and in the motor speed (beta: a curve's slope): the fit returns J_m and the
    coupling beta WINDOW / J_m; a window without a torque change does not identify J_m."""
    j_m, beta, period, sub = 30.0, 40.0, 1e-3, 50

    def torque(t):
        return 6000.0 - 1000.0 * np.clip((t - 0.1) / period, 0.0, 1.0)

    def derivative(t, state):
        load = 5500.0 - 2000.0 * t + beta * (state[1] - 200.0)
        return np.array([state[1], (torque(t) - load) / j_m])

    state, h, samples = np.array([0.0, 200.0]), period / sub, []
    for k in range(201):
        samples.append(state[0])
        for m in range(sub):
            t = k * period + m * h
            k1 = derivative(t, state)
            k2 = derivative(t + h / 2, state + h / 2 * k1)
            k3 = derivative(t + h / 2, state + h / 2 * k2)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + derivative(t + h, state + h * k3))
    t = np.arange(201) * period
    j, _, coupling = cal.inertia_window(t, np.array(samples), torque(t))
    assert j == pytest.approx(j_m, rel=2e-3)
    assert coupling == pytest.approx(beta * 0.2 / j_m, rel=2e-2)
    assert np.isnan(cal.inertia_window(t, np.array(samples), np.full_like(t, 6000.0))[0])


def test_windows_combine_without_favouring_the_low_readings():
    """Windows whose fits err additively in 1/J_m (as eq. (3)'s fit is linear in it), at
    15 % of it: their combination lands on J_m within 1 % (four standard errors). A mean of
    J_m weighted by errors proportional to each reading favours the low ones (-6 % here)."""
    rng = np.random.default_rng(7)
    j_m, share, n = 40.0, 0.15, 4000
    inverse = (1.0 + share * rng.standard_normal(n)) / j_m
    readings, errors = 1.0 / inverse, share / j_m / inverse ** 2
    estimate = cal.combine(readings, errors, n * cal.WINDOW)
    assert estimate.value == pytest.approx(j_m, rel=0.01)
    assert estimate.ci95 == pytest.approx(1.96 * share * j_m / np.sqrt(n), rel=0.1)
    assert estimate.windows == n
    assert cal.combine([j_m] * 3, [0.0] * 3, 0.6).value == pytest.approx(j_m)


def test_only_a_step_excites_the_fit():
    """The torque's departure from a quadratic over the window: a 20 % step shows about 0.04
    of the range; a ramp (an eased torque, which only the torque noise would make
    'identify' J_m) and 3 % noise at 500 Hz stay below SHAPE."""
    rng = np.random.default_rng(3)
    t = np.arange(101) * 2e-3
    step = np.where(t > 0.1, 8000.0, 10000.0)
    ramp = 10000.0 - 30000.0 * t
    noisy = ramp * (1.0 + 0.03 * rng.standard_normal(len(t)))
    assert cal.excitation_shape(t, step, 10000.0) > 2 * cal.SHAPE
    assert cal.excitation_shape(t, ramp, 10000.0) < 1e-9
    assert cal.excitation_shape(t, noisy, 10000.0) < cal.SHAPE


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
    """Torque notches on dry rail, a fine encoder, no noise: the load follows the torque
    within a few ms (the angle answers the train's reflected mass), and the fit says so: every
    notch's coupling is beyond COUPLING, so calibrate uses none of them."""
    points = [[0, 3000], [1, 3000], [1.01, 5000], [1.5, 5000], [1.51, 3500], [2.0, 3500],
              [2.01, 6000], [2.5, 6000], [2.51, 4000], [3.0, 4000]]
    data = scenario(n_axles=1, coast=3.0, duration=3.0, rail={"initial": "dry"},
                    torque={"type": "piecewise_linear", "points": points},
                    sensors={"encoder_counts": 65536, "torque_noise_relative": 0.0, "seed": 1})
    path = tmp_path / "notches"
    write_scenario_bag(parse_scenario(data, "test"), path, truth=False)
    rec = Recording(path, "/joint_states", "/gnss/fix", [])
    half = round(0.5 * cal.WINDOW / 1e-3)
    centres = cal.inertia_centres(rec.t, rec.torque[:, 0])
    couplings = [cal.inertia_window(rec.t[k - half:k + half + 1], rec.theta_raw[k - half:k + half
                                    + 1, 0], rec.torque[k - half:k + half + 1, 0])[2]
                 for k in centres]
    assert len(centres) >= 4 and all(abs(c) > cal.COUPLING for c in couplings), couplings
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
        return {f.code for f in plaus.plausibility("a", t, theta_in, torque_in, rate, unwrap,
                                                  *physics)}

    assert codes(theta) == set()
    wrapped = (theta + np.pi) % (2 * np.pi) - np.pi
    assert codes(wrapped) == {"wrapped_angle"}
    assert codes(wrapped, unwrap=2 * np.pi) == set()
    assert codes(theta, rate=500.0) == {"sample_rate"}
    assert codes(-theta) == {"sign_reversed"}
    assert codes(theta, -torque) == {"sign_reversed"}
    assert codes(-theta, -torque) == set()          # both reversed: consistent
    assert plaus.encoder_finding("a", 2 * np.pi / 4096) == []
    assert plaus.encoder_finding("a", 2 * np.pi / 512) == []
    assert [f.code for f in plaus.encoder_finding("a", 360 / 4096)] == ["encoder_counts"]
    assert [f.code for f in plaus.encoder_finding("a", 2 * np.pi / 256)] == ["coarse_encoder"]


def test_calibrate_without_gnss_keeps_the_radius(bag, tmp_path):
    result = calibrate([bag], {**DATASHEET}, gnss_topic="/none")
    for axle in result["axles"].values():
        assert axle["motor_inertia"]["calibrated"]
        assert not axle["wheel_radius"]["calibrated"]
        assert "no GNSS topic /none" in axle["wheel_radius"]["reason"]


def node_diagnostics(bag, inertia, lane_on: bool, radius: float = 0.6):
    """The commissioning bag through the node's paths (the compiled lane, or the message path
    alone) with J_m = ``inertia`` and r = ``radius``, its GNSS fixes as the node takes them;
    the input status and the axle statuses of a report every second of stamps."""
    from adhesion_sensor.core.diagnostics import HealthReporter
    from adhesion_sensor.core.pipeline import AdhesionPipeline
    from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, POSITION_TOPIC, decode_joint_state
    from adhesion_sensor.io.bagio.reading import _raw_messages
    from adhesion_sensor.io.message_lane import MessageLane
    pipeline = AdhesionPipeline(settings_from({**DATASHEET, "motor_inertia": inertia,
                                               "wheel_radius": radius}), watch_parameters=True)
    lane = MessageLane(pipeline)
    reporter = HealthReporter(pipeline, "/obs", 0.0)
    statuses, lane_taken, next_report = [], 0, 1.0
    for topic, _, raw, decode in _raw_messages(bag, [JOINT_STATES_TOPIC, POSITION_TOPIC]):
        raw = bytes(raw)
        if topic == POSITION_TOPIC:          # as observer_node._on_fix
            fix = decode(raw)
            pipeline.gnss_fix(fix.header.stamp.sec + fix.header.stamp.nanosec * 1e-9,
                              fix.latitude, fix.longitude, fix.position_covariance[0])
            continue
        taken = lane.process(raw) if lane_on else None
        sample = decode_joint_state(raw)
        if taken is None:
            pipeline.process(sample.stamp, sample.name, sample.position, sample.effort)
            if lane_on:
                lane.learn(raw)
        else:
            lane_taken += 1
        if sample.stamp >= next_report:
            statuses = reporter.report(next_report)
            next_report += 1.0
    return statuses, lane_taken


@pytest.mark.parametrize("lane_on", [True, False])
def test_the_node_warns_when_the_data_contradict_its_inertia(bag, lane_on):
    """30 % off: each axle's status turns WARN naming the J_m the slips suggest (within 5 % of
    the plant's); right: no such warning. Through the lane as through the message path."""
    wrong, taken = node_diagnostics(bag, 25.0 * 1.3, lane_on)
    assert (taken > 10_000) == lane_on and len(wrong) == 3
    for status in wrong[1:]:
        assert status.level == 1 and "motor_inertia 32.5 kg m^2 contradicted" in status.message
        value = float(dict(status.values)["motor_inertia_from_data"].split()[0])
        assert abs(value / 25.0 - 1) < 0.05
    right, _ = node_diagnostics(bag, 25.0, lane_on)
    assert len(right) == 3
    for status in right[1:]:
        assert "contradicted" not in status.message
        assert dict(status.values)["motor_inertia_from_data"]


def test_the_node_warns_when_gnss_contradicts_its_wheel_radius(bag):
    """r 4 % off (a worn wheel's datasheet value): each axle turns WARN naming the r GNSS
    suggests over the coasting (within 0.5 %); right: no such warning, the fixes all matched."""
    wrong, _ = node_diagnostics(bag, 25.0, True, radius=0.6 * 0.96)
    fixes = dict(wrong[0].values)
    assert int(fixes["gnss_fixes_received"]) > 150 and fixes["gnss_fixes_unused"] == "0"
    for status in wrong[1:]:
        assert status.level == 1 and "wheel_radius 0.576 m contradicted" in status.message
        value = float(dict(status.values)["wheel_radius_from_gnss"].split()[0])
        assert abs(value / 0.6 - 1) < 0.005
    right, _ = node_diagnostics(bag, 25.0, True)
    for status in right[1:]:
        assert "contradicted" not in status.message, status.message
        assert dict(status.values)["wheel_radius_from_gnss"]


def test_the_parameter_watches_start_afresh_after_time_goes_back():
    """A time reset (a bag replayed again, a simulation restarted): the samples' stamps start
    over below the windows and fixes already used, and both watches keep working on the new
    ones instead of waiting for the old stamps to come round."""
    from adhesion_sensor.core.geodesy import to_geodetic
    from adhesion_sensor.core.parameter_watch import InertiaWatch, RadiusWatch
    inertia = InertiaWatch(1, 0.01, 25.0)
    radius = RadiusWatch(1, 0.6, 3.5, 3.5 / (22000 * 9.81 * 0.6))
    speed, omega = 40.0, 40.0 * 3.5 / 0.6
    for run in range(2):
        for k in range(1300):
            stamp = 1.0 + k / 100.0
            inertia.feed(stamp, np.array([omega * k / 100.0]), np.zeros(1), np.ones(1, bool))
            if k % 20 == 0:
                lat, lon = to_geodetic(speed * k / 100.0, 0.0, (48.0, 11.0))
                radius.fix(stamp, float(lat), float(lon), 4.0)
            if k % 100 == 99:
                radius.update(*inertia.update())
        assert radius.unused == 0 and radius.runs[0].distance > 400.0 * (run + 1)
        assert inertia.last_centre[0] == -np.inf      # no torque step since: none tried
        inertia.last_centre[0] = 13.5                  # as if a step had been fitted there
    estimate, wrong = radius.verdict(0)
    assert not wrong and abs(estimate.value / 0.6 - 1) < 0.005


def test_joints_not_in_the_recording_are_named_with_the_recordings_joints(bags):
    from adhesion_sensor.io.bagio import BagError
    with pytest.raises(BagError, match=r"rear_joint in none of them; the recording's joints: "
                                       r"axle_1_motor_joint"):
        Recording(bags / "case1_dry_to_wet", "/joint_states", "/gnss/fix",
                  ["axle_1_motor_joint", "rear_joint"])


@pytest.mark.parametrize("factor", [1.2, 0.8, 1.0])
def test_the_replay_reports_a_motor_inertia_the_data_contradict(bag, tmp_path, factor):
    """J_m 20 % off (either way) is a finding of the replay's report, by the node's rule and
    in the node's words; the right J_m is not."""
    from adhesion_sensor.tools.replay import run_replay
    params = tmp_path / "p.yaml"
    write_params(params, {**DATASHEET, "motor_inertia": 25.0 * factor, "wheel_radius": 0.6})
    report = run_replay(bag, params, tmp_path / "out", plot=False, background=False)
    found = [f for f in report["findings"] if f["code"] == "motor_inertia"]
    if factor == 1.0:
        assert not found
        return
    assert {f["joint"] for f in found} == {"axle_1_motor_joint", "axle_2_motor_joint"}
    for f in found:
        assert f"motor_inertia {25.0 * factor:g} kg m^2 contradicted" in f["message"]
        value = float(f["message"].split("suggest ")[1].split()[0])
        assert abs(value / 25.0 - 1) < 0.05, f["message"]


def test_the_replays_inertia_scan_starts_afresh_where_time_goes_back():
    """A recording looped twice (its stamps jump back to the start), in blocks: the second
    pass is scanned as the first (as many windows again, the same J_m), not left out."""
    from adhesion_sensor.core.parameter_watch import InertiaScan
    h, inertia = 5e-4, 40.0
    t = np.arange(0.0, 6.0, h)
    rng = np.random.default_rng(3)
    torque = (3000.0 + 500.0 * (np.floor(t / 0.5) % 2))[:, None] \
        + rng.normal(0.0, 5.0, (t.size, 1))
    theta = np.cumsum(np.cumsum(torque / inertia * h * h, axis=0), axis=0) + 40.0 * t[:, None]
    once, twice = InertiaScan(1, inertia, 0.0, 1e6), InertiaScan(1, inertia, 0.0, 1e6)
    for scan, passes in ((once, 1), (twice, 2)):
        stamps = np.tile(t, passes)
        angles, efforts = np.tile(theta, (passes, 1)), np.tile(torque, (passes, 1))
        for k in range(0, stamps.size, 1000):
            scan.feed(stamps[k:k + 1000], angles[k:k + 1000], efforts[k:k + 1000])
    assert len(once.windows[0]) >= 8
    assert len(twice.windows[0]) == 2 * len(once.windows[0])
    assert twice.verdict(0)[0].value == pytest.approx(once.verdict(0)[0].value, rel=1e-9)
