"""Peak flag logic on synthetic signals (``kernels.peak_axle``): start-up, sign symmetry, the
train-acceleration reference, evidence, dwell, stall, steady clear, torque blanking."""

from __future__ import annotations

import numpy as np

from adhesion_sensor.core.peak import PeakFlag, PeakFlagConfig

K = 0.625 / 2.6  # r / R_g [m/rad]
H = 1e-3         # [s]


def drive(flag, mu, mu_dot, accel_ms2, torque_rate=0.0, surge=0.0, torque=None, h=H):
    """Feed per-sample signals of one axle (mu, d(mu)/dt [1/s], wheel acceleration [m/s^2]),
    ``h`` [s] apart; returns the flag history."""
    column = [np.reshape(np.asarray(x, float), (-1, 1)) for x in (mu, mu_dot, accel_ms2)]
    torque = None if torque is None else np.reshape(np.asarray(torque, float), (-1, 1))
    return drive_axles(flag, *column, torque_rate, surge, torque, h)[:, 0]


def drive_axles(flag, mu, mu_dot, accel_ms2, torque_rate=0.0, surge=0.0, torque=None, h=H):
    """Feed per-sample signals of every axle (arrays of shape (samples, axles), or broadcast
    to it; torque default: 6500 N m in the direction of mu), ``h`` [s] apart; returns the
    flag history of the same shape."""
    n, axles = np.shape(mu_dot)
    mu = np.broadcast_to(mu, (n, axles))
    accel = np.broadcast_to(accel_ms2, (n, axles))
    torque = np.sign(mu) * 6500.0 if torque is None else np.broadcast_to(torque, (n, axles))
    return np.array([flag.update(mu[k], np.asarray(mu_dot[k]), accel[k] / K,
                                 np.full(axles, torque_rate), np.full(axles, surge), torque[k],
                                 np.full(axles, h), np.ones(axles, bool)) for k in range(n)])


def settled(config: PeakFlagConfig | None = None, mu: float = 0.11, accel: float = 0.25,
            axles: int = 1) -> PeakFlag:
    """A flag past its settle time, steady at (mu, train acceleration)."""
    config = config or PeakFlagConfig()
    flag = PeakFlag(config, axles, K)
    n = int(config.settle_time / H) + 200
    assert not drive(flag, mu, [0.0] * n, [accel] * n).any()
    return flag


def test_no_flag_while_settling_even_with_slip_evidence():
    flag = PeakFlag(PeakFlagConfig(settle_time=0.3), 1, K)
    assert not drive(flag, 0.11, [-0.2] * 290, [4.0] * 290).any()


def test_slip_onset_raises_after_dwell_and_not_before():
    flag = settled(PeakFlagConfig(dwell=0.01))
    hist = drive(flag, 0.11, [-0.05] * 30, [2.0] * 30)
    first = int(np.argmax(hist))
    assert hist.any() and 8 <= first <= 11, f"rose at sample {first}"


def test_at_a_low_rate_the_dwell_spans_three_samples():
    """At 100 Hz the 10 ms dwell is one sample, so one sample's noise would raise the flag:
    slip-onset evidence on one or two samples raises nothing, on three it raises
    (``kernels.flag.DWELL_SAMPLES``)."""
    for samples in (1, 2, 3):
        flag = settled()
        steady = 100 - samples
        hist = drive(flag, 0.11, [-0.05] * samples + [0.0] * steady,
                     [2.0] * samples + [0.25] * steady, h=0.01)
        assert hist.any() == (samples == 3), samples


def test_braking_slide_raises_like_a_traction_slip():
    """Sign symmetry: braking (mu < 0) with |mu| falling (d(mu)/dt > 0) while the wheel
    decelerates faster than the train is a slide."""
    flag = settled(mu=-0.12, accel=-1.2)
    hist = drive(flag, -0.12, [0.05] * 30, [-3.5] * 30)
    assert hist.any() and 8 <= int(np.argmax(hist)) <= 11
    # |mu| growing with the creep along a clear slope (0.3 / 2.3 s/m) is no slide
    flag = settled(mu=-0.12, accel=-1.2)
    assert not drive(flag, -0.12, [-0.3] * 300, [-3.5] * 300).any()


