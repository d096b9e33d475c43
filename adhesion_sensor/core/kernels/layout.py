"""The kernels' data layout: state rows (one row per variable, one column per axle), gain
and configuration vectors, and the output rows of one sample. Booleans are 0/1."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: ObserverBase state rows: start-up and the peak flag's input signals.
BASE_ROWS = ("started", "primed", "age", "first_theta", "wheel_accel", "accel_matched",
             "torque_filtered", "torque_slow", "torque_slower")
STARTED, PRIMED, AGE, FIRST_THETA, WHEEL_ACCEL, ACCEL_MATCHED, TORQUE_FILTERED, TORQUE_SLOW, \
    TORQUE_SLOWER = range(9)

#: CascadedSMO state rows: (14) x1, x2; (30)-(31) z1, z2, z3; filtered (29), (53); T_m of the
#: previous sample; switching terms v1..v5 of the previous sample; then the shadow (the same
#: rows, SHADOW further on: the observers on a shaft that T_m drives against an equal load;
#: its torque_prev row is not used, the observers' T_m is shared),
#: T_m through the torque path's two lags and the inertia torque's rate through a further lag
#: (gains rule 5, ``smo_axle``).
OBSERVER_ROWS = ("x1", "x2", "z1", "z2", "z3", "load_torque", "load_torque_dot", "torque_prev",
                 "v1", "v2", "v3", "v4", "v5")
SHADOW = len(OBSERVER_ROWS)
SMO_ROWS = (*OBSERVER_ROWS, *(f"shadow_{name}" for name in OBSERVER_ROWS), "torque_path1",
            "torque_path2", "inertia_rate_slow")
X1, X2, Z1, Z2, Z3, LOAD, LOAD_DOT, TORQUE_PREV, V1, V2, V3, V4, V5 = range(SHADOW)
TORQUE_PATH1, TORQUE_PATH2, INERTIA_RATE_SLOW = range(2 * SHADOW, 2 * SHADOW + 3)
#: ImplicitCascadedSMO state rows: SMO_ROWS plus the inner stages of its output filters
#: (``smo_implicit_axle``), then the shadow's (SHADOW_STAGES further on).
STAGE_ROWS = ("load_torque_stage", "load_torque_dot_stage1", "load_torque_dot_stage2")
SHADOW_STAGES = len(STAGE_ROWS)
IMPLICIT_ROWS = (*SMO_ROWS, *STAGE_ROWS, *(f"shadow_{name}" for name in STAGE_ROWS))
LOAD_STAGE, LOAD_DOT_STAGE1, LOAD_DOT_STAGE2 = range(len(SMO_ROWS), len(SMO_ROWS) + 3)
#: first-order lags in cascade that read the implicit SMO's (29) (``smo_implicit_axle``; its
#: DC delay is this many 1/W); (53) is read through three at omega_o
IMPLICIT_LOAD_ORDER = 2

#: Estimators of the kernels (``estimator_run``'s ``kind``), in ``estimator.ESTIMATORS`` order.
ESTIMATOR_KINDS = ("smo", "smo_implicit", "dob", "kalman", "sto", "sto_implicit")
SMO, SMO_IMPLICIT, DOB, KALMAN, STO, STO_IMPLICIT = range(len(ESTIMATOR_KINDS))

#: Gain rows of every estimator kernel, one column per axle (physical parameters may differ
#: between axles), filled by name (``ObserverBase._tune``; an estimator that does not read a
#: name leaves it 0) and read by the index constants below: the SMO's gains, its shared
#: values, then the baselines' own (``baselines``).
GAINS = ("k1", "delta1", "k2", "delta2", "kappa1", "delta3", "kappa2", "delta4", "kappa3",
         "delta5", "filter_bandwidth", "load_filter_bandwidth", "lag_compensation",
         "motor_inertia", "settle_time", "mu_per_load_torque", "sto_gain0", "sto_gain1",
         "sto_gain2", "encoder_variance", "kalman_bandwidth")
G_K1, G_DELTA1, G_K2, G_DELTA2, G_KAPPA1, G_DELTA3, G_KAPPA2, G_DELTA4, G_KAPPA3, G_DELTA5, \
    G_BANDWIDTH, G_LOAD_BANDWIDTH, G_LAG, G_INERTIA, G_SETTLE, G_MU_PER_LOAD, G_STO0, G_STO1, \
    G_STO2, G_ENCODER_VARIANCE, G_KALMAN_BANDWIDTH = range(len(GAINS))

#: Weight transfer rows of every estimator kernel (``run.weight_transfer``), one column per
#: axle: the static axle weight W g [N] and the share c / (1000 W) [1/N] of the total adhesion
#: force by which the axle's normal load changes (``AxleParameters.transfer_share``).
LOAD_ROWS = ("axle_weight", "transfer_share")
L_WEIGHT, L_SHARE = range(len(LOAD_ROWS))

#: DisturbanceObserver state rows: the last angle, the differenced speed, the inner filter
#: stage (T_m + W J_m omega), T_L and its previous value, dT_L/dt.
DOB_ROWS = ("last_theta", "speed", "inner", "load_torque", "load_torque_prev",
            "load_torque_dot")
D_LAST_THETA, D_SPEED, D_INNER, D_LOAD, D_LOAD_PREV, D_LOAD_DOT = range(len(DOB_ROWS))
#: KalmanObserver state rows: x = (theta, omega, T_L, dT_L/dt), its covariance P row-major,
#: T_m of the previous sample.
KALMAN_ROWS = ("theta", "speed", "load_torque", "load_torque_dot",
               *(f"p{r}{c}" for r in range(4) for c in range(4)), "torque_prev")
K_X, K_P, K_TORQUE_PREV = 0, 4, 20
#: SuperTwistingObserver state rows: the differentiator's z0 (angle), z1 (speed), z2
#: (-T_L / J_m), the filtered T_L and dT_L/dt.
STO_ROWS = ("z0", "z1", "z2", "load_torque", "load_torque_dot")
S_Z0, S_Z1, S_Z2, S_LOAD, S_RATE = range(len(STO_ROWS))

#: PeakFlag state rows. ``direction`` is the sign of the adhesion (+1 traction, -1 braking).
#: ``age`` runs from the first converged sample; ``*_slow`` are the slow parts and ``*_noise``
#: the noise levels (mean absolute high-pass part x 1.25) of d|mu|/dt and d|v_s|/dt;
#: ``beyond_high`` / ``beyond_low`` how far quiet running has shown the train's acceleration
#: beyond the bounds (``flag.widen_bounds``), ``quiet_time`` how long it has been quiet,
#: ``accel_lag`` the wheel's acceleration along the adhesion (lagged), ``quiet_accel`` that
#: when the quiet run began; ``rise_budget`` / ``fall_budget`` what the reference may still
#: rise or fall by (``clear_rise`` / ``clear_fall``: each axle's |mu| rate beyond its noise),
#: ``fall_beyond`` how far it has recently fallen beyond its budget.
FLAG_ROWS = ("flag", "started", "reference", "stall_time", "envelope_up", "envelope_down",
             "raise_time", "clear_time", "steady_time", "direction", "age", "rate_slow",
             "rate_noise", "accel_slow", "accel_noise", "mu_envelope", "rise_budget",
             "fall_envelope", "stall_creep", "stall_mu", "excursion", "clear_rise",
             "torque_at_rise", "mu_at_rise", "beyond_high", "beyond_low", "quiet_time",
             "accel_lag", "quiet_accel", "fall_budget", "clear_fall", "fall_beyond")
FLAG, F_STARTED, REFERENCE, STALL_T, ENV_UP, ENV_DOWN, RAISE_T, CLEAR_T, STEADY_T, \
    DIRECTION, F_AGE, RATE_SLOW, RATE_NOISE, ACCEL_SLOW, ACCEL_NOISE, MU_ENV, BUDGET, \
    FALL_ENV, STALL_DV, STALL_DMU, EXCURSION, CLEAR_RISE, TORQUE_AT_RISE, MU_AT_RISE, \
    BEYOND_HIGH, BEYOND_LOW, QUIET_T, ACCEL_LAG, QUIET_ACCEL, FALL_BUDGET, CLEAR_FALL, \
    FALL_BEYOND = range(32)

#: Flag configuration rows, one column per axle (PeakFlagConfig fields plus r / R_g, g, the
#: surge gain and W / train mass per axle).
FLAG_CONFIG = ("mu_rate_threshold", "creep_accel_threshold", "dwell", "steady_clear_time",
               "reference_time_constant", "torque_rate_blanking", "relative_threshold",
               "envelope_time_constant", "train_accel_margin", "direction_threshold",
               "settle_time", "noise_factor", "stall_time", "speed_per_motor_speed", "gravity",
               "surge_accel_gain", "load_share")
C_MU_RATE, C_ACCEL, C_DWELL, C_STEADY_CLEAR, C_REFERENCE_TC, C_BLANKING, C_RELATIVE, \
    C_ENVELOPE_TC, C_MARGIN, C_DIRECTION, C_SETTLE, C_NOISE_FACTOR, C_STALL_TIME, \
    C_SPEED_PER_MOTOR_SPEED, C_GRAVITY, C_SURGE_ACCEL, C_LOAD_SHARE = range(len(FLAG_CONFIG))

#: Output rows of one sample (``Estimate`` fields, then the flag).
OUT_ROWS = ("mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed", "motor_accel",
            "torque_rate", "torque_surge", "residual", "converged", "peak", "diverged")
MU, MU_DOT, OUT_LOAD, OUT_LOAD_DOT, SPEED, ACCEL, TORQUE_RATE, TORQUE_SURGE, RESIDUAL, \
    CONVERGED, PEAK, DIVERGED = range(12)

# start-up phases returned by ``start_axle``
FRESH, SECOND, RUN = 1, 2, 3


def plain(bundle: tuple) -> tuple:
    """A bundle (one of the NamedTuples below, nested or not) as the plain tuple the kernels
    take: numba dispatches a call with named tuples about three times slower (it types them
    field by field on every call), plain tuples of arrays as fast as the arrays themselves.
    The kernels unpack them in the NamedTuple's field order."""
    return tuple(plain(x) if isinstance(x, tuple) else x for x in bundle)


