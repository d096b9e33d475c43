"""The divergence watch: an axle whose residual stays beyond the relay boundary layer is reset."""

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
