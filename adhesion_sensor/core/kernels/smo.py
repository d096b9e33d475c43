"""The cascaded sliding-mode observer's per-sample step (paper §3), explicit and with implicit
relays: load-torque observer (14)-(16), (24), (29), derivative observer (30)-(32), (43),
(48), (53), mu and d(mu)/dt by (9)-(10)."""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import (
    ACCEL,
    ACCEL_MATCHED,
    CONVERGED,
    FRESH,
    G_BANDWIDTH,
    G_DELTA1,
    G_DELTA2,
    G_DELTA3,
    G_DELTA4,
    G_DELTA5,
    G_INERTIA,
    G_K1,
    G_K2,
    G_KAPPA1,
    G_KAPPA2,
    G_KAPPA3,
    G_LAG,
    G_LOAD_BANDWIDTH,
    G_MU_PER_LOAD,
    G_SETTLE,
    IMPLICIT_LOAD_ORDER,
    INERTIA_RATE_SLOW,
    LOAD,
    LOAD_DOT,
    LOAD_DOT_STAGE1,
    LOAD_DOT_STAGE2,
    LOAD_STAGE,
    MU,
    MU_DOT,
    OUT_LOAD,
    OUT_LOAD_DOT,
    RESIDUAL,
    RUN,
    SECOND,
    SHADOW,
    SHADOW_STAGES,
    SPEED,
    TORQUE_PATH1,
    TORQUE_PATH2,
    TORQUE_PREV,
    TORQUE_RATE,
    TORQUE_SURGE,
    V1,
    V2,
    V3,
    V4,
    V5,
    X1,
    X2,
    Z1,
    Z2,
    Z3,
)
from adhesion_sensor.core.kernels.start import converged_axle, flag_signals, start_axle

#: bandwidth of each of the torque path's two lags (gains rule 5) in W, the load-torque
#: observer's bandwidth
TORQUE_PATH_FACTOR = 1.0
#: time constant of the inertia lead's step test (``slow_inertia_rate``) in DC group delays of
#: (29)
INERTIA_TEST_LAGS = 30.0
#: the share of T_m's rate from which T_L counts as following T_m fully (``follow_share``)
FOLLOW_FULL = 0.5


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
def smo_start(s, base, i, theta, torque, dt, implicit):
    """Start-up of axle i of either SMO (``start_axle``): the first sample sets the angle
    estimates and the load torque to T_m (no acceleration), the filters from there (the
    ``implicit`` SMO's inner filter stages too); the second the speed. Returns (phase, h),
    h the step to advance by (0 until the axle runs)."""
    phase, speed = start_axle(base, i, theta, torque, dt)
    if phase == FRESH:
        for o, angle in ((0, theta), (SHADOW, 0.0)):       # the observers and their shadow
            s[X1 + o, i] = s[Z1 + o, i] = angle
            s[X2 + o, i] = s[Z2 + o, i] = s[LOAD_DOT + o, i] = 0.0
            s[Z3 + o, i] = s[LOAD + o, i] = torque
            for v in range(V1, V5 + 1):
                s[v + o, i] = 0.0
        s[TORQUE_PATH1, i] = s[TORQUE_PATH2, i] = torque
        s[INERTIA_RATE_SLOW, i] = 0.0
        if implicit:
            for o in (0, SHADOW_STAGES):
                s[LOAD_STAGE + o, i] = torque
                s[LOAD_DOT_STAGE1 + o, i] = s[LOAD_DOT_STAGE2 + o, i] = 0.0
        s[TORQUE_PREV, i] = torque
    elif phase == SECOND:
        s[X1, i] = s[Z1, i] = theta
        s[X2, i] = s[Z2, i] = speed
        s[TORQUE_PREV, i] = torque
    return phase, (dt if phase == RUN else 0.0)