def test_steady_running_with_noise_never_raises():
    rng = np.random.default_rng(0)
    for rate_sigma, accel_sigma in ((0.002, 0.02), (0.02, 0.3)):
        flag = PeakFlag(PeakFlagConfig(), 1, K)
        n = 20_000
        # noise with a correlation time of about 20 ms, as the observer's outputs have
        kernel = np.exp(-np.arange(60) / 20.0)
        kernel /= np.sqrt(np.sum(kernel ** 2))
        rate = np.convolve(rng.normal(0, rate_sigma, n), kernel, "same")
        accel = 0.25 + np.convolve(rng.normal(0, accel_sigma, n), kernel, "same")
        assert not drive(flag, 0.11, rate, accel).any(), (rate_sigma, accel_sigma)


def test_switched_on_while_a_light_engine_accelerates_never_raises():
    """Issue #10 reproduction 1: the reference starts at the wheel's own acceleration, not 0."""
    flag = PeakFlag(PeakFlagConfig(), 1, K)
    n = 20_000
    accel = np.full(n, 1.0)
    accel[:150] = np.linspace(0.0, 1.0, 150)       # the estimate settling at start-up
    assert not drive(flag, 0.11, [0.0] * n, accel).any()


def test_a_notch_on_a_light_engine_moves_the_reference_with_the_adhesion():
    """The train's acceleration may rise by g d|mu| (W/M <= 1): a light engine's notch (mu
    0.05 -> 0.11 and +0.6 m/s^2) is followed, not taken for a slip."""
    flag = settled(mu=0.05, accel=0.3)
    mu = np.concatenate([np.linspace(0.05, 0.11, 50), np.full(2000, 0.11)])
    rate = np.concatenate([np.full(50, 1.2), np.zeros(2000)])
    accel = np.concatenate([np.linspace(0.3, 0.9, 50), np.full(2000, 0.9)])
    assert not drive(flag, mu, rate, accel).any()


def test_creep_growing_at_constant_adhesion_raises_after_the_stall_time():
    """A flat peak: the wheel accelerates away from the train while |mu| does not move; the
    reference cannot follow (|mu| gives it no budget) and the flag rises after stall_time."""
    flag = settled(PeakFlagConfig(stall_time=0.05))
    accel = np.concatenate([np.linspace(0.25, 1.5, 30), np.full(200, 1.5)])
    hist = drive(flag, 0.11, [0.0] * 230, accel)
    first = int(np.argmax(hist))
    assert hist.any() and 40 <= first <= 90, f"rose at sample {first}"


def test_a_flat_peak_after_a_climb_raises_soon_after_the_adhesion_stops_rising():
    """A ramp drives the creep up the curve (|mu| rising, not fast enough to read as a clearly
    positive slope), then |mu| stops at the peak while the creep keeps growing: only the recent
    growth counts, so the climb does not hide the stall (summed from its start the flag rose
    about a second later)."""
    flag = settled(PeakFlagConfig(stall_time=0.05))
    climb, top = 400, 400
    mu = np.concatenate([np.linspace(0.11, 0.11 + 0.06 * climb * H, climb),
                         np.full(top, 0.11 + 0.06 * climb * H)])
    rate = np.concatenate([np.full(climb, 0.06), np.zeros(top)])
    accel = np.concatenate([np.linspace(0.25, 1.25, 20), np.full(climb + top - 20, 1.25)])
    hist = drive(flag, mu, rate, accel)
    assert not hist[:climb].any(), "raised on the climb"
    first = int(np.argmax(hist))
    assert hist.any() and climb + 20 <= first <= climb + 150, f"rose at sample {first}"


