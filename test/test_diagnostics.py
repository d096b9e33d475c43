"""The observer's health policy without DDS (``diagnostics.HealthReporter``): levels,
messages and counts per period, the divergence hold."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.diagnostics import (
    DIVERGENCE_HOLD,
    ERROR,
    NOT_COMPARABLE,
    OK,
    SIMULATED,
    SYSTEM_CLOCK,
    WARN,
    HealthReporter,
)
from adhesion_sensor.core.parameters import SPECS, validate_value
from adhesion_sensor.core.pipeline import AdhesionPipeline

JOINTS = ["axle_1_motor_joint", "axle_2_motor_joint"]


def feed(pipeline, first, last, stuck_from=None, torque=2000.0):
    """Samples first..last-1 at 1 kHz: 40 rad/s, ``torque`` [N m]; axle 1's encoder sticks
    from ``stuck_from`` on (a fault the divergence watch resets)."""
    for k in range(first, last):
        angle = [40e-3 * k, 40e-3 * k + 0.5]
        if stuck_from is not None and k >= stuck_from:
            angle[0] = 40e-3 * stuck_from + 50.0
        pipeline.process(1.0 + 1e-3 * k, JOINTS, np.array(angle), np.full(2, torque))


def by_name(statuses):
    return {s.name.split(": ")[1]: s for s in statuses}


def test_levels_follow_the_input_and_the_estimate(settings):
    pipeline = AdhesionPipeline(settings)
    reporter = HealthReporter(pipeline, "adhesion_observer", since=0.0)
    first = by_name(reporter.report(1.0))
    assert first["input"].level == WARN and first["input"].message == "no joint_states"
    assert set(first) == {"input"}, "no axle before the first message"
    feed(pipeline, 0, 20)                        # converging
    period = by_name(reporter.report(2.0))
    assert period["input"].level == OK and dict(period["input"].values)["input_rate_hz"] == \
        "20.0"
    assert period[JOINTS[0]].level == WARN and period[JOINTS[0]].message == "converging"
    feed(pipeline, 20, 1000)
    period = by_name(reporter.report(3.0))
    assert [period[j].level for j in JOINTS] == [OK, OK]
    assert dict(period["input"].values)["messages_received"] == "1000"
    silent = by_name(reporter.report(4.0))       # nothing arrived in this period
    assert silent["input"].level == WARN
    assert [silent[j].message for j in JOINTS] == ["no samples", "no samples"]
    assert all(silent[j].level == ERROR for j in JOINTS)


def test_a_divergence_is_held_as_error(settings):
    pipeline = AdhesionPipeline(settings)
    reporter = HealthReporter(pipeline, "adhesion_observer", since=0.0)
    feed(pipeline, 0, 400)
    feed(pipeline, 400, 700, stuck_from=400)
    period = by_name(reporter.report(1.0))
    axle = period[JOINTS[0]]
    assert axle.level == ERROR and "diverged" in axle.message
    assert dict(axle.values)["last_reset_reason"] == "divergence"
    assert period[JOINTS[1]].level == OK
    t = 1.0
    while t < 1.0 + DIVERGENCE_HOLD - 1.0:       # healthy samples again, still held
        t += 1.0
        feed(pipeline, round(1000 * t), round(1000 * t) + 500)
        assert by_name(reporter.report(t))[JOINTS[0]].level == ERROR, t
    t += 1.5
    feed(pipeline, round(1000 * t), round(1000 * t) + 500)
    assert by_name(reporter.report(t))[JOINTS[0]].level == OK


def test_an_encoder_too_coarse_for_the_flag_warns(settings):
    """Fewer than 512 counts per turn (plausibility.MIN_ENCODER_COUNTS), learnt from the
    angle's steps: the axle's status turns WARN and says why; 1024 counts stay OK."""
    levels = {}
    for counts in (256, 1024):
        pipeline = AdhesionPipeline(settings)
        reporter = HealthReporter(pipeline, "adhesion_observer", since=0.0)
        q = 2 * np.pi / counts
        for k in range(1500):
            angle = np.floor((40e-3 * k + np.array([0.0, 0.5])) / q) * q
            pipeline.process(1.0 + 1e-3 * k, JOINTS, angle, np.full(2, 2000.0))
        axle = by_name(reporter.report(1.0))[JOINTS[0]]
        levels[counts] = axle.level
        if counts == 256:
            assert "encoder of 256 counts per turn" in axle.message, axle.message
    assert levels == {256: WARN, 1024: OK}


def test_latency_only_where_stamp_and_system_clock_agree(settings):
    """Ages on simulated time, or beyond LATENCY_WINDOW (scenario stamps on a wall-time node),
    give "n/a" and the reason; system-clock ages give figures."""
    reporter = HealthReporter(AdhesionPipeline(settings), "/loco1/adhesion_observer", 0.0)

    def latency():
        values = dict(by_name(reporter.report(1.0))["input"].values)
        return values["latency_basis"], values["latency_p99_ms"]

    reporter.add_ages([1e-4, 2e-4], simulated=True)
    assert latency() == (SIMULATED, "n/a")
    reporter.add_ages([1.7e9, 1.7e9 + 1e-3], simulated=False)
    assert latency() == (NOT_COMPARABLE, "n/a")
    reporter.add_ages([1e-4] * 99 + [2e-3], simulated=False)
    basis, p99 = latency()
    assert basis == SYSTEM_CLOCK and float(p99) == pytest.approx(0.11, abs=0.02)
    assert reporter.report(2.0)[0].name == "/loco1/adhesion_observer: input"


def test_every_parameter_default_lies_in_its_range():
    """Defaults are valid values, and the flag's times are bounded (no 5 s dwell)."""
    for spec in SPECS:
        if not spec.required:
            assert validate_value(spec.name, spec.default) == spec.default
        if spec.low is not None and not spec.required:   # rclpy declares it with this range
            assert spec.low <= spec.default <= spec.high, spec.name
    with pytest.raises(ValueError, match=r"peak\.dwell"):
        validate_value("peak.dwell", 5.0)
    with pytest.raises(ValueError, match=r"peak\.stall_time"):
        validate_value("peak.stall_time", 2.0)


