"""Per-sample equations of the estimators as scalar loops over (samples, axles).

The one implementation of the cascaded SMO's step, the shared start-up, the peak-flag signals,
the peak flag and the divergence watch. numba compiles these functions to machine code (issue
#5: numpy's per-call overhead limited one axle to about 10 k samples/s); without numba, or with
``ADHESION_NO_JIT=1``, the very same Python runs (same results; about 100 times slower over
blocks, 2-12 times per sample). State lives in 2-D float arrays, one row per variable (the
``*_ROWS`` names), one column per axle; booleans are 0/1.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from types import ModuleType

import numpy as np

try:
    if os.environ.get("ADHESION_NO_JIT", "") not in ("", "0"):
        raise ImportError("ADHESION_NO_JIT set")
    import numba

    jit = numba.njit(cache=True, nogil=True)
    COMPILED = True
except ImportError:
    def jit(function):
        return function

    COMPILED = False


def jit_calling(*modules: ModuleType):
    """``jit`` for a function that calls compiled functions of other ``modules``. numba keys
    a function's cache by the source of its own file only, and the cached machine code holds
    its callees as they were compiled: after a change of a callee's file alone (an upgrade, a
    checkout) the caller would run the old callee. The cache key here also takes the source
    of each of ``modules``; where numba's cache is not laid out as this expects (as in
    numba 0.68: ``Dispatcher._cache._cache_file._source_stamp``), the caller is not cached
    (compiled in each process: slower start, never stale); so too where a module's source
    cannot be read."""
    def decorate(function):
        dispatcher = jit(function)
        if COMPILED:
            try:
                digests = tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest()
                                for m in modules)
                cache_file = dispatcher._cache._cache_file
                cache_file._source_stamp = (cache_file._source_stamp, digests)
            except (AttributeError, OSError, TypeError):
                from numba.core.caching import NullCache
                dispatcher._cache = NullCache()
        return dispatcher
    return decorate

#: ObserverBase state rows: start-up and the peak flag's input signals.
BASE_ROWS = ("started", "primed", "age", "first_theta", "wheel_accel", "accel_matched",
             "torque_filtered", "torque_slow", "torque_slower")
STARTED, PRIMED, AGE, FIRST_THETA, WHEEL_ACCEL, ACCEL_MATCHED, TORQUE_FILTERED, TORQUE_SLOW, \
    TORQUE_SLOWER = range(9)

#: CascadedSMO state rows: (14) x1, x2; (30)-(31) z1, z2, z3; filtered (29), (53); T_m of the
#: previous sample; switching terms v1..v5 of the previous sample.
SMO_ROWS = ("x1", "x2", "z1", "z2", "z3", "load_torque", "load_torque_dot", "torque_prev",
            "v1", "v2", "v3", "v4", "v5")
X1, X2, Z1, Z2, Z3, LOAD, LOAD_DOT, TORQUE_PREV, V1, V2, V3, V4, V5 = range(13)
#: ImplicitCascadedSMO state rows: SMO_ROWS plus the inner stages of its output filters
#: (``smo_implicit_axle``).
IMPLICIT_ROWS = (*SMO_ROWS, "load_torque_stage", "load_torque_dot_stage1",
                 "load_torque_dot_stage2")
LOAD_STAGE, LOAD_DOT_STAGE1, LOAD_DOT_STAGE2 = range(13, 16)
#: first-order lags in cascade that read the implicit SMO's (29) (``smo_implicit_axle``; its
#: DC delay is this many 1/W); (53) is read through three at omega_o
IMPLICIT_LOAD_ORDER = 2

#: Gain vector of the SMO kernel, filled by name (``CascadedSMO.retune``) and read by the
#: index constants below.
SMO_GAINS = ("k1", "delta1", "k2", "delta2", "kappa1", "delta3", "kappa2", "delta4", "kappa3",
             "delta5", "filter_bandwidth", "load_filter_bandwidth", "lag_compensation",
             "motor_inertia", "settle_time", "mu_per_load_torque")
G_K1, G_DELTA1, G_K2, G_DELTA2, G_KAPPA1, G_DELTA3, G_KAPPA2, G_DELTA4, G_KAPPA3, G_DELTA5, \
    G_BANDWIDTH, G_LOAD_BANDWIDTH, G_LAG, G_INERTIA, G_SETTLE, G_MU_PER_LOAD = \
    range(len(SMO_GAINS))

#: PeakFlag state rows. ``direction`` is the sign of the adhesion (+1 traction, -1 braking).
#: ``age`` runs from the first converged sample; ``*_slow`` are the slow parts and ``*_noise``
#: the noise levels (mean absolute high-pass part x 1.25) of d|mu|/dt and d|v_s|/dt.
FLAG_ROWS = ("flag", "started", "reference", "stall_time", "envelope_up", "envelope_down",
             "raise_time", "clear_time", "steady_time", "direction", "age", "rate_slow",
             "rate_noise", "accel_slow", "accel_noise", "mu_envelope", "rise_budget",
             "fall_envelope", "stall_creep", "stall_mu", "excursion", "clear_rise",
             "torque_at_rise", "mu_at_rise")
FLAG, F_STARTED, REFERENCE, STALL_T, ENV_UP, ENV_DOWN, RAISE_T, CLEAR_T, STEADY_T, \
    DIRECTION, F_AGE, RATE_SLOW, RATE_NOISE, ACCEL_SLOW, ACCEL_NOISE, MU_ENV, BUDGET, \
    FALL_ENV, STALL_DV, STALL_DMU, EXCURSION, CLEAR_RISE, TORQUE_AT_RISE, MU_AT_RISE = range(24)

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
#: [s] memory of the recent |mu| peak behind the bounds on the train's acceleration and of
#: the budget by which the reference may rise.
MU_ENVELOPE_DECAY = 0.5
#: [m/s^3] change of the train's acceleration not caused by the axles' adhesion (drag,
#: gradient changes) that the reference may follow.
TRAIN_JERK_DRIFT = 0.05

#: Flag configuration vector (PeakFlagConfig fields plus r / R_g and g).
FLAG_CONFIG = ("mu_rate_threshold", "creep_accel_threshold", "dwell", "steady_clear_time",
               "reference_time_constant", "torque_rate_blanking", "relative_threshold",
               "envelope_time_constant", "train_accel_margin", "direction_threshold",
               "settle_time", "noise_factor", "stall_time", "speed_per_motor_speed", "gravity",
               "surge_accel_gain")
C_MU_RATE, C_ACCEL, C_DWELL, C_STEADY_CLEAR, C_REFERENCE_TC, C_BLANKING, C_RELATIVE, \
    C_ENVELOPE_TC, C_MARGIN, C_DIRECTION, C_SETTLE, C_NOISE_FACTOR, C_STALL_TIME, \
    C_SPEED_PER_MOTOR_SPEED, C_GRAVITY, C_SURGE_ACCEL = range(len(FLAG_CONFIG))

#: Output rows of one sample (``Estimate`` fields, then the flag).
OUT_ROWS = ("mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed", "motor_accel",
            "torque_rate", "torque_surge", "residual", "converged", "peak", "diverged")
MU, MU_DOT, OUT_LOAD, OUT_LOAD_DOT, SPEED, ACCEL, TORQUE_RATE, TORQUE_SURGE, RESIDUAL, \
    CONVERGED, PEAK, DIVERGED = range(12)

# start-up phases returned by ``start_axle``
FRESH, SECOND, RUN = 1, 2, 3


@jit
def relay(error, height, layer):
    """k sgn(e) with the paper's relay approximation sgn(e) ~ e / (|e| + delta) (after (53))."""
    return height * error / (abs(error) + layer)


