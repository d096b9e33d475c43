"""The peak-adhesion flag's per-sample decision (``PeakFlag``; docs/flag.md) and its tuning
constants."""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import (
    ACCEL_LAG,
    ACCEL_NOISE,
    ACCEL_SLOW,
    BEYOND_HIGH,
    BEYOND_LOW,
    BUDGET,
    C_ACCEL,
    C_BLANKING,
    C_DIRECTION,
    C_DWELL,
    C_ENVELOPE_TC,
    C_GRAVITY,
    C_LOAD_SHARE,
    C_MARGIN,
    C_MU_RATE,
    C_NOISE_FACTOR,
    C_REFERENCE_TC,
    C_RELATIVE,
    C_SETTLE,
    C_SPEED_PER_MOTOR_SPEED,
    C_STALL_TIME,
    C_STEADY_CLEAR,
    C_SURGE_ACCEL,
    CLEAR_FALL,
    CLEAR_RISE,
    CLEAR_T,
    DIRECTION,
    ENV_DOWN,
    ENV_UP,
    EXCURSION,
    F_AGE,
    F_STARTED,
    FALL_BEYOND,
    FALL_BUDGET,
    FALL_ENV,
    FLAG,
    MU_AT_RISE,
    MU_ENV,
    QUIET_ACCEL,
    QUIET_T,
    RAISE_T,
    RATE_NOISE,
    RATE_SLOW,
    REFERENCE,
    STALL_DMU,
    STALL_DV,
    STALL_T,
    STEADY_T,
    TORQUE_AT_RISE,
)

#: [s] high-pass time constant of the noise estimates, and the longest averaging time.
NOISE_HIGHPASS = 0.1
NOISE_AVERAGING = 2.0
#: [s] decay of the recent largest fall of the creep acceleration: a rise smaller than that
#: fall is the estimate ringing back after a torque step (e.g. a brake released), not a slip.
REBOUND_TIME = 0.06
#: [s/m] slope d|mu|/d|v_s| below which a growing creep counts as stalled (the metrics'
#: "clearly stable" slope).
STALL_SLOPE = 0.05
#: [-] memory of the stall test in units of ``stall_time``: growth older than about this
#: many stall times no longer counts.
STALL_MEMORY = 1.0
#: [m/s] growth of |v_s| since the flag rose beyond which nothing clears it (neither steady
#: running nor a positive slope): a wheel sliding deep in the tail of the curve (|mu| tiny
#: and steady, decelerating steadily) looks steady, and |mu| noise there looks like a positive
#: slope, but it has run metres per second away from the train and not come back.
EXCURSION_LIMIT = 2.0
#: [-] share of the motor torque and of |mu| at the flag's rise (along the adhesion) below
#: which an eased torque counts as a positive slope (``peak_axle``: with the creep back and
#: the wheel moving as a train can).
EASED_SHARE = 0.5
#: [-] share of the motor torque at the flag's rise (along the adhesion) below which a wheel
#: whose creep falls and is back below its value then has re-adhered (issue #31): evidence
#: that also counts while the torque still moves.
READHESION_SHARE = 0.9
#: [-] fewest samples of evidence that raise or clear the flag (with stamp jitter up to half a
#: period), whatever ``dwell`` [s] says: at 100 Hz a dwell of 10 ms is one sample.
DWELL_SAMPLES = 3
#: [s] memory of the recent |mu| peak behind the bounds on the train's acceleration and of
#: the budget by which the reference may rise.
MU_ENVELOPE_DECAY = 0.5
#: [m/s^3] change of the train's acceleration not caused by the axles' adhesion (drag,
#: gradient changes) that the reference may follow.
TRAIN_JERK_DRIFT = 0.05
#: [s] quiet running (flag down, |mu|, the creep and the wheel's acceleration steady) after
#: which the bounds on the train's acceleration take in what the wheel shows
#: (``widen_bounds``: gradient and running resistance beyond ``train_accel_margin``).
QUIET_TIME = 0.5
#: [-] growth beyond this many times the fake a torque surge is modelled to cause still counts
#: as slip evidence (``surge_accel_gain`` is the SMO's lag 3/w_o; an estimate that overshoots
#: its step, as the Kalman filter's does by up to 100 %, fakes more)
FAKE_MARGIN = 3.0
#: [-] share of the creep-acceleration threshold by which the reference may fall beyond the
#: fall of |mu| within a steady clear time. Held to the budget alone, the reference could not
#: come back from the noise the rise budget lets it follow (a heavy train's noisy ramp: 0.3-0.5
#: m/s^2 above the train, detection 91 -> 201 ms); with the whole threshold, a wheel slowing
#: as a torque is eased still dragged it far enough to read its return as a slip.
FALL_NOISE_SHARE = 0.5


