"""The baseline estimators' per-sample steps (``core.baselines`` describes each), on the SMO's
interface: the shared start-up (``start_axle``), the flag's signals (``flag_signals``, no lag
compensation) and the output rows ``OUT_ROWS``. The state of each is a 2-D array, rows
``DOB_ROWS``, ``KALMAN_ROWS`` or ``STO_ROWS``; the gains come in the vector ``GAINS``."""

from __future__ import annotations

import math

import numpy as np

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import (
    ACCEL,
    ACCEL_MATCHED,
    CONVERGED,
    D_INNER,
    D_LAST_THETA,
    D_LOAD,
    D_LOAD_DOT,
    D_LOAD_PREV,
    D_SPEED,
    DOB,
    FRESH,
    G_BANDWIDTH,
    G_ENCODER_VARIANCE,
    G_INERTIA,
    G_KALMAN_BANDWIDTH,
    G_LOAD_BANDWIDTH,
    G_MU_PER_LOAD,
    G_SETTLE,
    G_STO0,
    G_STO1,
    G_STO2,
    K_P,
    K_TORQUE_PREV,
    K_X,
    KALMAN,
    MU,
    MU_DOT,
    OUT_LOAD,
    OUT_LOAD_DOT,
    RESIDUAL,
    RUN,
    S_LOAD,
    S_RATE,
    S_Z0,
    S_Z1,
    S_Z2,
    SECOND,
    SPEED,
    STO,
    TORQUE_RATE,
    TORQUE_SURGE,
)
from adhesion_sensor.core.kernels.start import converged_axle, flag_signals, start_axle

#: Newton steps of ``implicit_root`` (the implicit super-twisting observer's relay)
NEWTON_STEPS = 8


@jit
def baseline_out(base, g, i, torque, h, load, load_dot, speed, residual, advanced, out):
    """Output rows of axle i of a baseline: T_L [N m], dT_L/dt [N m/s], mu (9), d(mu)/dt (10),
    the speed [rad/s], the residual [rad] and, if ``advanced`` (by h [s] with torque [N m]),
    the flag's signals from T_L (``flag_signals``), else those held."""
    k = g[G_MU_PER_LOAD, i]
    out[MU] = k * load
    out[MU_DOT] = k * load_dot
    out[OUT_LOAD] = load
    out[OUT_LOAD_DOT] = load_dot
    out[SPEED] = speed
    out[RESIDUAL] = residual
    if advanced:
        out[ACCEL], out[TORQUE_RATE], out[TORQUE_SURGE], converged = flag_signals(
            base, i, torque, h, load, 0.0, g[G_INERTIA, i], g[G_BANDWIDTH, i], g[G_SETTLE, i], k)
    else:
        out[ACCEL] = base[ACCEL_MATCHED, i]
        out[TORQUE_RATE] = out[TORQUE_SURGE] = 0.0
        converged = converged_axle(base, i, g[G_SETTLE, i])
    out[CONVERGED] = 1.0 if converged else 0.0


@jit
def dob_axle(s, base, g, i, theta, torque, dt, out):
    """One sample of axle i of the reduced-order disturbance observer, eq. (13): the speed by
    differencing the angle, T_L = W/(s+W) (T_m - J_m s omega) (the filter on T_m + W J_m
    omega, W J_m omega subtracted) through a second stage at W, dT_L/dt by differencing T_L
    through a first-order filter at omega_o (exact discretisation per dt)."""
    w, j = g[G_LOAD_BANDWIDTH, i], g[G_INERTIA, i]
    phase, speed = start_axle(base, i, theta, torque, dt)
    if phase == FRESH:              # every row, so that a reset also clears a NaN
        s[D_LAST_THETA, i] = theta
        s[D_LOAD, i] = s[D_LOAD_PREV, i] = s[D_INNER, i] = torque
        s[D_LOAD_DOT, i] = s[D_SPEED, i] = 0.0
    elif phase == SECOND:
        s[D_SPEED, i] = speed
        s[D_LAST_THETA, i] = theta
        s[D_INNER, i] = torque + w * j * speed
    run = phase == RUN
    h = dt if run else 0.0
    speed = (theta - s[D_LAST_THETA, i]) / dt if run else s[D_SPEED, i]
    s[D_LAST_THETA, i], s[D_SPEED, i] = theta, speed
    a = 1.0 - math.exp(-w * h)
    s[D_INNER, i] += a * (torque + w * j * speed - s[D_INNER, i])
    raw = s[D_INNER, i] - w * j * speed
    if run:
        s[D_LOAD_PREV, i] = s[D_LOAD, i]
    s[D_LOAD, i] += a * (raw - s[D_LOAD, i])
    rate = (s[D_LOAD, i] - s[D_LOAD_PREV, i]) / dt if run else 0.0
    s[D_LOAD_DOT, i] += (1.0 - math.exp(-g[G_BANDWIDTH, i] * h)) * (rate - s[D_LOAD_DOT, i])
    baseline_out(base, g, i, torque, h, s[D_LOAD, i], s[D_LOAD_DOT, i], speed, 0.0, True, out)