@jit
def lag(v1, k2, delta2, load_filter_bandwidth):
    """DC group delay [s] of the filtered load torque at the operating point v1 (gains rule 5):
    1 / l2' + 1 / W, l2' the slope of relay (16) at v1."""
    slope2 = k2 * delta2 / (abs(v1) + delta2) ** 2
    return 1.0 / slope2 + 1.0 / load_filter_bandwidth


@jit
def reset_start(base, i):
    """Forget axle i's start-up: it restarts at its next sample."""
    base[STARTED, i] = 0.0
    base[PRIMED, i] = 0.0
    base[AGE, i] = 0.0


@jit
def reset_flag(f, i):
    """Forget axle i's peak-flag history (flag down)."""
    for row in (FLAG, F_STARTED, STALL_T, RAISE_T, CLEAR_T, STEADY_T, ENV_UP, ENV_DOWN, DIRECTION,
                F_AGE,
                RATE_SLOW, RATE_NOISE, ACCEL_SLOW, ACCEL_NOISE, MU_ENV, BUDGET, FALL_ENV,
                STALL_DV, STALL_DMU, EXCURSION, CLEAR_RISE, TORQUE_AT_RISE, MU_AT_RISE):
        f[row, i] = 0.0


@jit
def diverged(over, i, residual, bound, needed):
    """Divergence watch of axle i: True when |residual| [rad] has stayed beyond ``bound`` (the
    relay boundary layer delta3) for ``needed`` samples in a row (0: watch off); the count
    then restarts."""
    over[i] = over[i] + 1.0 if abs(residual) > bound else 0.0
    if needed > 0 and over[i] >= needed:
        over[i] = 0.0
        return True
    return False


@jit
def start_axle(base, i, theta, torque, dt):
    """Start-up of axle i on an active sample: the first sample (FRESH) sets the angle, the
    second (SECOND) the speed by finite difference; RUN afterwards. Returns (phase, speed)."""
    if base[STARTED, i] == 0.0:
        base[FIRST_THETA, i] = theta
        base[TORQUE_FILTERED, i] = torque
        base[TORQUE_SLOW, i] = torque
        base[TORQUE_SLOWER, i] = torque
        base[WHEEL_ACCEL, i] = 0.0
        base[ACCEL_MATCHED, i] = 0.0
        base[AGE, i] = 0.0
        base[STARTED, i] = 1.0
        return FRESH, 0.0
    if base[PRIMED, i] == 0.0:
        base[PRIMED, i] = 1.0
        return SECOND, (theta - base[FIRST_THETA, i]) / dt
    return RUN, 0.0