@jit
def reset_flag(f, i):
    """Forget axle i's peak-flag history (flag down)."""
    for row in (FLAG, F_STARTED, STALL_T, RAISE_T, CLEAR_T, STEADY_T, ENV_UP, ENV_DOWN, DIRECTION,
                F_AGE,
                RATE_SLOW, RATE_NOISE, ACCEL_SLOW, ACCEL_NOISE, MU_ENV, BUDGET, FALL_ENV,
                STALL_DV, STALL_DMU, EXCURSION, CLEAR_RISE, TORQUE_AT_RISE, MU_AT_RISE,
                BEYOND_HIGH, BEYOND_LOW, QUIET_T, ACCEL_LAG, QUIET_ACCEL, FALL_BUDGET, CLEAR_FALL,
                FALL_BEYOND):
        f[row, i] = 0.0


@jit
def train_accel_bounds(mu_envelope, load_share, margin, gravity):
    """Bounds [m/s^2] on the train's acceleration along the direction of the adhesion: by (6)
    the train is driven by adhesion forces of about the axles' recent |mu| peak at most, each
    axle's W g moving its share M / n of the train's mass (``load_share`` = W n / M, 1 for a
    light engine), plus gradient and drag within ``margin`` (a share of g), so
    direction * a_t lies in [-margin g, (|mu|peak W n / M + margin) g]."""
    return -margin * gravity, (mu_envelope * load_share + margin) * gravity


@jit
def widen_bounds(f, i, along, low, high, clearance, k):
    """Learn how far the train's acceleration ``along`` the adhesion [m/s^2] lies beyond the
    bounds [low, high] of ``train_accel_bounds`` in quiet running (flag down, |mu| and the
    creep steady: the wheel runs with the train), i.e. the gradient and running resistance
    beyond ``train_accel_margin`` (a light engine's drag at speed, a steep line). The widened
    bounds clear that acceleration by ``clearance`` (its noise threshold); learnt by the share
    ``k`` of a sample's time over the learning time constant while quiet, held otherwise."""
    f[BEYOND_HIGH, i] += k * (max(along + clearance - high, 0.0) - f[BEYOND_HIGH, i])
    f[BEYOND_LOW, i] += k * (max(low - along + clearance, 0.0) - f[BEYOND_LOW, i])


@jit
def add_to_budget(f, i, budget_row, clear_row, rate, rate_thr, rate_noise, counting, gain, h,
                  decay):
    """Add to what the reference may still move by along one sign (``budget_row``) the
    largest axle's d|mu|/dt along it (``rate`` [1/s]) times ``gain`` = (W n / M) g
    [m/s^2] over h [s], forgetting by ``decay`` (over MU_ENVELOPE_DECAY). This axle counts
    with its rate beyond its noise level (noise is no adhesion: half of it would feed the
    budget, and so the reference, on noisy sensors), the other axles with their clear rate
    only (beyond their noise thresholds, ``clear_row``), as last seen."""
    f[clear_row, i] = max(rate - rate_thr, 0.0) if counting else 0.0
    largest = largest_of_others(f, clear_row, i, max(rate - rate_noise, 0.0))
    f[budget_row, i] = f[budget_row, i] * decay + gain * largest * h


@jit
def largest_of_others(f, row, i, value):
    """The largest of ``value`` and of row ``row`` over the axles other than i (their last
    values: the flag's train-wide quantities)."""
    for j in range(f.shape[1]):
        if j != i:
            value = max(value, f[row, j])
    return value