def test_recovery_beyond_peak_holds_then_readhesion_clears():
    flag = settled()
    drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)
    assert flag.flag[0]
    # torque cut: the wheel decelerates while mu climbs back up the unstable side: still past
    hold = drive(flag, 0.11, [0.1] * 200, [-5.0] * 200)
    assert hold.all()
    # over the peak: mu falls with the creep speed -> positive slope -> clears after dwell
    clear = drive(flag, 0.11, [-0.3] * 30, [-5.0] * 30)
    assert not clear[-1] and clear[:5].all()


def test_a_deep_slide_that_looks_steady_holds_until_the_wheel_comes_back():
    """A wheel that ran metres per second away from the train and then slides steadily in the
    tail of the curve (|mu| small and steady, decelerating like a train) is still past the
    peak: neither steady running nor a blip of positive slope clears the flag until the creep
    has come back within EXCURSION_LIMIT."""
    flag = settled()
    assert drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)[-1]
    assert drive(flag, 0.05, [-0.1] * 500, [8.0] * 500).all()       # ~3.9 m/s away
    assert drive(flag, 0.02, [0.0] * 1000, [0.25] * 1000).all(), "cleared as steady"
    assert drive(flag, 0.02, [-0.3] * 30, [-2.0] * 30).all(), "cleared by a blip"
    # the wheel comes back (|mu| recovering over the peak as the creep falls), then
    # re-adheres: clears
    assert drive(flag, 0.05, [0.05] * 600, [-5.0] * 600).all()
    assert not drive(flag, 0.1, [-0.3] * 30, [-5.0] * 30)[-1]


def test_an_eased_torque_clears_once_the_axle_carries_a_fraction_of_it():
    """Torque cut to a fifth after a rise: the wheel slows to the train's (now smaller)
    acceleration, which the held reference (the train's acceleration under full torque) reads
    as a falling creep. The flag clears once the creep is back below its value at the rise,
    with |mu| below half of its value then and the wheel moving as a train can (not sooner);
    a wheel that still transmits most of it, a torque not eased, or a wheel decelerating
    harder than a train can (still coming back from beyond the peak) holds it. (Steady running
    would clear it too: pushed out to 1 s here.)"""
    def cut(mu, torque, accel=-0.2):
        flag = settled(PeakFlagConfig(steady_clear_time=1.0))
        drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)
        assert flag.flag[0]
        return drive(flag, mu, [0.0] * 400, [accel] * 400, torque=np.full(400, torque))

    eased = cut(0.02, 1300.0)
    assert not eased[-1] and eased[:200].all()
    assert cut(0.09, 1300.0).all()
    assert cut(0.02, 6500.0).all()
    assert cut(0.02, 1300.0, accel=-1.0).all()


def test_clearing_waits_while_torque_moves_fast():
    flag = settled(PeakFlagConfig(torque_rate_blanking=0.2))
    drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)
    blanked = drive(flag, 0.11, [-0.3] * 100, [-5.0] * 100, torque_rate=0.5)
    assert blanked.all(), "a fast torque transient must not clear the flag"
    assert not drive(flag, 0.11, [-0.3] * 30, [-5.0] * 30)[-1]


def test_a_torque_surge_blocks_slip_evidence():
    """After a torque step the estimate overshoots and returns while its acceleration is still
    high: no onset while the surge lasts."""
    flag = settled()
    assert not drive(flag, 0.11, [-0.05] * 100, [2.0] * 100, surge=0.5).any()
    assert drive(flag, 0.11, [-0.05] * 30, [2.0] * 30).any()


def test_a_surge_blanks_only_the_creep_growth_it_could_fake():
    """After a change of torque ramp the lagging T_L fakes about surge_accel_gain x surge of
    creep acceleration: growth within FAKE_MARGIN times that fake (plus the threshold) is no
    slip evidence, but a creep growing far faster is, or a light motor's gain on the surge's
    noise flicker blanks real slips (campaign run 2026/69: up to 110 ms)."""
    gain, surge = 20.0, 0.05     # a fake of 1 m/s^2, beyond the 0.3 m/s^2 threshold
    flag = PeakFlag(PeakFlagConfig(), 1, K, surge_accel_gain=gain)
    n = int(PeakFlagConfig().settle_time / H) + 200
    assert not drive(flag, 0.11, [0.0] * n, [0.25] * n).any()
    for growth in (1.2, 3.0):    # within the fake, then FAKE_MARGIN x it, plus the threshold
        assert not drive(flag, 0.11, [-0.05] * 100, [0.25 + growth] * 100, surge=surge).any()
    raised = drive(flag, 0.11, [-0.05] * 30, [0.25 + 6.0] * 30, surge=surge)
    assert raised[-1] and not raised[:5].any()