@jit
def converged_axle(base, i, settle_time):
    """Axle i is past its second sample and has run for ``settle_time`` [s]."""
    return base[PRIMED, i] == 1.0 and base[AGE, i] >= settle_time


@jit
def flag_signals(base, i, torque, h, load_filtered, load_lag, motor_inertia, bandwidth,
                 settle_time, mu_per_load_torque):
    """Advance the peak flag's inputs of axle i by h [s]; returns (motor acceleration delayed
    like d(mu)/dt [rad/s^2], torque rate in mu units [1/s], torque surge [1/s], converged).

    The acceleration (T_m - T_L)/J_m through a lag of 1/w; d(mu)/dt lags about 3/w (derivative
    observer 2/w, filter 1/w), so one more first-order lag of 2/w aligns the two. From T_m
    through a lag of 1/w (against torque noise), the torque rate is |T_f - T_f delayed 3/w| /
    (3/w); the surge is the signed difference of two such lags in cascade, divided by 3/w:
    zero on a steady ramp, it marks the observers' transient for about 9/w after a torque
    step or a change of ramp. ``load_filtered`` lags T_L by ``load_lag`` [s] on a ramp: the
    acceleration adds back load_lag x the (slow) torque rate, else a ramp would read, with a
    small J_m, as metres per second squared of creep acceleration."""
    w = bandwidth
    a = 1.0 - math.exp(-w * h)
    base[TORQUE_FILTERED, i] += a * (torque - base[TORQUE_FILTERED, i])
    filtered = base[TORQUE_FILTERED, i]
    c = 1.0 - math.exp(-w / 3.0 * h)
    base[TORQUE_SLOW, i] += c * (filtered - base[TORQUE_SLOW, i])
    base[TORQUE_SLOWER, i] += c * (base[TORQUE_SLOW, i] - base[TORQUE_SLOWER, i])
    scale = mu_per_load_torque * w / 3.0
    rate = abs(filtered - base[TORQUE_SLOW, i]) * scale
    surge = ((filtered - base[TORQUE_SLOW, i])
             - (base[TORQUE_SLOW, i] - base[TORQUE_SLOWER, i])) * scale
    # on a steady ramp (no surge) add back the lag; not after a step, where the estimate's
    # own transient differs from a ramp's lag
    steadiness = max(0.0, 1.0 - abs(surge) / max(rate, 1e-12))
    load = load_filtered + load_lag * (filtered - base[TORQUE_SLOW, i]) * w / 3.0 * steadiness
    base[WHEEL_ACCEL, i] += a * ((torque - load) / motor_inertia - base[WHEEL_ACCEL, i])
    b = 1.0 - math.exp(-0.5 * w * h)
    base[ACCEL_MATCHED, i] += b * (base[WHEEL_ACCEL, i] - base[ACCEL_MATCHED, i])
    base[AGE, i] += h
    return base[ACCEL_MATCHED, i], rate, surge, converged_axle(base, i, settle_time)


@jit
def start_axles(base, theta, torque, dt, active, phase, speed):
    """``start_axle`` over the axles of one sample (baselines): fills phase (0 = inactive) and
    speed (set on SECOND)."""
    for i in range(base.shape[1]):
        phase[i], speed[i] = start_axle(base, i, theta[i], torque[i], dt[i]) if active[i] \
            else (0, 0.0)


@jit
def flag_signals_axles(base, torque, h, load_filtered, active, motor_inertia, bandwidth,
                       settle_time, mu_per_load_torque, accel, rate, surge, converged):
    """``flag_signals`` over the active axles of one sample (baselines: their estimate's own
    lag is not compensated)."""
    for i in range(base.shape[1]):
        if active[i]:
            accel[i], rate[i], surge[i], converged[i] = flag_signals(
                base, i, torque[i], h[i], load_filtered[i], 0.0, motor_inertia, bandwidth,
                settle_time, mu_per_load_torque)
        else:
            accel[i] = base[ACCEL_MATCHED, i]
            rate[i] = surge[i] = 0.0
            converged[i] = converged_axle(base, i, settle_time)


@jit
def smo_start(s, base, i, theta, torque, dt, implicit):
    """Start-up of axle i of either SMO (``start_axle``): the first sample sets the angle
    estimates and the load torque to T_m (no acceleration), the filters from there (the
    ``implicit`` SMO's inner filter stages too); the second the speed. Returns (phase, h),
    h the step to advance by (0 until the axle runs)."""
    phase, speed = start_axle(base, i, theta, torque, dt)
    if phase == FRESH:
        s[X1, i] = s[Z1, i] = theta
        s[X2, i] = s[Z2, i] = 0.0
        s[Z3, i] = s[LOAD, i] = torque
        s[LOAD_DOT, i] = 0.0
        if implicit:
            s[LOAD_STAGE, i] = torque
            s[LOAD_DOT_STAGE1, i] = s[LOAD_DOT_STAGE2, i] = 0.0
        s[TORQUE_PREV, i] = torque
    elif phase == SECOND:
        s[X1, i] = s[Z1, i] = theta
        s[X2, i] = s[Z2, i] = speed
        s[TORQUE_PREV, i] = torque
    return phase, (dt if phase == RUN else 0.0)