@jit
def noise_level(f, i, value, slow_row, noise_row, floor, h, learn):
    """Track the noise of a signal of axle i: its high-pass part (value minus a
    ``NOISE_HIGHPASS`` lag) averaged in absolute value over up to ``NOISE_AVERAGING`` (less
    while the flag is young), each sample clipped at 3 x the current level so that a transient
    barely moves it; ``learn`` False freezes the level. Returns the level (>= floor / 3)."""
    f[slow_row, i] += (1.0 - math.exp(-h / NOISE_HIGHPASS)) * (value - f[slow_row, i])
    level = max(f[noise_row, i], floor / 3.0)
    if learn:
        averaging = min(max(f[F_AGE, i], 0.02), NOISE_AVERAGING)
        # (learning starts half-way through the flag's settle time: see peak_axle)
        sample = min(1.25 * abs(value - f[slow_row, i]), 3.0 * level)
        level += min(h / averaging, 1.0) * (sample - level)
    f[noise_row, i] = max(level, floor / 3.0)
    return f[noise_row, i]


@jit
def peak_axle(f, c, i, mu, mu_dot, motor_accel, torque_rate, torque_surge, torque, h):
    """Advance the peak flag of axle i by h [s] (module ``peak``, eqs. (7)-(8)); returns it.

    Sign-symmetric: evidence is read in the direction of the adhesion, d|mu|/dt against
    d|v_s|/dt = direction x (wheel acceleration - train-acceleration reference), so braking
    slides flag as traction slips do."""
    mu_rate_thr, accel_thr = c[C_MU_RATE, i], c[C_ACCEL, i]
    # the dwell spans at least DWELL_SAMPLES samples: below about 300 Hz one sample's noise
    # would otherwise raise or clear the flag on its own
    dwell = max(c[C_DWELL, i], (DWELL_SAMPLES - 0.5) * h)
    steady_clear, reference_tc = c[C_STEADY_CLEAR, i], c[C_REFERENCE_TC, i]
    blanking, relative = c[C_BLANKING, i], c[C_RELATIVE, i]
    envelope_tc, margin = c[C_ENVELOPE_TC, i], c[C_MARGIN, i]
    direction_thr, settle = c[C_DIRECTION, i], c[C_SETTLE, i]
    noise_factor, stall_time = c[C_NOISE_FACTOR, i], c[C_STALL_TIME, i]
    speed_per_motor_speed = c[C_SPEED_PER_MOTOR_SPEED, i]
    gravity, load_share = c[C_GRAVITY, i], c[C_LOAD_SHARE, i]
    accel = speed_per_motor_speed * motor_accel
    # traction (+1) or braking (-1): changes when the motor torque and mu both say so (an
    # estimate that overshoots through zero after a torque cut does not flip it)
    drive = 1.0 if mu >= 0.0 else -1.0
    if f[DIRECTION, i] == 0.0 or (abs(mu) > direction_thr and drive * torque > 0.0):
        if f[DIRECTION, i] != drive:
            # the bounds are read along the adhesion: what was learnt beyond them flips
            f[BEYOND_HIGH, i] = f[BEYOND_LOW, i] = f[QUIET_T, i] = 0.0
            f[ACCEL_LAG, i] = drive * accel
        f[DIRECTION, i] = drive
    sigma = f[DIRECTION, i]
    envelope_decay = math.exp(-h / MU_ENVELOPE_DECAY)
    steady_decay = math.exp(-h / steady_clear)
    f[MU_ENV, i] = max(abs(mu), f[MU_ENV, i] * envelope_decay)
    # the train is driven by every axle: the bounds take the largest recent |mu| of them all
    # (the others' as last seen)
    base_low, base_high = train_accel_bounds(largest_of_others(f, MU_ENV, i, f[MU_ENV, i]),
                                             load_share, margin, gravity)
    low, high = base_low - f[BEYOND_LOW, i], base_high + f[BEYOND_HIGH, i]
    bounded_accel = sigma * min(max(sigma * accel, low), high)
    if f[F_STARTED, i] == 0.0:
        f[F_STARTED, i] = 1.0
        f[F_AGE, i] = 0.0
        f[RATE_SLOW, i] = sigma * mu_dot
        f[ACCEL_SLOW, i] = 0.0
    f[F_AGE, i] += h
    counting = f[F_AGE, i] >= settle
    flag = f[FLAG, i] == 1.0
    if not counting:
        # The observer may start while the axle already pulls or brakes: the train's
        # acceleration starts at the wheel's own (within the physical bounds), never at zero;
        # the noise levels are learnt; no evidence counts yet.
        f[REFERENCE, i] = bounded_accel
    creep_accel = sigma * (accel - f[REFERENCE, i])      # d|v_s|/dt
    magnitude_rate = sigma * mu_dot                      # d|mu|/dt
    # the estimate itself settles during the first half of the flag's settle time; torque
    # transients are not noise
    learn = not flag and torque_rate < 0.25 * blanking and f[F_AGE, i] >= 0.5 * settle
    rate_noise = noise_level(f, i, magnitude_rate, RATE_SLOW, RATE_NOISE, mu_rate_thr, h, learn)
    accel_noise = noise_level(f, i, creep_accel, ACCEL_SLOW, ACCEL_NOISE, accel_thr, h, learn)
    rate_thr = max(mu_rate_thr, noise_factor * rate_noise)
    acc_thr = max(accel_thr, noise_factor * accel_noise)
    decay = math.exp(-h / envelope_tc)
    f[ENV_UP, i] = max(max(magnitude_rate, 0.0), f[ENV_UP, i] * decay)
    f[ENV_DOWN, i] = max(max(-magnitude_rate, 0.0), f[ENV_DOWN, i] * decay)
    f[FALL_ENV, i] = max(-creep_accel, f[FALL_ENV, i] * math.exp(-h / REBOUND_TIME))
    rising = creep_accel > acc_thr
    falling = creep_accel < -acc_thr
    rebounding = creep_accel < f[FALL_ENV, i]
    grows = magnitude_rate > max(rate_thr, relative * f[ENV_DOWN, i])
    shrinks = magnitude_rate < -max(rate_thr, relative * f[ENV_UP, i])
    calm = torque_rate < blanking
    # after a torque step up the estimate overshoots and returns (d|mu|/dt < 0) while the
    # acceleration it implies is still high: no slip evidence while that transient lasts
    settled = abs(torque_surge) < blanking
    # quiet running with the flag down (|mu| steady, the creep neither growing nor falling, no
    # torque transient, and the wheel's acceleration holding still: by (6) a train's changes
    # only with the adhesion and by TRAIN_JERK_DRIFT, so a wheel running slowly away past a
    # flat peak is not quiet): the wheel runs with the train, whatever the bounds assumed
    f[ACCEL_LAG, i] += (1.0 - steady_decay) * (sigma * accel - f[ACCEL_LAG, i])
    quiet = (not flag and counting and calm and settled and abs(mu_dot) < rate_thr
             and not rising and not falling)
    if quiet and f[QUIET_T, i] > 0.0 and abs(f[ACCEL_LAG, i] - f[QUIET_ACCEL, i]) <= \
            0.5 * acc_thr + TRAIN_JERK_DRIFT * f[QUIET_T, i]:
        f[QUIET_T, i] += h
    elif quiet:
        f[QUIET_T, i] = h
        f[QUIET_ACCEL, i] = f[ACCEL_LAG, i]
    else:
        f[QUIET_T, i] = 0.0
    if f[QUIET_T, i] >= QUIET_TIME:
        widen_bounds(f, i, f[ACCEL_LAG, i], base_low, base_high, acc_thr, 1.0 - steady_decay)
    # after a change of torque ramp (a notch wound back up) the lagging T_L fakes a creep
    # acceleration of about surge_accel_gain x surge, in the direction of the surge: no slip
    # evidence while that could pass for a growing creep (a surge against the adhesion, the
    # torque eased, fakes none; the reference still tracks: the transient is slow), unless
    # the creep grows by more than the threshold beyond FAKE_MARGIN times it: torque noise
    # makes the surge flicker, and a light motor's gain turns that flicker into fakes beyond
    # the threshold, which blanked real slips for up to 100 ms
    fake_growth = c[C_SURGE_ACCEL, i] * sigma * torque_surge
    ramp_settled = fake_growth < acc_thr or creep_accel - FAKE_MARGIN * fake_growth > acc_thr
    plausible = low <= sigma * accel <= high    # the wheel moves as a train can
    # The slope d|mu|/d|v_s| = (d|mu|/dt) / (d|v_s|/dt), eq. (7), read with the noise margins:
    # while the creep grows (rising), the evidence bounds it between
    # (d|mu|/dt -+ rate_thr) / (d|v_s|/dt -+ acc_thr).
    # |mu| falls, the creep grows
    onset = shrinks and rising and settled and ramp_settled and not rebounding
    negative = onset or (grows and falling)     # ... or |mu| recovers as the creep falls
    # |mu| and the creep move together along a clearly positive slope, or |mu| moves while
    # the wheel keeps pace with the train (a steep, i.e. stable, part of the curve), or the
    # torque was eased: below EASED_SHARE of its value at the rise, with |mu| below that share
    # of its value then (a wheel still decelerating back from beyond the peak transmits most
    # of it), the creep back below its value then and the wheel moving as a train can (one
    # still coming back from a slide on a rail that has turned bad moves faster). The
    # reference, held from before the cut, reads the train's smaller acceleration as a falling
    # creep and the observer rings after the cut, so neither the slope nor steady running
    # would show it for a while
    positive = ((rising and magnitude_rate - rate_thr > STALL_SLOPE * (creep_accel + acc_thr))
                or (shrinks and falling)
                or ((grows or shrinks) and not (rising or falling) and plausible)
                or (flag and not rising and sigma * torque < EASED_SHARE * f[TORQUE_AT_RISE, i]
                    and abs(mu) < EASED_SHARE * f[MU_AT_RISE, i] and f[EXCURSION, i] < 0.0
                    and plausible)
                ) and calm
    # the creep grows while |mu| barely does: at or past a flat peak. Over the recent window
    # of growth (the last STALL_MEMORY x stall_time of it, exponentially weighted: growth
    # along the stable part of the curve before the peak must not hide the stall), by (7)
    # integrated, the slope is D|mu| / D|v_s|; it stalls when even its upper bound with the
    # noise margins, (D|mu| + rate_thr T) / (D|v_s| - acc_thr T), is below STALL_SLOPE
    growing = rising and calm and settled and ramp_settled and not rebounding and not onset \
        and not positive
    window = f[STALL_T, i] + h if growing and counting else 0.0
    memory = STALL_MEMORY * stall_time
    forget = math.exp(-h / memory)
    weight = memory * (1.0 - math.exp(-window / memory))   # the weighted window [s]
    f[STALL_DV, i] = f[STALL_DV, i] * forget + creep_accel * h if window > 0.0 else 0.0
    f[STALL_DMU, i] = f[STALL_DMU, i] * forget + magnitude_rate * h if window > 0.0 else 0.0
    stalled = window > 0.0 and f[STALL_DMU, i] + rate_thr * weight < STALL_SLOPE * (
        f[STALL_DV, i] - acc_thr * weight)
    # |mu| steady while the wheel keeps pace with the train (a point beyond the peak is not
    # steady: its creep runs away)
    steady = plausible and abs(mu_dot) < rate_thr and not rising
    f[RAISE_T, i] = f[RAISE_T, i] + h if onset and counting else 0.0
    f[STALL_T, i] = window
    # re-adhesion, also while the torque is still being eased (the slope evidence above waits
    # for the torque to settle): the torque below READHESION_SHARE of its value at the rise,
    # the creep falling and back below its value then, |mu| falling unless the torque moves
    readhered = (flag and falling and f[EXCURSION, i] < 0.0 and (shrinks or not calm)
                 and sigma * torque < READHESION_SHARE * f[TORQUE_AT_RISE, i])
    f[CLEAR_T, i] = f[CLEAR_T, i] + h if (positive or readhered) and not negative else 0.0
    f[STEADY_T, i] = f[STEADY_T, i] + h if steady and not negative else 0.0
    if not flag and ((f[RAISE_T, i] >= dwell and f[RAISE_T, i] > 0.0)
                     or (stalled and window >= stall_time)):
        flag = True
        f[CLEAR_T, i] = 0.0
        f[EXCURSION, i] = 0.0
        f[TORQUE_AT_RISE, i] = sigma * torque
        f[MU_AT_RISE, i] = abs(mu)
    elif flag and f[CLEAR_T, i] >= dwell and f[CLEAR_T, i] > 0.0 \
            and f[EXCURSION, i] < EXCURSION_LIMIT:
        flag = False
        f[RAISE_T, i] = f[STALL_T, i] = f[STALL_DV, i] = f[STALL_DMU, i] = 0.0
    elif flag and f[STEADY_T, i] >= steady_clear and f[EXCURSION, i] < EXCURSION_LIMIT:
        # steady at a plausible acceleration: the wheel runs with the train (a steady point
        # beyond the peak is unstable), so the train's acceleration is the wheel's
        flag = False
        f[REFERENCE, i] = bounded_accel
    f[FLAG, i] = 1.0 if flag else 0.0
    if flag:
        f[EXCURSION, i] += creep_accel * h
        # held while the flag is up, but for slow drift towards the wheel: a reference that
        # is wrong cannot hold the flag up (through "rising") for longer than its error /
        # TRAIN_JERK_DRIFT
        drift = TRAIN_JERK_DRIFT * h
        f[REFERENCE, i] += min(max(bounded_accel - f[REFERENCE, i], -drift), drift)
    elif counting:
        # A first-order tracker of the wheel's acceleration, frozen while the flag is up and
        # while a torque transient makes the acceleration estimate unreliable. By (6) the
        # train's acceleration grows only with the adhesion the axles transmit,
        # d(a_t) ~ (W n/M) g d|mu| with W n/M <= 1, plus slow drift: the reference may rise
        # (along the direction of the adhesion) by the budget (W n/M) g d|mu| accumulates
        # (W n/M = 1 when the train mass is unknown; decaying
        # over MU_ENVELOPE_DECAY) + TRAIN_JERK_DRIFT h, so a wheel that accelerates away
        # while |mu| stalls or falls (a slip) cannot drag it along. Likewise it may fall only
        # by the budget the axles' fall of |mu| accumulates, (W n/M) g d|mu| + drift, and not
        # while the creep is falling: a wheel decelerating back onto the curve (re-adhesion,
        # also under a torque eased slowly enough that the tracker would keep pace with it)
        # does not drag it down.
        step = sigma * (1.0 - math.exp(-h / reference_tc)) * (bounded_accel - f[REFERENCE, i])
        up = f[BUDGET, i] + TRAIN_JERK_DRIFT * h
        down = f[FALL_BUDGET, i] + TRAIN_JERK_DRIFT * h
        if f[STEADY_T, i] >= steady_clear:
            pass    # steady running at a plausible acceleration: the wheel runs with the train
        elif not settled:
            step = 0.0
        elif step > up:
            step = up
        elif step < 0.0 and falling:
            step = 0.0
        elif step < -down:
            # beyond the budget by at most FALL_NOISE_SHARE of the creep-acceleration
            # threshold within a steady clear time: the tracker's own noise (which the rise
            # budget lets it follow up), not a wheel slowing systematically
            step = -down - min(-step - down,
                               max(FALL_NOISE_SHARE * acc_thr - f[FALL_BEYOND, i], 0.0))
        f[FALL_BEYOND, i] = f[FALL_BEYOND, i] * steady_decay + max(-step - down, 0.0)
        f[BUDGET, i] = max(0.0, f[BUDGET, i] - max(step, 0.0))
        f[FALL_BUDGET, i] = max(0.0, f[FALL_BUDGET, i] - max(-step, 0.0))
        f[REFERENCE, i] += sigma * step
    # the train's acceleration grows (falls) with every axle's adhesion: by (6),
    # d(a_t)/dt <= g sum_j (W_j / M) d|mu_j|/dt <= (W n / M) g max_j d|mu_j|/dt
    gain = load_share * gravity
    add_to_budget(f, i, BUDGET, CLEAR_RISE, magnitude_rate, rate_thr, rate_noise, counting,
                  gain, h, envelope_decay)
    add_to_budget(f, i, FALL_BUDGET, CLEAR_FALL, -magnitude_rate, rate_thr, rate_noise,
                  counting, gain, h, envelope_decay)
    reference = sigma * f[REFERENCE, i]
    if reference < low or reference > high:
        f[REFERENCE, i] = sigma * min(max(reference, low), high)
    return flag


@jit
def peak_axles(f, c, mu, mu_dot, motor_accel, torque_rate, torque_surge, torque, dt, active,
               flags):
    """``peak_axle`` over the active axles of one sample; inactive axles keep their state."""
    for i in range(f.shape[1]):
        if active[i]:
            peak_axle(f, c, i, mu[i], mu_dot[i], motor_accel[i], torque_rate[i],
                      torque_surge[i], torque[i], dt[i])
        flags[i] = f[FLAG, i] == 1.0