@jit
def observers(s, g, i, o, theta, tq, h, a, b):
    """Predict and correct the load-torque observer (14)-(16), (24), (29) and the derivative
    observer (30)-(32), (43), (48), (53) of axle i in rows offset by o (0, or SHADOW for the
    shadow) with the angle theta and the previous sample's torque tq over h; a, b the gains
    of (29)'s and (53)'s filters over h (``filter_gains``). Returns the residual E1 (33)."""
    k1, d1, k2, d2 = g[G_K1, i], g[G_DELTA1, i], g[G_K2, i], g[G_DELTA2, i]
    kappa1, d3, kappa2, d4 = g[G_KAPPA1, i], g[G_DELTA3, i], g[G_KAPPA2, i], g[G_DELTA4, i]
    kappa3, d5, j = g[G_KAPPA3, i], g[G_DELTA5, i], g[G_INERTIA, i]
    # Predict from the previous sample to this one with the previous torque and switching
    # terms: observers (14) and (30)-(31), forward Euler.
    s[X1 + o, i] += h * (s[X2 + o, i] + s[V1 + o, i])                  # (14)
    s[X2 + o, i] += h * (tq / j + s[V2 + o, i])                         # (14)
    s[Z1 + o, i] += h * (s[Z2 + o, i] + s[V3 + o, i])                  # (30)
    s[Z2 + o, i] += h * ((tq - s[Z3 + o, i]) / j + s[V4 + o, i])        # (30)
    s[Z3 + o, i] += h * s[V5 + o, i]                                     # (31)
    # Correct with this sample's angle.
    # Load-torque observer: e1 (17), v1 (16), e2 by (24), v2 (16), T_L by (29).
    v1 = relay(theta - s[X1 + o, i], k1, d1)
    v2 = relay(v1, k2, d2)
    # Derivative observer: E1 (33), v3 (32), E2 by (43), v4, E3 by (48), v5, dT_L/dt (53).
    residual = theta - s[Z1 + o, i]
    v3 = relay(residual, kappa1, d3)
    v4 = relay(v3, kappa2, d4)
    v5 = relay(-j * v4, kappa3, d5)
    s[V1 + o, i], s[V2 + o, i], s[V3 + o, i], s[V4 + o, i], s[V5 + o, i] = v1, v2, v3, v4, v5
    # Equivalent controls through first-order filters (exact discretisation per dt).
    s[LOAD + o, i] += a * (-j * v2 - s[LOAD + o, i])
    s[LOAD_DOT + o, i] += b * (v5 - s[LOAD_DOT + o, i])
    return residual


@jit
def filter_gains(g, i, h):
    """Gains over h [s] of the first-order filters at W ((29)) and at omega_o ((53)), exact
    discretisation: computed once per step for the observers and their shadow."""
    return 1.0 - math.exp(-g[G_LOAD_BANDWIDTH, i] * h), 1.0 - math.exp(-g[G_BANDWIDTH, i] * h)


@jit
def smo_axle(s, base, g, i, theta, torque, dt, out):
    """One sample of axle i of the cascaded SMO: load-torque observer (14)-(16), (24), (29),
    derivative observer (30)-(32), (43), (48), (53) and their shadow (gains rule 5: the same
    observers on a shaft that T_m drives against an equal load, so its angle stays 0 and they
    read T_m and its rate), mu and d(mu)/dt by (9)-(10); fills out[:8] (``OUT_ROWS``) and
    out[CONVERGED]."""
    phase, h = smo_start(s, base, i, theta, torque, dt, False)
    tq = s[TORQUE_PREV, i]
    a, b = filter_gains(g, i, h)
    residual = observers(s, g, i, 0, theta, tq, h, a, b)
    observers(s, g, i, SHADOW, 0.0, tq, h, a, b)
    s[TORQUE_PREV, i] = torque
    smo_outputs(s, base, g, i, tq, torque, h, residual, False, out)
    out[SPEED] = s[Z2, i] + (s[V3, i] if phase == RUN else 0.0)


