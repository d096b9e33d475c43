"""Peak flag logic on synthetic signals: dwell, evidence, steady clear, torque blanking."""

from __future__ import annotations

import numpy as np

from adhesion_sensor.peak import PeakFlag, PeakFlagConfig

K = 0.625 / 2.6  # r / R_g


def drive(flag, mu_dot, accel_ms2, torque_rate=0.0, dt=1e-3):
    """Feed constant signals for len(mu_dot) samples; returns the flag history."""
    out = []
    for md, a in zip(mu_dot, accel_ms2):
        out.append(flag.update(np.array([md]), np.array([a / K]), np.array([torque_rate]),
                               np.array([dt]), np.array([True]))[0])
    return np.array(out)


def test_slip_onset_raises_after_dwell_and_not_before():
    flag = PeakFlag(PeakFlagConfig(dwell=0.01), 1, K)
    hist = drive(flag, [-0.05] * 30, [2.0] * 30)
    first = int(np.argmax(hist))
    assert hist.any() and 8 <= first <= 11, f"rose at sample {first}"


def test_steady_running_never_raises():
    rng = np.random.default_rng(0)
    flag = PeakFlag(PeakFlagConfig(), 1, K)
    hist = drive(flag, rng.normal(0.0, 0.002, 5000), rng.normal(0.0, 0.02, 5000))
    assert not hist.any()


def test_rising_adhesion_with_rising_creep_never_raises():
    flag = PeakFlag(PeakFlagConfig(), 1, K)
    assert not drive(flag, [0.034] * 3000, [0.3] * 3000).any()


def test_recovery_beyond_peak_holds_then_readhesion_clears():
    flag = PeakFlag(PeakFlagConfig(), 1, K)
    drive(flag, [-0.1] * 50, [3.0] * 50)
    assert flag.flag[0]
    # torque cut: the wheel decelerates while mu climbs back up the unstable side: still past
    hold = drive(flag, [0.1] * 200, [-5.0] * 200)
    assert hold.all()
    # over the peak: mu falls with the creep speed -> positive slope -> clears after dwell
    clear = drive(flag, [-0.3] * 30, [-5.0] * 30)
    assert not clear[-1] and clear[:5].all()


def test_clearing_waits_while_torque_moves_fast():
    flag = PeakFlag(PeakFlagConfig(torque_rate_blanking=0.2), 1, K)
    drive(flag, [-0.1] * 50, [3.0] * 50)
    blanked = drive(flag, [-0.3] * 100, [-5.0] * 100, torque_rate=0.5)
    assert blanked.all(), "a fast torque transient must not clear the flag"
    assert not drive(flag, [-0.3] * 30, [-5.0] * 30, torque_rate=0.0)[-1]


def test_steady_operating_point_clears():
    flag = PeakFlag(PeakFlagConfig(steady_clear_time=0.3), 1, K)
    drive(flag, [-0.1] * 50, [3.0] * 50)
    hist = drive(flag, [0.0] * 400, [0.0] * 400)
    assert hist[250] and not hist[-1]


def test_axles_are_independent():
    flag = PeakFlag(PeakFlagConfig(), 2, K)
    for _ in range(50):
        flag.update(np.array([-0.1, 0.03]), np.array([3.0, 0.1]) / K, np.zeros(2),
                    np.full(2, 1e-3), np.array([True, True]))
    assert list(flag.flag) == [True, False]
    flag.reset(np.array([True, False]))
    assert list(flag.flag) == [False, False]
