"""The input gate's per-sample decisions over a block of messages of one layout, compiled.

``gate_block`` decides for every message and axle what ``InputGate.process`` decides one
message at a time (bad or repeated stamps, out-of-order messages, time resets, gaps, NaN and
implausible efforts, angle unwrapping), with the same arithmetic, so a recording with faults
or a wrapped encoder costs what a clean one costs. It returns reason codes instead of counting:
the gate turns them into its counts (``InputGate.process_block``).
"""

from __future__ import annotations

import math

import numpy as np

from adhesion_sensor.core.kernels.compile import jit

#: Message flags (bits of one code per message): the message-level reasons counted for it, a
#: dropped message's or ``time_reset`` (which is still estimated, unless no joint is usable).
MESSAGE_FLAGS = {"bad_stamp": 1, "duplicate_stamp": 2, "out_of_order": 4, "time_reset": 8,
                 "no_valid_joint": 16}
BAD_STAMP, DUPLICATE_STAMP, OUT_OF_ORDER, TIME_RESET, NO_VALID_JOINT = MESSAGE_FLAGS.values()
#: Flags of a message that is not estimated.
DROPPED = BAD_STAMP | DUPLICATE_STAMP | OUT_OF_ORDER | NO_VALID_JOINT
#: Axle codes (one per message and axle): the joint-level reason; 0: nothing to count.
AXLE_CODES = ("", "non_finite", "implausible_torque", "gap")
NON_FINITE, IMPLAUSIBLE, GAP = range(1, 4)
#: Gate state rows (``InputGate.state``): per axle, the last stamp heard [s] (-inf: not yet
#: or since a time reset), the last raw angle and the unwrapped angle [rad].
LAST_JOINT_STAMP, LAST_RAW, UNWRAPPED = range(3)


#: The gate's settings vector (``InputGate.kernel_config``): gap and time-reset thresholds
#: [s], max_abs_torque [N m], unwrap_period [rad], nominal period [s].
GATE_CONFIG = ("gap_threshold", "time_reset_threshold", "max_abs_torque", "unwrap_period",
               "nominal_period")


@jit
def gate_block(stamp, position, effort, last_stamp, state, config, out):
    """Gate m messages (stamps (m,) [s], positions [rad] and efforts [N m] (m, n)) against
    ``last_stamp`` [s] and ``state`` (rows LAST_JOINT_STAMP, LAST_RAW, UNWRAPPED; updated)
    with the settings ``config`` (GATE_CONFIG). Fills ``out`` (a ``layout.GateOut``), per
    message k and axle i: theta, torque (0 where the axle does not advance), dt [s] and
    active (the axle advances), reset (re-initialise it first), message_code (MESSAGE_FLAGS
    bits) and axle_code (AXLE_CODES). Returns the last stamp. A message is estimated when
    some axle is active; a dropped one's resets are not applied (as ``InputGate.process``,
    which returns None for it)."""
    gap_threshold, reset_threshold, max_abs_torque, unwrap_period, nominal_period = (
        config[0], config[1], config[2], config[3], config[4])
    theta, torque, dt, active, reset, message_code, axle_code = out
    m, n = position.shape
    for k in range(m):
        message_code[k] = 0
        for i in range(n):
            active[k, i] = False
            reset[k, i] = False
            axle_code[k, i] = 0
            theta[k, i] = 0.0
            torque[k, i] = 0.0
            dt[k, i] = nominal_period
        s = stamp[k]
        if not math.isfinite(s):
            message_code[k] = BAD_STAMP
            continue
        if s == last_stamp:
            message_code[k] = DUPLICATE_STAMP
            continue
        if s < last_stamp:
            if last_stamp - s < reset_threshold:
                message_code[k] = OUT_OF_ORDER
                continue
            message_code[k] = TIME_RESET
            for i in range(n):
                state[LAST_JOINT_STAMP, i] = -np.inf
                reset[k, i] = True
        last_stamp = s
        any_active = False
        for i in range(n):
            p = position[k, i]
            e = effort[k, i]
            if not (math.isfinite(p) and math.isfinite(e)):
                axle_code[k, i] = NON_FINITE
                continue
            if abs(e) > max_abs_torque:
                axle_code[k, i] = IMPLAUSIBLE
                continue
            since = s - state[LAST_JOINT_STAMP, i]
            if math.isfinite(since) and since > gap_threshold:
                axle_code[k, i] = GAP
                reset[k, i] = True
            first = not math.isfinite(state[LAST_JOINT_STAMP, i]) or reset[k, i]
            if unwrap_period > 0.0:
                if first:
                    state[UNWRAPPED, i] = p
                else:
                    step = p - state[LAST_RAW, i]
                    step -= unwrap_period * np.rint(step / unwrap_period)
                    state[UNWRAPPED, i] += step
                state[LAST_RAW, i] = p
                theta[k, i] = state[UNWRAPPED, i]
            else:
                theta[k, i] = p
            torque[k, i] = e
            dt[k, i] = nominal_period if first else since
            active[k, i] = True
            any_active = True
            state[LAST_JOINT_STAMP, i] = s
        if not any_active:
            message_code[k] |= NO_VALID_JOINT
            for i in range(n):
                reset[k, i] = False
    return last_stamp