@jit
def smo_outputs(s, base, g, i, tq, torque, h, residual, implicit, out):
    """Advance the torque path with the previous sample's torque tq and the inertia rate
    (gains rule 5), and fill out with the estimates and the flag signals of axle i (this
    sample's torque ``torque``) after a step of either SMO."""
    torque_path(s, i, tq, g[G_LOAD_BANDWIDTH, i], h)
    lag_time = load_lag(s, g, i, implicit)
    slow_inertia_rate(s, i, lag_time, h)
    smo_estimates(s, g, i, lag_time, out)
    out[ACCEL], out[TORQUE_RATE], out[TORQUE_SURGE], converged = flag_signals(
        base, i, torque, h, s[LOAD, i], lag_time, g[G_INERTIA, i], g[G_BANDWIDTH, i],
        g[G_SETTLE, i], g[G_MU_PER_LOAD, i])
    out[RESIDUAL] = residual
    out[CONVERGED] = 1.0 if converged else 0.0


@jit
def load_lag(s, g, i, implicit):
    """DC group delay [s] of axle i's filtered equivalent control (29) (gains rule 5): at the
    operating point v1 for the smo; IMPLICIT_LOAD_ORDER / W, its filter's, for the implicit
    SMO."""
    if implicit:
        return IMPLICIT_LOAD_ORDER / g[G_LOAD_BANDWIDTH, i]
    return lag(s[V1, i], g[G_K2, i], g[G_DELTA2, i], g[G_LOAD_BANDWIDTH, i])


@jit
def torque_path(s, i, torque, w_load, h):
    """Advance axle i's measured T_m through the torque path (two first-order lags at
    TORQUE_PATH_FACTOR x W, exact per step, gains rule 5) by h [s]."""
    c = 1.0 - math.exp(-TORQUE_PATH_FACTOR * w_load * h)
    s[TORQUE_PATH1, i] += c * (torque - s[TORQUE_PATH1, i])
    s[TORQUE_PATH2, i] += c * (s[TORQUE_PATH1, i] - s[TORQUE_PATH2, i])


@jit
def inertia_rate(s, i):
    """The rate of axle i's load torque that is not T_m's, -d(J_m d(omega)/dt)/dt: dT_L/dt (53)
    minus the shadow's (T_m's rate through the same observer)."""
    return s[LOAD_DOT, i] - s[LOAD_DOT + SHADOW, i]


@jit
def lead_rate(rate, slow):
    """The share of a rate that a lead may use: ``rate`` where it holds steady against
    ``slow`` (its value through a further lag: a ramp), falling to 0 where it moves (the pulse
    a step leaves): sgn(rate) max(|rate| - |rate - slow|, 0)."""
    if rate * slow <= 0.0:
        return 0.0
    share = abs(rate) - abs(rate - slow)
    return math.copysign(share, rate) if share > 0.0 else 0.0


@jit
def slow_inertia_rate(s, i, lag_time, h):
    """Advance axle i's inertia rate through the lead's step test, a lag of INERTIA_TEST_LAGS
    x ``lag_time``, by h [s] (gains rule 5)."""
    s[INERTIA_RATE_SLOW, i] += (1.0 - math.exp(-h / (INERTIA_TEST_LAGS * lag_time))) * (
        inertia_rate(s, i) - s[INERTIA_RATE_SLOW, i])


@jit
def follow_share(s, i):
    """How far axle i's T_L follows T_m (gains rule 5): |dT_L/dt (53)| over FOLLOW_FULL x
    |the shadow's (53)| (T_m's rate through the same observer), at most 1; 1 while T_m holds
    still. On the stable branch T_L follows T_m within a few milliseconds (1); past the peak
    T_L is the curve's and a move of T_m goes into the inertia torque (near 0), where the
    torque path's and the observer's step responses would leave their difference in T_L."""
    rate = s[LOAD_DOT + SHADOW, i]
    if rate == 0.0:
        return 1.0
    return min(abs(s[LOAD_DOT, i] / (FOLLOW_FULL * rate)), 1.0)