@jit
def kalman_axle(s, base, g, i, theta, torque, dt, work, out):
    """One sample of axle i of the Kalman filter on x = (theta, omega, T_L, dT_L/dt) with the
    measurement theta: the motor equation (3) with an integrated random-walk load, discretised
    exactly for this dt (the chain of integrators is nilpotent: F = I + A dt + A^2 dt^2/2 +
    A^3 dt^3/6; Q = q int_0^dt f f^T, f(t) = (-t^3/(6 J_m), -t^2/(2 J_m), t, 1) the response
    to the jerk noise, q = J_m^2 r dt w_c^8: a bandwidth of about 2 w_c), then the update
    with the variance r of a 16-bit encoder's quantisation. ``work``: (3, 4, 4) scratch."""
    r, j = g[G_ENCODER_VARIANCE, i], g[G_INERTIA, i]
    phase, speed = start_axle(base, i, theta, torque, dt)
    x, p = K_X, K_P
    if phase == FRESH:
        s[x, i], s[x + 1, i], s[x + 2, i], s[x + 3, i] = theta, 0.0, torque, 0.0
    elif phase == SECOND:
        s[x, i], s[x + 1, i] = theta, speed
        k = g[G_MU_PER_LOAD, i]
        for n in range(16):
            s[p + n, i] = 0.0
        s[p, i], s[p + 5, i] = r, 10.0
        s[p + 10, i], s[p + 15, i] = (0.1 / k) ** 2, (1.0 / k) ** 2
    elif phase == RUN:
        f, fp, cov = work[0], work[1], work[2]
        f[:, :] = 0.0
        for d in range(4):
            f[d, d] = 1.0
        f[0, 1] = f[2, 3] = dt
        f[0, 2] = f[1, 3] = -dt * dt / (2.0 * j)
        f[0, 3] = -dt ** 3 / (6.0 * j)
        f[1, 2] = -dt / j
        b0, b1 = dt * dt / (2.0 * j), dt / j
        q = j * j * r * dt * g[G_KALMAN_BANDWIDTH, i] ** 8
        # q int_0^dt f f^T, upper triangle (row <= col)
        q_d = ((dt ** 7 / (252.0 * j * j), dt ** 6 / (72.0 * j * j), -dt ** 5 / (30.0 * j),
                -dt ** 4 / (24.0 * j)),
               (0.0, dt ** 5 / (20.0 * j * j), -dt ** 4 / (8.0 * j), -dt ** 3 / (6.0 * j)),
               (0.0, 0.0, dt ** 3 / 3.0, dt * dt / 2.0),
               (0.0, 0.0, 0.0, dt))
        tq = s[K_TORQUE_PREV, i]
        prior = (s[x, i] + f[0, 1] * s[x + 1, i] + f[0, 2] * s[x + 2, i]
                 + f[0, 3] * s[x + 3, i] + b0 * tq,
                 s[x + 1, i] + f[1, 2] * s[x + 2, i] + f[1, 3] * s[x + 3, i] + b1 * tq,
                 s[x + 2, i] + f[2, 3] * s[x + 3, i],
                 s[x + 3, i])
        for row in range(4):
            for col in range(4):
                fp[row, col] = (f[row, 0] * s[p + col, i] + f[row, 1] * s[p + 4 + col, i]
                                + f[row, 2] * s[p + 8 + col, i] + f[row, 3] * s[p + 12 + col, i])
        for row in range(4):
            for col in range(4):
                cov[row, col] = (fp[row, 0] * f[col, 0] + fp[row, 1] * f[col, 1]
                                 + fp[row, 2] * f[col, 2] + fp[row, 3] * f[col, 3]
                                 + q * q_d[min(row, col)][max(row, col)])
        innovation = theta - prior[0]
        variance = cov[0, 0] + r
        for row in range(4):
            gain = cov[row, 0] / variance
            s[x + row, i] = prior[row] + gain * innovation
            for col in range(4):
                s[p + 4 * row + col, i] = cov[row, col] - gain * cov[0, col]
    s[K_TORQUE_PREV, i] = torque
    h = dt if phase == RUN else 0.0
    baseline_out(base, g, i, torque, h, s[x + 2, i], s[x + 3, i], s[x + 1, i],
                 theta - s[x, i], True, out)