@jit
def smo_axle(s, base, g, i, theta, torque, dt, out):
    """One sample of axle i of the cascaded SMO: load-torque observer (14)-(16), (24), (29),
    derivative observer (30)-(32), (43), (48), (53), mu and d(mu)/dt by (9)-(10); fills out[:8]
    (``OUT_ROWS``) and out[CONVERGED]."""
    k1, d1, k2, d2 = g[G_K1], g[G_DELTA1], g[G_K2], g[G_DELTA2]
    kappa1, d3, kappa2, d4 = g[G_KAPPA1], g[G_DELTA3], g[G_KAPPA2], g[G_DELTA4]
    kappa3, d5 = g[G_KAPPA3], g[G_DELTA5]
    w, w_load, j = g[G_BANDWIDTH], g[G_LOAD_BANDWIDTH], g[G_INERTIA]
    settle, k_mu = g[G_SETTLE], g[G_MU_PER_LOAD]
    phase, h = smo_start(s, base, i, theta, torque, dt, False)
    # Predict from the previous sample to this one with the previous torque and switching
    # terms: observers (14) and (30)-(31), forward Euler.
    tq = s[TORQUE_PREV, i]
    s[X1, i] += h * (s[X2, i] + s[V1, i])                       # (14)
    s[X2, i] += h * (tq / j + s[V2, i])                          # (14)
    s[Z1, i] += h * (s[Z2, i] + s[V3, i])                       # (30)
    s[Z2, i] += h * ((tq - s[Z3, i]) / j + s[V4, i])             # (30)
    s[Z3, i] += h * s[V5, i]                                      # (31)
    # Correct with this sample's angle.
    # Load-torque observer: e1 (17), v1 (16), e2 by (24), v2 (16), T_L by (29).
    v1 = relay(theta - s[X1, i], k1, d1)
    v2 = relay(v1, k2, d2)
    load_raw = -j * v2
    # Derivative observer: E1 (33), v3 (32), E2 by (43), v4, E3 by (48), v5, dT_L/dt (53).
    residual = theta - s[Z1, i]
    v3 = relay(residual, kappa1, d3)
    v4 = relay(v3, kappa2, d4)
    v5 = relay(-j * v4, kappa3, d5)
    s[V1, i], s[V2, i], s[V3, i], s[V4, i], s[V5, i] = v1, v2, v3, v4, v5
    s[TORQUE_PREV, i] = torque
    # Equivalent control through a first-order filter (exact discretisation per dt).
    s[LOAD, i] += (1.0 - math.exp(-w_load * h)) * (load_raw - s[LOAD, i])
    s[LOAD_DOT, i] += (1.0 - math.exp(-w * h)) * (v5 - s[LOAD_DOT, i])
    lag_time = load_lag(s, g, i, False)
    smo_estimates(s, g, i, lag_time, out)
    out[SPEED] = s[Z2, i] + (v3 if phase == RUN else 0.0)
    out[ACCEL], out[TORQUE_RATE], out[TORQUE_SURGE], converged = flag_signals(
        base, i, torque, h, s[LOAD, i], lag_time, j, w, settle, k_mu)
    out[RESIDUAL] = residual
    out[CONVERGED] = 1.0 if converged else 0.0


@jit
def load_lag(s, g, i, implicit):
    """DC group delay [s] of axle i's filtered equivalent control (29) (gains rule 5): at the
    operating point v1 for the smo; IMPLICIT_LOAD_ORDER / W, its filter's, for the implicit
    SMO."""
    if implicit:
        return IMPLICIT_LOAD_ORDER / g[G_LOAD_BANDWIDTH]
    return lag(s[V1, i], g[G_K2], g[G_DELTA2], g[G_LOAD_BANDWIDTH])


@jit
def smo_estimates(s, g, i, lag_time, out):
    """T_L, dT_L/dt, mu (9) and d(mu)/dt (10) of axle i from its state into out. Rule 5 of
    gains: T_L is the filtered equivalent control (29) plus its DC group delay ``lag_time``
    (``load_lag``) times dT_L/dt (53)."""
    load = s[LOAD, i] + g[G_LAG] * lag_time * s[LOAD_DOT, i]
    out[MU] = g[G_MU_PER_LOAD] * load
    out[MU_DOT] = g[G_MU_PER_LOAD] * s[LOAD_DOT, i]
    out[OUT_LOAD] = load
    out[OUT_LOAD_DOT] = s[LOAD_DOT, i]