def test_steady_operating_point_clears():
    flag = settled(PeakFlagConfig(steady_clear_time=0.3))
    drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)
    hist = drive(flag, 0.11, [0.0] * 400, [0.25] * 400)
    assert hist[250] and not hist[-1]


def test_a_runaway_wheel_does_not_clear_as_steady():
    flag = settled()
    drive(flag, 0.11, [-0.1] * 50, [3.0] * 50)
    assert drive(flag, 0.06, [0.0] * 2000, [15.0] * 2000).all()


def test_another_axle_gaining_adhesion_moves_the_train_reference():
    """A train is driven by all its axles (eq. (6)): when axle 0's |mu| climbs 0.02 -> 0.3 (a
    slid axle gripping dry rail), the train, and so axle 1's wheel, accelerates by up to g x
    that climb (here over 0.3 s) although axle 1's own |mu| stays at 0.02. Axle 1 is no slip;
    alone, with only its own adhesion to explain it, the same wheel signal is one (a creep
    growing at constant |mu|)."""
    n_climb, n_hold = 300, 1000
    mu0 = np.concatenate([np.linspace(0.02, 0.3, n_climb), np.full(n_hold, 0.3)])
    rate0 = np.concatenate([np.full(n_climb, 0.28 / (n_climb * H)), np.zeros(n_hold)])
    accel = np.concatenate([np.linspace(0.1, 1.5, n_climb), np.full(n_hold, 1.5)])
    flag = settled(mu=0.02, accel=0.1, axles=2)
    hist = drive_axles(flag, np.stack([mu0, np.full(mu0.size, 0.02)], 1),
                       np.stack([rate0, np.zeros(mu0.size)], 1), np.stack([accel, accel], 1))
    assert not hist.any()
    alone = settled(mu=0.02, accel=0.1)
    assert drive(alone, 0.02, np.zeros(mu0.size), accel).any()


def test_a_slip_on_one_axle_raises_while_the_others_run_steady():
    """The other axles lend the reference nothing while their |mu| stays put: a stall on axle
    0 raises its flag as on a single axle; axle 1 stays down."""
    accel = np.concatenate([np.linspace(0.25, 1.5, 30), np.full(200, 1.5)])
    flag = settled(axles=2)
    hist = drive_axles(flag, 0.11, np.zeros((230, 2)),
                       np.stack([accel, np.full(230, 0.25)], 1))
    assert hist[:, 0].any() and 40 <= int(np.argmax(hist[:, 0])) <= 90
    assert not hist[:, 1].any()


def test_axles_are_independent():
    flag = settled(axles=2)
    for _ in range(50):
        flag.update(np.array([0.11, 0.11]), np.array([-0.1, 0.03]), np.array([3.0, 0.3]) / K,
                    np.zeros(2), np.zeros(2), np.full(2, 6500.0), np.full(2, H),
                    np.array([True, True]))
    assert list(flag.flag) == [True, False]
    flag.reset(np.array([True, False]))
    assert list(flag.flag) == [False, False]


def test_a_known_train_mass_bounds_the_acceleration_a_wheel_may_show():
    """Issue #30: a wheel running steadily at 1.0 m/s^2 with mu = 0.11 is plausible for a light
    engine ((mu + margin) g = 1.37 m/s^2) but not for a train of five times the axle load per
    driven axle ((mu / 5 + margin) g = 0.51 m/s^2): only the flag that knows the train's mass
    (``load_share`` W n / M = 0.2) raises."""
    n = 1000
    light = PeakFlag(PeakFlagConfig(), 1, K)
    heavy = PeakFlag(PeakFlagConfig(), 1, K, load_share=0.2)
    assert not drive(light, 0.11, [0.0] * n, [1.0] * n).any()
    assert drive(heavy, 0.11, [0.0] * n, [1.0] * n).any()
    # within what the heavy train can do, it stays down as well
    assert not drive(PeakFlag(PeakFlagConfig(), 1, K, load_share=0.2), 0.11, [0.0] * n,
                     [0.3] * n).any()


