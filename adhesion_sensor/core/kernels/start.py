"""What every estimator shares (``ObserverBase``): per-axle start-up (the first sample sets
the angle, the second the speed by finite difference), the convergence age, and the signals
the peak flag reads (the motor acceleration delayed like d(mu)/dt, the torque rate and surge)."""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import (
    ACCEL_MATCHED,
    AGE,
    FIRST_THETA,
    FRESH,
    PRIMED,
    RUN,
    SECOND,
    STARTED,
    TORQUE_FILTERED,
    TORQUE_SLOW,
    TORQUE_SLOWER,
    WHEEL_ACCEL,
)


@jit
def reset_start(base, i):
    """Forget axle i's start-up: it restarts at its next sample."""
    base[STARTED, i] = 0.0
    base[PRIMED, i] = 0.0
    base[AGE, i] = 0.0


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