@jit
def smo_hold(s, base, g, i, implicit, out):
    """Outputs of an axle (of the smo, or of the implicit SMO) that this sample does not
    advance (its state as it is)."""
    smo_estimates(s, g, i, load_lag(s, g, i, implicit), out)
    # the speed the derivative observer integrates (the implicit step has applied v3)
    out[SPEED] = s[Z2, i] if implicit else s[Z2, i] + s[V3, i]
    out[ACCEL] = base[ACCEL_MATCHED, i]
    out[TORQUE_RATE] = out[TORQUE_SURGE] = 0.0
    out[RESIDUAL] = 0.0
    out[CONVERGED] = 1.0 if converged_axle(base, i, g[G_SETTLE]) else 0.0


@jit
def implicit_relay(predicted, h, height):
    """A relay v = height sgn(e) discretised implicitly (backward Euler with the set-valued
    sign, Acary & Brogliato 2010): the v with e' = predicted - h v and v in height Sgn(e'),
    in closed form. If |predicted| <= h height, e' = 0 and v = predicted / h (the sliding
    mode reached within the step: v is the equivalent control); otherwise v = height
    sgn(predicted) and e' keeps its sign. h = 0 gives 0."""
    if h <= 0.0:
        return 0.0
    return min(max(predicted / h, -height), height)


@jit
def smo_implicit_axle(s, base, g, i, theta, torque, dt, out):
    """One sample of axle i of the cascaded SMO with implicit relays (``implicit_relay``): the
    load-torque observer (14)-(16), (24), (29) and the derivative observer (30)-(32), (43),
    (48), (53), each relay solved with its stage's error at the end of the step (backward
    Euler); mu and d(mu)/dt by (9)-(10). Fills out[:8] (``OUT_ROWS``) and out[CONVERGED].

    Heights k1, k2, kappa1..3 are the SMO's (conditions (21), (27), (40), (46), (51)); there is
    no boundary layer. Each stage's error is read from the previous stage's relay, as the
    cascade prescribes: e2 = v1 (24), E2 = v3 (43), E3 = -J_m v4 (48); while every relay is
    inside its set the step is exact (deadbeat) and v2, v5 are the equivalent controls of (29),
    (53) without filtering. Measurement noise goes through them unattenuated, so (29) is read
    through IMPLICIT_LOAD_ORDER (2) first-order lags at W and (53) through three at omega_o:
    the roll-off orders of the smo's own error dynamics (gains rule 1)."""
    k1, k2, kappa1, kappa2, kappa3 = g[G_K1], g[G_K2], g[G_KAPPA1], g[G_KAPPA2], g[G_KAPPA3]
    w, w_load, j = g[G_BANDWIDTH], g[G_LOAD_BANDWIDTH], g[G_INERTIA]
    h = smo_start(s, base, i, theta, torque, dt, True)[1]
    tq = s[TORQUE_PREV, i]
    # (14), (16): x1' = x1 + h (x2 + v1), v1 in k1 Sgn(theta - x1')
    v1 = implicit_relay(theta - s[X1, i] - h * s[X2, i], h, k1)
    s[X1, i] += h * (s[X2, i] + v1)
    # e2 = v1 by (24); (14): x2' = x2 + h (T_m / J + v2), v2 in k2 Sgn(v1 - h (T_m / J + v2))
    v2 = implicit_relay(v1 - h * tq / j, h, k2)
    s[X2, i] += h * (tq / j + v2)
    # (30), (32): z1' = z1 + h (z2 + v3), v3 in kappa1 Sgn(theta - z1')
    residual = theta - s[Z1, i] - h * s[Z2, i]
    v3 = implicit_relay(residual, h, kappa1)
    s[Z1, i] += h * (s[Z2, i] + v3)
    # E2 = v3 by (43); (30): z2' = z2 + h ((T_m - z3) / J + v4), v4 in kappa2 Sgn(E2')
    drive = (tq - s[Z3, i]) / j
    v4 = implicit_relay(v3 - h * drive, h, kappa2)
    s[Z2, i] += h * (drive + v4)
    # E3 = -J v4 by (48); (31): z3' = z3 + h v5, v5 in kappa3 Sgn(E3 - h v5); (53) reads v5
    v5 = implicit_relay(-j * v4, h, kappa3)
    s[Z3, i] += h * v5
    s[V1, i], s[V2, i], s[V3, i], s[V4, i], s[V5, i] = v1, v2, v3, v4, v5
    s[TORQUE_PREV, i] = torque
    a = 1.0 - math.exp(-w_load * h)
    s[LOAD_STAGE, i] += a * (-j * v2 - s[LOAD_STAGE, i])                    # (29)
    s[LOAD, i] += a * (s[LOAD_STAGE, i] - s[LOAD, i])
    b = 1.0 - math.exp(-w * h)
    s[LOAD_DOT_STAGE1, i] += b * (v5 - s[LOAD_DOT_STAGE1, i])               # (53)
    s[LOAD_DOT_STAGE2, i] += b * (s[LOAD_DOT_STAGE1, i] - s[LOAD_DOT_STAGE2, i])
    s[LOAD_DOT, i] += b * (s[LOAD_DOT_STAGE2, i] - s[LOAD_DOT, i])
    lag_time = load_lag(s, g, i, True)
    smo_estimates(s, g, i, lag_time, out)
    out[SPEED] = s[Z2, i]
    out[ACCEL], out[TORQUE_RATE], out[TORQUE_SURGE], converged = flag_signals(
        base, i, torque, h, s[LOAD, i], lag_time, j, w, g[G_SETTLE], g[G_MU_PER_LOAD])
    out[RESIDUAL] = residual
    out[CONVERGED] = 1.0 if converged else 0.0