class Observer(NamedTuple):
    """One estimator's arrays as the kernels take them (``ObserverBase.arrays``)."""

    kind: int               # its index in ESTIMATOR_KINDS
    state: np.ndarray       # its own rows (e.g. SMO_ROWS) x axles
    base: np.ndarray        # BASE_ROWS x axles: start-up and the flag's signals
    gains: np.ndarray       # GAINS x axles
    load: np.ndarray        # LOAD_ROWS x axles: the weight transfer


class Flag(NamedTuple):
    """The peak flag's arrays (``PeakFlag.arrays``); ``on`` false: no flag is run."""

    state: np.ndarray       # FLAG_ROWS x axles
    config: np.ndarray      # FLAG_CONFIG x axles
    on: bool


class Watch(NamedTuple):
    """The divergence watch of one estimator (``DivergenceWatch``, ``kernels.diverged``)."""

    over: np.ndarray        # per axle, samples in a row beyond ``bound``
    bound: np.ndarray       # [rad] per axle, the relay boundary layer delta3
    needed: int             # samples in a row that reset an axle (0: off)


class Estimator(NamedTuple):
    """``AdhesionEstimator``'s arrays for one sample (``AdhesionEstimator.kernel_arrays``):
    the flag's observer, flag and watch, the encoder-matched twin and its watch, the encoder-
    step watch (STEP_ROWS x axles) and the blend (BLEND_ROWS x axles)."""

    observer: Observer
    flag: Flag
    watch: Watch
    matched: Observer
    matched_watch: Watch
    steps: np.ndarray
    blend: np.ndarray


class Samples(NamedTuple):
    """A block of inputs (m, n): motor angle [rad], motor torque [N m], dt [s], active."""

    theta: np.ndarray
    torque: np.ndarray
    dt: np.ndarray
    active: np.ndarray


class GateOut(NamedTuple):
    """What the input gate decides per message and axle (``gate.gate_block``), (m, n) but
    ``message_code`` (m,): the unwrapped angle [rad], torque [N m] (0 where the axle does not
    advance), dt [s], whether the axle advances and is re-initialised first, the message's
    flags (``gate.MESSAGE_FLAGS``) and the axle's code (``gate.AXLE_CODES``)."""

    theta: np.ndarray
    torque: np.ndarray
    dt: np.ndarray
    active: np.ndarray
    reset: np.ndarray
    message_code: np.ndarray
    axle_code: np.ndarray