def test_train_mass_is_checked_against_the_axle_load():
    import pytest

    from adhesion_sensor.core.parameters import settings_from
    base = {"motor_inertia": 40.0, "gear_ratio": 2.6, "wheel_radius": 0.625,
            "axle_load": 25000.0}
    assert settings_from(base).estimator.load_share == 1.0
    heavy = settings_from({**base, "train_mass_per_axle": 100000.0})
    assert heavy.estimator.load_share == 0.25
    with pytest.raises(ValueError, match=r"below axle_load=25000\.0"):
        settings_from({**base, "train_mass_per_axle": 20000.0})
    with pytest.raises(ValueError, match="train_mass_per_axle"):
        settings_from({**base, "train_mass_per_axle": -1.0})


def test_steady_running_beyond_the_assumed_resistance_widens_the_bounds():
    """A light engine braking lightly at speed: |mu| 0.03, but drag and an up-gradient add
    0.033 g, so the train decelerates at 0.062 g, beyond (|mu| + train_accel_margin) g. Once
    quiet running has shown that, the bounds take it in, and after a false rise (a rail
    change under the wheel) steady running clears the flag; a flag that never saw the quiet
    running holds it (its bound says no train decelerates so fast)."""
    decel = -0.062 * 9.81

    def after_a_false_rise(quiet_seconds):
        flag = settled(mu=-0.03, accel=decel)
        n = int(quiet_seconds / H)
        if n:
            assert not drive(flag, -0.03, [0.0] * n, [decel] * n).any()
        assert drive(flag, -0.03, [0.1] * 30, [decel - 3.0] * 30)[-1]
        return drive(flag, -0.03, [0.0] * 1000, [decel] * 1000)

    assert not after_a_false_rise(1.0)[-1]
    assert after_a_false_rise(0.0).all()


def test_a_wheel_running_slowly_away_teaches_the_bounds_nothing():
    """Past a flat peak the creep can grow slowly enough to stay below the evidence thresholds
    (|mu| flat, the wheel's acceleration climbing at 1 m/s^3): that is not quiet running, and
    the bounds on the train's acceleration stay as they were."""
    from adhesion_sensor.core.kernels import BEYOND_HIGH
    flag = settled(mu=0.05, accel=0.3)
    ramp = 0.3 + np.arange(1500) * H * 1.0
    drive(flag, 0.05, [0.0] * 1500, ramp)
    assert flag.state[BEYOND_HIGH, 0] == 0.0


def test_a_wheel_slowing_as_the_torque_eases_does_not_drag_the_reference_down():
    """A torque eased over 0.3 s: |mu| falls from 0.04 to 0.03 while the wheel slows from the
    train's 0.3 m/s^2 to -0.3 m/s^2 (its creep falling back), then runs at the train's new
    0.3 - g 0.01 m/s^2 with |mu| still easing. By (6) the train's acceleration fell by g 0.01
    only; a reference that had followed the wheel down would read its return as a growing
    creep with |mu| falling, a slip onset."""
    flag = settled(mu=0.04, accel=0.3)
    ease = np.linspace(0.3, -0.3, 300)
    mu = np.linspace(0.04, 0.03, 300)
    assert not drive(flag, mu, [-1 / 30] * 300, ease).any()
    back = np.linspace(-0.3, 0.3 - 9.81 * 0.01, 100)
    assert not drive(flag, np.linspace(0.03, 0.028, 100), [-0.02] * 100, back).any()
    assert not drive(flag, 0.028, [-0.01] * 300, [0.3 - 9.81 * 0.012] * 300).any()