@jit
def train_accel_bounds(mu_envelope, margin, gravity):
    """Bounds [m/s^2] on the train's acceleration along the direction of the adhesion: the
    train is driven by adhesion forces of about this axle's recent |mu| peak at most, plus
    gradient and drag within ``margin`` (a share of g), so direction * a_t lies in
    [-margin g, (|mu|peak + margin) g]."""
    return -margin * gravity, (mu_envelope + margin) * gravity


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
    mu_rate_thr, accel_thr, dwell = c[C_MU_RATE], c[C_ACCEL], c[C_DWELL]
    steady_clear, reference_tc, blanking = c[C_STEADY_CLEAR], c[C_REFERENCE_TC], c[C_BLANKING]
    relative, envelope_tc, margin = c[C_RELATIVE], c[C_ENVELOPE_TC], c[C_MARGIN]
    direction_thr, settle, noise_factor = c[C_DIRECTION], c[C_SETTLE], c[C_NOISE_FACTOR]
    stall_time, speed_per_motor_speed = c[C_STALL_TIME], c[C_SPEED_PER_MOTOR_SPEED]
    gravity = c[C_GRAVITY]
    accel = speed_per_motor_speed * motor_accel
    # traction (+1) or braking (-1): changes when the motor torque and mu both say so (an
    # estimate that overshoots through zero after a torque cut does not flip it)
    drive = 1.0 if mu >= 0.0 else -1.0
    if f[DIRECTION, i] == 0.0 or (abs(mu) > direction_thr and drive * torque > 0.0):
        f[DIRECTION, i] = drive
    sigma = f[DIRECTION, i]
    f[MU_ENV, i] = max(abs(mu), f[MU_ENV, i] * math.exp(-h / MU_ENVELOPE_DECAY))
    # the train is driven by every axle: the bounds take the largest recent |mu| of them all
    # (the others' as last seen)
    low, high = train_accel_bounds(largest_of_others(f, MU_ENV, i, f[MU_ENV, i]), margin,
                                   gravity)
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
    # after a change of torque ramp (a notch wound back up) the lagging T_L fakes a creep
    # acceleration of about surge_accel_gain x surge, in the direction of the surge: no slip
    # evidence while that could pass for a growing creep (a surge against the adhesion, the
    # torque eased, fakes none; the reference still tracks: the transient is slow)
    ramp_settled = c[C_SURGE_ACCEL] * sigma * torque_surge < acc_thr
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
    f[CLEAR_T, i] = f[CLEAR_T, i] + h if positive and not negative else 0.0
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
        # d(a_t) ~ (W/M) g d|mu| with W/M <= 1, plus slow drift: the reference may rise
        # (along the direction of the adhesion) by the budget g d|mu| accumulates (decaying
        # over MU_ENVELOPE_DECAY) + TRAIN_JERK_DRIFT h, so a wheel that accelerates away
        # while |mu| stalls or falls (a slip) cannot drag it along. It follows a falling
        # acceleration only while the creep is not falling: a wheel decelerating back onto
        # the curve (re-adhesion) does not drag it down.
        step = sigma * (1.0 - math.exp(-h / reference_tc)) * (bounded_accel - f[REFERENCE, i])
        up = f[BUDGET, i] + TRAIN_JERK_DRIFT * h
        if f[STEADY_T, i] >= steady_clear:
            pass    # steady running at a plausible acceleration: the wheel runs with the train
        elif not settled:
            step = 0.0
        elif step > up:
            step = up
        elif step < 0.0 and falling:
            step = 0.0
        f[BUDGET, i] = max(0.0, f[BUDGET, i] - max(step, 0.0))
        f[REFERENCE, i] += sigma * step
    # the train's acceleration grows with every axle's adhesion: by (6), d(a_t)/dt <=
    # g sum_j (W_j / M) d|mu_j|/dt <= g max_j d|mu_j|/dt (sum_j W_j <= M). This axle counts
    # with its rise beyond its noise level (noise is no adhesion: the positive half of it fed
    # the budget, and so the reference, on noisy sensors), the other axles with their clear
    # rise only (beyond their noise thresholds), as last seen.
    f[CLEAR_RISE, i] = max(magnitude_rate - rate_thr, 0.0) if counting else 0.0
    rise = largest_of_others(f, CLEAR_RISE, i, max(magnitude_rate - rate_noise, 0.0))
    f[BUDGET, i] = f[BUDGET, i] * math.exp(-h / MU_ENVELOPE_DECAY) + gravity * rise * h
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