@jit
def smo_estimates(s, g, i, lag_time, out):
    """T_L, dT_L/dt, mu (9) and d(mu)/dt (10) of axle i from its state into out. Rule 5 of
    gains: T_L is the filtered equivalent control (29) with its lag on T_m replaced by the
    torque path's ((29) + lag_compensation x (T_m through the torque path - the shadow's
    (29), which is T_m through the load-torque observer)) and its lag on the inertia torque
    led by ``lag_time`` times the steady part of that torque's rate; both corrections scaled
    by the share of T_m's moves that T_L follows (``follow_share``)."""
    lead = lag_time * lead_rate(inertia_rate(s, i), s[INERTIA_RATE_SLOW, i])
    path = s[TORQUE_PATH2, i] - s[LOAD + SHADOW, i]
    load = s[LOAD, i] + g[G_LAG, i] * follow_share(s, i) * (path + lead)
    out[MU] = g[G_MU_PER_LOAD, i] * load
    out[MU_DOT] = g[G_MU_PER_LOAD, i] * s[LOAD_DOT, i]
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
    out[CONVERGED] = 1.0 if converged_axle(base, i, g[G_SETTLE, i]) else 0.0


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
    h = smo_start(s, base, i, theta, torque, dt, True)[1]
    tq = s[TORQUE_PREV, i]
    a, b = filter_gains(g, i, h)
    residual = implicit_observers(s, g, i, 0, 0, theta, tq, h, a, b)
    implicit_observers(s, g, i, SHADOW, SHADOW_STAGES, 0.0, tq, h, a, b)
    s[TORQUE_PREV, i] = torque
    smo_outputs(s, base, g, i, tq, torque, h, residual, True, out)
    out[SPEED] = s[Z2, i]


@jit
def implicit_observers(s, g, i, o, so, theta, tq, h, a, b):
    """``observers`` with implicit relays (``smo_implicit_axle``): rows offset by o, filter
    stages by so (0, 0 or SHADOW, SHADOW_STAGES for the shadow); returns the residual."""
    k1, k2, kappa1 = g[G_K1, i], g[G_K2, i], g[G_KAPPA1, i]
    kappa2, kappa3, j = g[G_KAPPA2, i], g[G_KAPPA3, i], g[G_INERTIA, i]
    # (14), (16): x1' = x1 + h (x2 + v1), v1 in k1 Sgn(theta - x1')
    v1 = implicit_relay(theta - s[X1 + o, i] - h * s[X2 + o, i], h, k1)
    s[X1 + o, i] += h * (s[X2 + o, i] + v1)
    # e2 = v1 by (24); (14): x2' = x2 + h (T_m / J + v2), v2 in k2 Sgn(v1 - h (T_m / J + v2))
    v2 = implicit_relay(v1 - h * tq / j, h, k2)
    s[X2 + o, i] += h * (tq / j + v2)
    # (30), (32): z1' = z1 + h (z2 + v3), v3 in kappa1 Sgn(theta - z1')
    residual = theta - s[Z1 + o, i] - h * s[Z2 + o, i]
    v3 = implicit_relay(residual, h, kappa1)
    s[Z1 + o, i] += h * (s[Z2 + o, i] + v3)
    # E2 = v3 by (43); (30): z2' = z2 + h ((T_m - z3) / J + v4), v4 in kappa2 Sgn(E2')
    drive = (tq - s[Z3 + o, i]) / j
    v4 = implicit_relay(v3 - h * drive, h, kappa2)
    s[Z2 + o, i] += h * (drive + v4)
    # E3 = -J v4 by (48); (31): z3' = z3 + h v5, v5 in kappa3 Sgn(E3 - h v5); (53) reads v5
    v5 = implicit_relay(-j * v4, h, kappa3)
    s[Z3 + o, i] += h * v5
    s[V1 + o, i], s[V2 + o, i], s[V3 + o, i], s[V4 + o, i], s[V5 + o, i] = v1, v2, v3, v4, v5
    s[LOAD_STAGE + so, i] += a * (-j * v2 - s[LOAD_STAGE + so, i])                  # (29)
    s[LOAD + o, i] += a * (s[LOAD_STAGE + so, i] - s[LOAD + o, i])
    s[LOAD_DOT_STAGE1 + so, i] += b * (v5 - s[LOAD_DOT_STAGE1 + so, i])             # (53)
    s[LOAD_DOT_STAGE2 + so, i] += b * (s[LOAD_DOT_STAGE1 + so, i]
                                       - s[LOAD_DOT_STAGE2 + so, i])
    s[LOAD_DOT + o, i] += b * (s[LOAD_DOT_STAGE2 + so, i] - s[LOAD_DOT + o, i])
    return residual
