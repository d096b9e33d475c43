"""The divergence watch (an axle whose residual stays beyond the relay boundary layer is reset)
and the ring of samples behind the inertia watch."""

from __future__ import annotations

from adhesion_sensor.core.kernels.compile import jit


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
