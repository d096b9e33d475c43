"""Fault injection through the real observer node over DDS: every bad input is rejected or
handled, counted and reported on /diagnostics, and the node keeps running (issue #6)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nodes_util import Probe, call, start_observer, stop, wait_for_text

from adhesion_sensor.core.input_gate import MESSAGE_REASONS

pytestmark = pytest.mark.ros

JOINTS = ["axle_1_motor_joint", "axle_2_motor_joint"]
T0 = 100.0


def angle(k, axle=0):
    return (40.0 + 2.0 * axle) * k * 1e-3


@pytest.fixture()
def observer(tmp_path, params_file, rclpy_context, request):
    extra = getattr(request, "param", [])
    proc, log = start_observer(tmp_path, params_file,
                               ["-p", f"joints:=[{', '.join(JOINTS)}]", *extra])
    wait_for_text(log, "observing", proc)
    probe = Probe(rclpy_context)
    probe.wait_matched()
    yield probe, proc, log
    probe.close()
    assert proc.poll() is None, f"observer died: {log.read_text()[-3000:]}"
    stop(proc)


def clean(probe, k0, k1, torque=2000.0):
    for k in range(k0, k1):
        probe.send(T0 + k * 1e-3, JOINTS, [angle(k, 0), angle(k, 1)], [torque, torque])


def test_nan_and_inf_skip_the_joint_and_keep_its_state(observer):
    probe, _, _ = observer
    clean(probe, 0, 500)
    probe.send(T0 + 0.5, JOINTS, [math.nan, angle(500, 1)], [2000.0, 2000.0])
    probe.send(T0 + 0.501, JOINTS, [angle(501, 0), angle(501, 1)], [math.inf, 2000.0])
    clean(probe, 502, 800)
    diag = probe.latest_diagnostics()
    _, _, values = diag["/adhesion_observer: axle_1_motor_joint"]
    assert values["rejected.non_finite"] == "2" and values["resets"] == "0"
    last = probe.estimates[-1]
    assert list(last.joint_names) == JOINTS and all(last.valid)
    assert last.load_torque[0] == pytest.approx(2000.0, abs=5.0)
    skipped = [m for m in probe.estimates if list(m.joint_names) == [JOINTS[1]]]
    assert len(skipped) == 2, "the other axle is still estimated on the bad samples"


def test_mismatched_arrays_rejected_and_counted(observer):
    probe, _, _ = observer
    clean(probe, 0, 100)
    probe.send(T0 + 0.1, JOINTS, [angle(100)], [2000.0, 2000.0])
    clean(probe, 101, 200)
    _, _, values = probe.latest_diagnostics()["/adhesion_observer: input"]
    assert values["rejected.mismatched_arrays"] == "1"
    assert len(probe.estimates) == 199


def test_unknown_and_missing_joints(observer):
    probe, _, _ = observer
    clean(probe, 0, 100)
    probe.send(T0 + 0.1, [JOINTS[0], "pantograph_joint"], [angle(100), 0.0], [2000.0, 0.0])
    clean(probe, 101, 200)
    diag = probe.latest_diagnostics()
    assert diag["/adhesion_observer: input"][2]["rejected.unknown_joint"] == "1"
    assert diag["/adhesion_observer: axle_2_motor_joint"][2]["rejected.missing_joint"] == "1"


def test_duplicate_and_out_of_order_stamps_dropped(observer):
    probe, _, _ = observer
    clean(probe, 0, 100)
    probe.send(T0 + 0.099, JOINTS, [angle(99), angle(99, 1)], [2000.0, 2000.0])
    probe.send(T0 + 0.0985, JOINTS, [angle(99), angle(99, 1)], [2000.0, 2000.0])
    clean(probe, 100, 200)
    values = probe.latest_diagnostics()["/adhesion_observer: input"][2]
    assert values["rejected.duplicate_stamp"] == "1" and values["rejected.out_of_order"] == "1"
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in probe.estimates]
    assert np.all(np.diff(stamps) > 0)


def test_time_going_backwards_resets_with_reason(observer):
    probe, _, _ = observer
    clean(probe, 0, 400)
    for k in range(0, 300):  # a bag loop: time starts again at T0
        probe.send(T0 - 10.0 + k * 1e-3, JOINTS, [angle(k), angle(k, 1)], [2000.0, 2000.0])
    diag = probe.latest_diagnostics()
    _, _, values = diag["/adhesion_observer: axle_1_motor_joint"]
    assert values["last_reset_reason"] == "time_reset" and values["resets"] == "1"
    assert diag["/adhesion_observer: input"][2]["rejected.time_reset"] == "1"
    assert probe.estimates[-1].valid[0], "re-converged after the reset"


def test_gap_reinitialises_and_reconverges(observer):
    probe, _, _ = observer
    clean(probe, 0, 300)
    clean(probe, 800, 1300)  # 0.5 s of silence
    values = probe.latest_diagnostics()["/adhesion_observer: axle_2_motor_joint"][2]
    assert values["last_reset_reason"] == "gap"
    assert values["last_reset_stamp"] == f"{T0 + 0.8:.6f}"
    first_after = next(m for m in probe.estimates
                       if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 >= T0 + 0.8)
    assert not any(first_after.valid), "not valid right after a re-initialisation"
    assert all(probe.estimates[-1].valid)


def test_implausible_torque_rejected(observer):
    probe, _, _ = observer
    clean(probe, 0, 100)
    probe.send(T0 + 0.1, JOINTS, [angle(100), angle(100, 1)], [5e7, 2000.0])
    clean(probe, 101, 200)
    values = probe.latest_diagnostics()["/adhesion_observer: axle_1_motor_joint"][2]
    assert values["rejected.implausible_torque"] == "1"


@pytest.mark.parametrize("observer", [["-p", f"unwrap_period:={2 * math.pi}"]],
                         indirect=True)
def test_wrapped_encoder_is_unwrapped(observer):
    probe, _, _ = observer
    for k in range(600):
        wrapped = [(angle(k, a) + math.pi) % (2 * math.pi) - math.pi for a in (0, 1)]
        probe.send(T0 + k * 1e-3, JOINTS, wrapped, [2000.0, 2000.0])
    probe.latest_diagnostics()
    last = probe.estimates[-1]
    assert last.motor_speed[0] == pytest.approx(40.0, abs=0.01)
    assert last.load_torque[0] == pytest.approx(2000.0, abs=5.0)


def test_encoder_fault_is_detected_as_divergence(observer):
    probe, _, _ = observer
    clean(probe, 0, 400)
    for k in range(400, 700):  # the axle-1 encoder sticks at a wrong value
        probe.send(T0 + k * 1e-3, JOINTS, [angle(400) + 50.0, angle(k, 1)], [2000.0, 2000.0])
    diag = probe.latest_diagnostics()
    level, message, values = diag["/adhesion_observer: axle_1_motor_joint"]
    assert values["last_reset_reason"] == "divergence"
    assert level == DiagnosticStatus.ERROR and "diverged" in message
    assert diag["/adhesion_observer: axle_2_motor_joint"][0] == DiagnosticStatus.OK
    invalid = [m for m in probe.estimates[400:] if not m.valid[0]]
    assert invalid, "valid must drop after a divergence"


def test_runtime_parameters_validated_and_applied_without_glitch(observer, rclpy_context):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    probe, _, log = observer

    def set_param(name, value):
        req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        return call(probe.node, probe.executor, SetParameters,
                    "/adhesion_observer/set_parameters", req, timeout=15.0)[0].results[0]

    ramp = [2000.0 + 5200.0 * k * 1e-3 for k in range(2000)]
    for k in range(1000):
        probe.send(T0 + k * 1e-3, JOINTS, [angle(k), angle(k, 1)], [ramp[k], ramp[k]])
    probe.spin(0.5)
    bad = set_param("peak.dwell", -1.0)
    assert not bad.successful and "peak.dwell" in bad.reason
    worse = set_param("gear_ratio", 0.0)
    assert not worse.successful and "gear_ratio" in worse.reason
    good = set_param("observer_bandwidth", 30.0)
    assert good.successful, good.reason
    for k in range(1000, 2000):
        probe.send(T0 + k * 1e-3, JOINTS, [angle(k), angle(k, 1)], [ramp[k], ramp[k]])
    probe.latest_diagnostics()
    load = np.array([m.load_torque[0] for m in probe.estimates[900:1100]])
    steps = np.abs(np.diff(load))
    assert steps.max() < 5 * 5.2 + 5.0, f"glitch of {steps.max():.1f} N m at the change"
    assert probe.estimates[-1].load_torque_dot[0] == pytest.approx(5200.0, rel=0.01)
    assert "parameters applied" in log.read_text()


message_strategy = st.tuples(
    st.floats(allow_nan=True, allow_infinity=True, width=64),            # stamp offset
    st.lists(st.sampled_from([*JOINTS, "other_joint", ""]), max_size=4),   # names
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),  # positions
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4))  # efforts


# 50-70 malformed messages, each after a good one: a list of 150+ drawn messages overran
# hypothesis's buffer, so it spent a minute on failed draws and ran one or two examples
@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(message_strategy, min_size=50, max_size=70))
def test_random_malformed_messages_are_all_accounted_for(tmp_path_factory, params_file,
                                                         rclpy_context, batch):
    tmp = tmp_path_factory.mktemp("prop")
    proc, log = start_observer(tmp, params_file, ["-p", f"joints:=[{', '.join(JOINTS)}]"])
    try:
        wait_for_text(log, "observing", proc)
        probe = Probe(rclpy_context)
        probe.wait_matched()
        for j, (offset, names, pos, eff) in enumerate(batch):
            k = 2 * j                                    # a good message, then the drawn one
            probe.send(T0 + k * 1e-3, JOINTS, [angle(k), angle(k, 1)], [2000.0, 2000.0])
            stamp = T0 + (k + 1) * 1e-3 + (max(-1e6, min(1e6, offset)) * 1e-3
                                            if math.isfinite(offset) else 0.0)
            probe.send(abs(stamp) if math.isfinite(stamp) else T0, names, pos, eff)
        diag = probe.latest_diagnostics()
        probe.close()
        assert proc.poll() is None, log.read_text()[-3000:]
    finally:
        stop(proc)
    values = diag["/adhesion_observer: input"][2]
    received = int(values["messages_received"])
    published = int(values["estimates_published"])
    rejected = sum(int(values.get(f"rejected.{r}", 0)) for r in MESSAGE_REASONS)
    assert received == 2 * len(batch) == probe.sent
    assert published == len(probe.estimates)
    assert published + rejected == received, values


def test_no_estimates_is_on_diagnostics_within_a_second_naming_the_cause(observer):
    """Messages keep coming but none can be estimated (only joints the node does not observe):
    an ERROR input status naming the parameter arrives within 1 s, not at the next period."""
    probe, _, _ = observer
    clean(probe, 0, 300)
    probe.latest_diagnostics()
    start = time.monotonic()
    seen = len(probe.diagnostics)
    k = 300
    error = None
    while error is None and time.monotonic() - start < 3.0:
        probe.send(T0 + k * 1e-3, ["pantograph_joint"], [0.0], [0.0])
        k += 1
        probe.spin(0.005)
        for array in probe.diagnostics[seen:]:
            level, message, _ = probe._as_dict(array)["/adhesion_observer: input"]
            if level == DiagnosticStatus.ERROR:
                error = (time.monotonic() - start, message)
        seen = len(probe.diagnostics)
    assert error is not None, "no ERROR on /diagnostics"
    assert error[0] < 1.0 and "no estimates" in error[1] and "joints" in error[1], error