def test_static_ranges_refuse_values_that_silence_the_sensor(settings, params_file):
    """max_abs_torque below the designed load torque, a gap threshold of a minute or of one
    sample period, a flag threshold ten times its default: refused, naming the parameter."""
    from adhesion_sensor.core.parameters import load_params_file, settings_from
    base = load_params_file(params_file)
    for change, name in (({"max_abs_torque": 1.0}, "max_abs_torque"),
                         ({"gap_threshold": 60.0}, "gap_threshold"),
                         ({"gap_threshold": 1e-3}, "gap_threshold"),
                         ({"peak.mu_rate_threshold": 0.05}, r"peak\.mu_rate_threshold")):
        with pytest.raises(ValueError, match=name):
            settings_from({**base, **change})
    assert settings_from({**base, "max_abs_torque": 1e5, "gap_threshold": 0.5})


def running(params_file, torque=2000.0, **extra):
    """A pipeline with the node's live watches after 2 s of samples at ``torque`` [N m], and
    its parameters."""
    from adhesion_sensor.core.parameters import load_params_file, settings_from
    values = {**load_params_file(params_file), "joints": JOINTS, **extra}
    pipeline = AdhesionPipeline(settings_from(values), watch_parameters=True)
    feed(pipeline, 0, 2000, torque=torque)
    return pipeline, values


def test_live_changes_that_would_stop_or_blunt_estimation_are_refused(params_file):
    from adhesion_sensor.core.parameters import settings_from
    pipeline, values = running(params_file, torque=30000.0)
    for change, text in (({"motor_inertia": 1e6}, "motor_inertia"),
                         ({"gear_ratio": values["gear_ratio"] / 3}, "gear_ratio"),
                         ({"max_abs_torque": 4e4}, "efforts of the last seconds"),
                         ({"expected_rate": 10.0}, "measured joint_states rate")):
        candidate = settings_from({**values, **change, "gap_threshold": 1.0})
        with pytest.raises(ValueError, match=text):
            pipeline.check(candidate)
    pipeline.reconfigure(settings_from({**values, "motor_inertia": values["motor_inertia"]
                                        * 1.2, "max_abs_torque": 5e4}))
    assert pipeline.settings.gate.max_abs_torque == 5e4


def test_no_estimates_is_an_error_naming_the_cause(params_file):
    """Messages still arrive but none is estimated (every effort beyond max_abs_torque): the
    input status is ERROR once that lasted longer than gap_threshold, naming the parameter;
    OK again once estimates come back."""
    pipeline, _ = running(params_file, max_abs_torque=4e4)
    reporter = HealthReporter(pipeline, "adhesion_observer", since=0.0)
    assert by_name(reporter.report(1.0))["input"].level == OK
    for k in range(2000, 2050):
        pipeline.process(1.0 + 1e-3 * k, JOINTS, np.array([40e-3 * k, 40e-3 * k + 0.5]),
                         np.full(2, 5e4))
    status = by_name(reporter.report(1.2))["input"]
    assert status.level == ERROR and "no estimates" in status.message
    assert "implausible_torque" in status.message and "max_abs_torque" in status.message
    feed(pipeline, 2050, 2100)
    assert by_name(reporter.report(2.2))["input"].level == OK


def test_a_rate_far_from_expected_rate_is_a_warning(params_file):
    pipeline, _ = running(params_file, expected_rate=200.0, gap_threshold=0.1)
    status = by_name(HealthReporter(pipeline, "n", since=0.0).report(1.0))["input"]
    assert status.level == WARN and "expected_rate" in status.message


def test_gains_that_break_the_papers_conditions_are_a_warning(params_file):
    pipeline, _ = running(params_file, **{"gains.k2": 1.0})
    status = by_name(HealthReporter(pipeline, "n", since=0.0).report(1.0))["input"]
    assert status.level == WARN and "gains" in status.message and "(27)" in status.message


def test_a_divergence_after_a_parameter_change_names_the_change(params_file):
    pipeline, _ = running(params_file)
    reporter = HealthReporter(pipeline, "n", since=0.0)
    reporter.report(1.0)
    reporter.last_change, reporter.last_change_at = "gains.k1 0.0 -> 0.5 (at 1.500 s)", 1.5
    feed(pipeline, 2000, 2300, stuck_from=2000)
    axle = by_name(reporter.report(2.5))[JOINTS[0]]
    assert axle.level == ERROR and "diverged" in axle.message
    assert "1.0 s after the parameter change gains.k1" in axle.message