@jit
def smo_run(s, base, g, f, c, over, bound, needed, theta, torque, dt, active, with_flag,
            implicit, out):
    """Cascaded SMO (``implicit``: with implicit relays) and, if ``with_flag``, the peak flag
    on converged axles, over a block of samples: theta, torque, dt, active of shape (m, n);
    out (m, len(OUT_ROWS), n). An axle whose residual diverges (``diverged``: over, bound,
    needed) is reset: not converged, no flag, DIVERGED set on that sample."""
    m, n = theta.shape
    row = np.empty(len(OUT_ROWS))
    for k in range(m):
        for i in range(n):
            if active[k, i] and implicit:
                smo_implicit_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            elif active[k, i]:
                smo_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            else:
                smo_hold(s, base, g, i, implicit, row)
            if with_flag:
                if active[k, i] and row[CONVERGED] == 1.0:
                    peak_axle(f, c, i, row[MU], row[MU_DOT], row[ACCEL], row[TORQUE_RATE],
                              row[TORQUE_SURGE], torque[k, i], dt[k, i])
                row[PEAK] = 1.0 if f[FLAG, i] == 1.0 and row[CONVERGED] == 1.0 else 0.0
            else:
                row[PEAK] = 0.0
            row[DIVERGED] = 0.0
            if active[k, i] and diverged(over, i, row[RESIDUAL], bound, needed):
                reset_start(base, i)
                if with_flag:
                    reset_flag(f, i)
                row[CONVERGED] = row[PEAK] = 0.0
                row[DIVERGED] = 1.0
            for r in range(len(OUT_ROWS)):
                out[k, r, i] = row[r]


@jit
def clean_sample(stamp, last_stamp, last_joint_stamp, position, effort, gap_threshold,
                 max_abs_torque, since):
    """The input gate's usual message (``InputGate._clean``), the joints already matched: a
    later stamp [s] than ``last_stamp``, every axle heard from within ``gap_threshold`` [s]
    (``since`` [s] receives stamp - last_joint_stamp; a joint not yet started is never within),
    finite positions, efforts within ``max_abs_torque`` [N m] (NaN never is)."""
    clean = stamp > last_stamp
    for i in range(len(last_joint_stamp)):
        since[i] = stamp - last_joint_stamp[i]
        if not (since[i] <= gap_threshold and math.isfinite(position[i])
                and abs(effort[i]) <= max_abs_torque):
            clean = False
    return clean


@jit
def watch_axles(base, f, over, residual, active, bound, needed, out):
    """``diverged`` over the active axles of one sample (baselines): resets the diverged axles
    and marks them in the sample's output rows ``out``."""
    for i in range(base.shape[1]):
        out[DIVERGED, i] = 0.0
        if active[i] and diverged(over, i, residual[i], bound, needed):
            reset_start(base, i)
            reset_flag(f, i)
            out[CONVERGED, i] = out[PEAK, i] = 0.0
            out[DIVERGED, i] = 1.0


#: Encoder-step watch rows (``encoder_steps``), one column per axle.
STEP_ROWS = ("seen", "last_theta", "last_step", "step", "nonzero", "off_lattice", "period",
             "periods")
SEEN, LAST_THETA, LAST_STEP, STEP, NONZERO, OFF_LATTICE, PERIOD, PERIODS = range(8)
#: relative tolerance of a second difference being a multiple of the step
LATTICE_TOLERANCE = 1e-3
#: nonzero second differences since the last step change before the step is trusted
STEPS_TRUSTED = 20
#: and, every this many of them, the lattice is checked again (``encoder_steps``'s return)
STEPS_RECHECK = 4096


@jit
def encoder_steps(w, theta, dt, active, start):
    """Learn each axle's encoder step (the angle quantum q [rad]) from a block of measured
    angles, shape (m, n): the smallest nonzero |second difference| of its angles; every other
    nonzero second difference is counted as off the lattice unless it is a multiple of q. Row
    PERIOD: the mean sample interval [s] (of intervals below 3 times it: not over gaps).
    Learns from sample ``start`` on and stops after the first sample at which some axle's step
    changed, was just seen STEPS_TRUSTED times, or is due for a check of its lattice (every
    STEPS_RECHECK): returns (the index after that sample or m, whether one did)."""
    changed = False
    for k in range(start, theta.shape[0]):
        for i in range(theta.shape[1]):
            if not active[k, i]:
                continue
            x = theta[k, i]
            if w[SEEN, i] >= 1.0:
                if dt[k, i] > 0.0 and (w[PERIODS, i] == 0.0 or dt[k, i] < 3.0 * w[PERIOD, i]):
                    w[PERIODS, i] = min(w[PERIODS, i] + 1.0, 1000.0)
                    w[PERIOD, i] += (dt[k, i] - w[PERIOD, i]) / w[PERIODS, i]
                d1 = x - w[LAST_THETA, i]
                if w[SEEN, i] >= 2.0:
                    d2 = abs(d1 - w[LAST_STEP, i])
                    if d2 > 1e-12 * max(1.0, abs(x)):
                        w[NONZERO, i] += 1.0
                        if d2 < (1.0 - LATTICE_TOLERANCE) * w[STEP, i] or w[STEP, i] == 0.0:
                            w[STEP, i] = d2
                            w[NONZERO, i] = 1.0
                            w[OFF_LATTICE, i] = 0.0
                            changed = True
                        else:
                            r = d2 / w[STEP, i]
                            if abs(r - round(r)) > LATTICE_TOLERANCE * r:
                                w[OFF_LATTICE, i] += 1.0
                        if w[NONZERO, i] == STEPS_TRUSTED or \
                                w[NONZERO, i] % STEPS_RECHECK == 0.0:
                            changed = True
                w[LAST_STEP, i] = d1
            w[LAST_THETA, i] = x
            w[SEEN, i] = min(w[SEEN, i] + 1.0, 2.0)
        if changed:
            return k + 1, True
    return theta.shape[0], False


