"""The encoder-step watch: each axle's angle quantum learnt from the measured angles (gains
rule 6)."""

from __future__ import annotations

from adhesion_sensor.core.kernels.compile import jit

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