@jit
def implicit_root(target, c2, c1, c0):
    """The s >= 0 with s^3 + c2 s^2 + c1 s + c0 = target (coefficients >= 0), 0 where
    target <= c0 (the relay's set-valued region). With r = target - c0, each of r^(1/3),
    (r / c2)^(1/2) and r / c1 bounds the root from above; the cubic is increasing and convex
    on s >= 0, so Newton from the least bound descends monotonically onto the root
    (NEWTON_STEPS steps)."""
    r = target - c0
    if not r > 0.0:
        return 0.0
    s = np.cbrt(r)
    if c2 > 0.0:
        s = min(s, math.sqrt(r / c2))
    if c1 > 0.0:
        s = min(s, r / c1)
    for _ in range(NEWTON_STEPS):
        f = ((s + c2) * s + c1) * s - r
        slope = (3.0 * s + 2.0 * c2) * s + c1
        s = max(s - f / slope, 0.0) if slope > 0.0 else 0.0
    return s


@jit
def sto_axle(s, base, g, i, theta, torque, dt, implicit, out):
    """One sample of axle i of the third-order super-twisting (Levant differentiator) observer
    of the motor equation (3): z0' = z1 + v0, z1' = T_m/J_m + z2 + v1, z2' = v2 with
    v_k = a_k |e|^((2-k)/3) sgn(e), e = theta - z0 (explicit Euler); ``implicit``: the relays
    solved at the end of the step (backward Euler with the set-valued sign: with p the error
    the step would have uncorrected, e' + h v0(e') + h^2 v1(e') + h^3 v2(e') = p, so
    |e'|^(1/3) is the root of ``implicit_root``; inside the set e' = 0, v2 = p / h^3). T_L =
    -J_m z2 and dT_L/dt = -J_m v2 through the SMO's filters at W and omega_o."""
    j = g[G_INERTIA, i]
    a0, a1, a2 = g[G_STO0, i], g[G_STO1, i], g[G_STO2, i]
    phase, speed = start_axle(base, i, theta, torque, dt)
    if phase == FRESH:
        s[S_Z0, i], s[S_Z1, i], s[S_Z2, i] = theta, 0.0, -torque / j
        s[S_LOAD, i], s[S_RATE, i] = torque, 0.0
    elif phase == SECOND:
        s[S_Z0, i], s[S_Z1, i] = theta, speed
    h = dt if phase == RUN else 0.0
    if implicit:
        p = theta - s[S_Z0, i] - h * s[S_Z1, i] - h * h * (torque / j + s[S_Z2, i])
        root = implicit_root(abs(p), h * a0, h * h * a1, h ** 3 * a2)
        sign = np.sign(p)
        e = sign * root ** 3
        v0, v1 = a0 * root * root * sign, a1 * root * sign
        inside = root == 0.0    # in the relay's set: the equivalent control
        v2 = (p / h ** 3 if h > 0.0 else 0.0) if inside else a2 * sign
        s[S_Z2, i] += h * v2
        s[S_Z1, i] += h * (torque / j + s[S_Z2, i] + v1)
        s[S_Z0, i] += h * (s[S_Z1, i] + v0)
    else:
        e = theta - s[S_Z0, i]
        sign = np.sign(e)
        v0 = a0 * abs(e) ** (2.0 / 3.0) * sign
        v1 = a1 * abs(e) ** (1.0 / 3.0) * sign
        v2 = a2 * sign
        s[S_Z0, i] += h * (s[S_Z1, i] + v0)
        s[S_Z1, i] += h * (torque / j + s[S_Z2, i] + v1)
        s[S_Z2, i] += h * v2
    s[S_LOAD, i] += (1.0 - math.exp(-g[G_LOAD_BANDWIDTH, i] * h)) * (
        -j * s[S_Z2, i] - s[S_LOAD, i])
    s[S_RATE, i] += (1.0 - math.exp(-g[G_BANDWIDTH, i] * h)) * (-j * v2 - s[S_RATE, i])
    baseline_out(base, g, i, torque, h, s[S_LOAD, i], s[S_RATE, i], s[S_Z1, i], e, True, out)


@jit
def baseline_hold(kind, s, base, g, i, out):
    """Outputs of axle i of a baseline that this sample does not advance (its state as it
    is; the residual 0)."""
    if kind == DOB:
        load, load_dot, speed = s[D_LOAD, i], s[D_LOAD_DOT, i], s[D_SPEED, i]
    elif kind == KALMAN:
        load, load_dot, speed = s[K_X + 2, i], s[K_X + 3, i], s[K_X + 1, i]
    else:
        load, load_dot, speed = s[S_LOAD, i], s[S_RATE, i], s[S_Z1, i]
    baseline_out(base, g, i, 0.0, 0.0, load, load_dot, speed, 0.0, False, out)


@jit
def baseline_axle(kind, s, base, g, i, theta, torque, dt, work, out):
    """One sample of axle i of the baseline ``kind`` (DOB, KALMAN, STO or STO_IMPLICIT);
    ``work``: scratch for ``kalman_axle``."""
    if kind == DOB:
        dob_axle(s, base, g, i, theta, torque, dt, out)
    elif kind == KALMAN:
        kalman_axle(s, base, g, i, theta, torque, dt, work, out)
    else:
        sto_axle(s, base, g, i, theta, torque, dt, kind != STO, out)