#: Blend of the two observers' mu (``take_matched``): rows; the bands in RMS differences of the
#: low-passed and of the raw difference; the time constants [s] of the low pass and of the RMS;
#: the samples of plain mean before the RMS is clipped
BLEND_ROWS = ("blend_samples", "blend_variance", "blend_lowpass", "blend_lowpass_variance")
BLEND_SAMPLES, BLEND_VARIANCE, BLEND_LOWPASS, BLEND_LOWPASS_VARIANCE = range(4)
BLEND_LOWPASS_BAND = 3.0
BLEND_BAND = 4.0
BLEND_LOWPASS_TIME = 0.08
BLEND_TIME = 1.0
BLEND_YOUNG = 20


@jit
def beyond_band(x, variance, band):
    """0 while |x| is within ``band`` RMS (sqrt(variance)), rising to 1 at twice that."""
    width = band * math.sqrt(variance)
    return 1.0 if width == 0.0 else min(max((abs(x) - width) / width, 0.0), 1.0)


@jit
def mean_square(mean, x, weight, clip):
    """A running mean of x^2 (``weight`` of the new sample), x^2 clipped at 9 times the mean
    if ``clip``, so that a transient barely raises it."""
    square = min(x * x, 9.0 * mean) if clip else x * x
    return mean + weight * (square - mean)


@jit
def take_matched(out, matched, blend, dt, faster):
    """Blend the encoder-matched observer's mu and T_L (rows MU, OUT_LOAD of ``matched``) with
    the outputs ``out`` of the omega_o observer (both (m, len(OUT_ROWS), n); dt (m, n) [s])
    into ``out`` where both have converged. Of the two, the slower (the matched one unless
    ``faster``) is the quieter: the output is it plus w d, d = faster mu - slower mu. w = 0
    while d looks like noise (steady running: the quiet estimate) and rises to 1 (the fast
    one) on a lead of the faster estimate: a lasting one (d low-passed over
    BLEND_LOWPASS_TIME beyond BLEND_LOWPASS_BAND of its RMS) or a sudden one (d beyond
    BLEND_BAND of its RMS: a torque cut), full at twice the band. Each RMS is a running mean
    of the square from the first sample at which the two observers differ (before the
    encoder is learnt they are the same): a plain mean at first, then exponential over
    BLEND_TIME with the square clipped at 9 times the mean after BLEND_YOUNG samples."""
    for k in range(out.shape[0]):
        for i in range(out.shape[2]):
            if matched[k, CONVERGED, i] != 1.0 or out[k, CONVERGED, i] != 1.0:
                continue
            if not faster:               # the matched observer is the quiet one
                for row in (MU, OUT_LOAD):
                    value = out[k, row, i]
                    out[k, row, i] = matched[k, row, i]
                    matched[k, row, i] = value
            d = matched[k, MU, i] - out[k, MU, i]
            if blend[BLEND_SAMPLES, i] == 0.0:
                if d == 0.0:
                    continue             # not parted yet: nothing to blend
                blend[BLEND_LOWPASS, i] = d
            else:
                blend[BLEND_LOWPASS, i] += (1.0 - math.exp(-dt[k, i] / BLEND_LOWPASS_TIME)) * (
                    d - blend[BLEND_LOWPASS, i])
            blend[BLEND_SAMPLES, i] += 1.0
            weight = max(1.0 / blend[BLEND_SAMPLES, i], min(dt[k, i] / BLEND_TIME, 1.0))
            clip = blend[BLEND_SAMPLES, i] > BLEND_YOUNG
            blend[BLEND_VARIANCE, i] = mean_square(blend[BLEND_VARIANCE, i], d, weight, clip)
            blend[BLEND_LOWPASS_VARIANCE, i] = mean_square(
                blend[BLEND_LOWPASS_VARIANCE, i], blend[BLEND_LOWPASS, i], weight, clip)
            w = max(beyond_band(d, blend[BLEND_VARIANCE, i], BLEND_BAND),
                    beyond_band(blend[BLEND_LOWPASS, i], blend[BLEND_LOWPASS_VARIANCE, i],
                                BLEND_LOWPASS_BAND))
            out[k, MU, i] += w * d
            out[k, OUT_LOAD, i] += w * (matched[k, OUT_LOAD, i] - out[k, OUT_LOAD, i])
