"""The divergence watch (an axle whose residual stays beyond the relay boundary layer is reset)
and the ring of samples behind the inertia watch."""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import CONVERGED, RESIDUAL


@jit
def finite_outputs(row):
    """Every estimate of an output ``row`` (``OUT_ROWS`` up to CONVERGED: mu, d(mu)/dt, T_L,
    its rate, speed, acceleration, the torque signals, the residual) is finite."""
    r = 0
    while r < CONVERGED and math.isfinite(row[r]):
        r += 1
    return r == CONVERGED


@jit
def diverged(over, i, row, bound, needed):
    """Divergence watch of axle i on its output ``row`` (``OUT_ROWS``): True when |residual|
    [rad] has stayed beyond ``bound`` (the relay boundary layer delta3) for ``needed`` samples
    in a row (0: that test off), the count then restarting; True at once, whatever ``needed``,
    when an estimate is not finite (``finite_outputs``: an overflow or a division by zero inside
    the estimator, ``compile``'s error model), from which its state cannot recover by
    itself."""
    if not finite_outputs(row):
        over[i] = 0.0
        return True
    over[i] = over[i] + 1.0 if abs(row[RESIDUAL]) > bound else 0.0
    if needed > 0 and over[i] >= needed:
        over[i] = 0.0
        return True
    return False


@jit
def ring_put(times, ring, count, stamp, theta, torque, taken):
    """One sample into the ring of the inertia watch (``parameter_watch.InertiaWatch``): the stamp
    [s] into times[head], every axle's angle [rad], torque [N m] and whether the gate took it
    (nonzero: taken) into ring[head] (rows 0, 1, 2); count = [head, size] advances."""
    head = count[0]
    times[head] = stamp
    for i in range(theta.size):
        ring[head, 0, i] = theta[i]
        ring[head, 1, i] = torque[i]
        ring[head, 2, i] = 1.0 if taken[i] else 0.0
    count[0] = (head + 1) % times.size
    count[1] = min(count[1] + 1, times.size)
