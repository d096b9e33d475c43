"""The trivial baseline of the peak flag, for the flag's validation (``flag_validation``): the
sign of d|mu|/dt with hysteresis and a dwell, on an estimator's outputs.

Raised once the estimated d|mu|/dt (``mu_dot`` signed by the direction of ``mu``) has stayed
below -``threshold`` [1/s] for ``dwell`` [s] (and at least DWELL_SAMPLES samples); cleared once
it has stayed above -``threshold`` / 2 as long (|mu| no longer falling); held in between; down,
and its history forgotten, while the estimate is not valid. The direction is the sign of mu
where |mu| reaches DIRECTION_MU, else the last one (none yet: no evidence). It reads |mu|
falling as a slip, which it is past the peak (eq. (7), the creep growing) but also on the
stable branch as the torque is eased: what the rule set (``kernels.peak_axle``) adds is
measured against it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adhesion_sensor.core.kernels.compile import jit_keyed

#: [-] |mu| from which its sign sets the direction (the rule set's direction_threshold)
DIRECTION_MU = 0.02
#: [s] the dwell, as the rule set's ``peak.dwell`` default
DWELL = 0.01
#: fewest samples of a dwell (the rule set's ``kernels.DWELL_SAMPLES``)
DWELL_SAMPLES = 3

jit = jit_keyed([Path(__file__)])


@jit
def _sign_flag(stamp, mu, mu_dot, valid, threshold, dwell, out):
    direction = 0.0
    flag = False
    since = np.nan                  # stamp from which the opposite evidence has held
    count = 0
    for k in range(stamp.size):
        if not valid[k]:
            direction, flag, since, count = 0.0, False, np.nan, 0
            out[k] = False
            continue
        if abs(mu[k]) >= DIRECTION_MU:
            direction = 1.0 if mu[k] > 0.0 else -1.0
        rate = direction * mu_dot[k]
        against = direction != 0.0 and (rate > -0.5 * threshold if flag else rate < -threshold)
        if against:
            if count == 0:
                since = stamp[k]
            count += 1
            if count >= DWELL_SAMPLES and stamp[k] - since >= dwell:
                flag, count = not flag, 0
        else:
            count = 0
        out[k] = flag


def sign_flag(stamp: np.ndarray, mu: np.ndarray, mu_dot: np.ndarray, valid: np.ndarray,
              threshold: float, dwell: float = DWELL) -> np.ndarray:
    """The baseline flag (module docstring) of one axle's samples: stamps [s], estimated mu
    [-] and d(mu)/dt [1/s] (NaN where not estimated) and valid, 1-D; ``threshold`` [1/s].

    Raises:
        ValueError: arrays of different lengths, or a threshold or dwell below 0.
    """
    arrays = [np.ascontiguousarray(a, float) for a in (stamp, mu, mu_dot)]
    valid = np.ascontiguousarray(valid, bool)
    if len({a.size for a in (*arrays, valid)}) != 1:
        raise ValueError("sign_flag: stamp, mu, mu_dot and valid must have one length")
    if not (threshold >= 0.0 and dwell >= 0.0):
        raise ValueError(f"sign_flag: threshold {threshold} and dwell {dwell} must be >= 0")
    out = np.zeros(valid.size, bool)
    _sign_flag(*arrays, valid & np.isfinite(arrays[1]) & np.isfinite(arrays[2]), threshold,
               dwell, out)
    return out
