"""The observer node's compiled path for the usual message (issue #13): one serialised
sensor_msgs/JointState in, one serialised adhesion_msgs/AdhesionEstimate out, in a single numba
call: layout check, decode, the input gate (``gate_kernel.gate_block`` on the one message,
unwrapping included), the estimator and peak flag (``kernels.estimator_run``, any estimator),
encode. It does for such a message exactly what ``decode_joint_state``,
``AdhesionPipeline.process`` and ``encode_estimate`` do (the same numbers, the same bytes, the
same counts); anything else (another layout, a rejection, a gap or reset) it leaves to that
path, having changed nothing.

The usual message is learnt from one the path estimated (``learn``): the same size and the
same bytes but for the stamp and the float64 data (frame_id, joint names and array lengths
equal), its observed joints all present in the gate's order.
"""

from __future__ import annotations

import math
import os

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.interfaces import ESTIMATE_BOOLS, ESTIMATE_FLOATS
from adhesion_sensor.core.kernels import gate as gate_kernel
from adhesion_sensor.core.kernels import jit, jit_calling
from adhesion_sensor.core.parameters import ObserverSettings
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.io.bagio import (
    decode_joint_state,
    encode_joint_states,
    estimate_layout,
    joint_state_offsets,
)

#: ``layout`` entries: JointState size and the byte offsets of its position, velocity (and
#: count) and effort data; then the AdhesionEstimate's offsets of ESTIMATE_FLOATS and
#: ESTIMATE_BOOLS data.
LAYOUT = ("size", "position", "velocity", "velocity_count", "effort",
          *ESTIMATE_FLOATS, *ESTIMATE_BOOLS)
L_SIZE, L_POSITION, L_VELOCITY, L_VELOCITY_COUNT, L_EFFORT = range(5)
L_FLOATS, L_BOOLS = LAYOUT.index(ESTIMATE_FLOATS[0]), LAYOUT.index(ESTIMATE_BOOLS[0])
#: kernel output rows of ESTIMATE_FLOATS (``interfaces.estimate_fields``)
FLOAT_ROWS = np.array([kn.OUT_ROWS.index(name) for name in ESTIMATE_FLOATS], np.int64)
#: kernel output rows behind ESTIMATE_BOOLS: peak, valid (= converged)
BOOL_ROWS = np.array([kn.PEAK, kn.CONVERGED], np.int64)
assert ESTIMATE_BOOLS == ("peak", "valid")
#: Environment variable: 0 keeps every message on the message path (docs/performance.md).
LANE_SWITCH = "ADHESION_MESSAGE_LANE"


@jit
def _same(raw, template, start, end):
    """raw[start:end] == template[start:end], byte by byte (compiled; no slices)."""
    k = start
    while k < end and raw[k] == template[k]:
        k += 1
    return k == end


@jit
def _copy(dst, dst_start, src, src_start, count):
    for k in range(count):
        dst[dst_start + k] = src[src_start + k]


@jit_calling(gate_kernel)
def lane_gate(stamp, last_stamp, inputs, gate, scratch, config):
    """The input gate on one decoded message (``inputs`` rows 0, 1: position [rad], effort
    [N m]) as ``gate_kernel.gate_block`` decides it, on a copy of the gate's ``state``: True
    when the message advances every axle with nothing to count and no re-initialisation (then
    the copy becomes the state, ``inputs`` row 0 holds the unwrapped angles and row 2 dt
    [s]); False, nothing changed, for anything the message path must count or reset.
    ``scratch``: (state copy (3, n), outputs (4, n), flags (1,), codes (1, n), active and
    reset (1, n) bools, stamp (1,)); ``config``: gap and time-reset thresholds [s],
    max_abs_torque [N m], unwrap_period [rad], nominal period [s]."""
    state, out, flags, codes, active, reset, stamps = scratch
    n = gate.shape[1]
    state[:, :] = gate
    stamps[0] = stamp
    gate_kernel.gate_block(stamps, inputs[0:1], inputs[1:2], last_stamp, state, config[0],
                           config[1], config[2], config[3], config[4], out[0:1], out[1:2],
                           out[2:3], active, reset, flags, codes)
    if flags[0] != 0:
        return False
    for i in range(n):
        if codes[0, i] != 0 or reset[0, i] or not active[0, i]:
            return False
    gate[:, :] = state
    for i in range(n):
        inputs[0, i] = out[0, i]
        inputs[2, i] = out[2, i]
    return True


@jit_calling(kn, gate_kernel)
def lane_step(raw, layout, template, message, float_rows, bool_rows, inputs, input_bytes,
              active, out, out_bytes, gate, last_stamp, gate_scratch, gate_config, s, base, g,
              f, c, over, bound, needed, kind, matched, steps, blend, faster, ms, mbase,
              mg, mover, mbound, mout):
    """Estimate the serialised JointState ``raw`` (bytes) if it is the learnt usual message:
    returns (code, stamp [s]); code 0: not taken, nothing changed; else bit 1: estimated,
    ``message`` holds the AdhesionEstimate; bit 2: an axle diverged (its row DIVERGED is
    set). ``inputs`` (3, n) float64 scratch with ``input_bytes`` its bytes; ``out`` (1, R,
    n) the sample's output rows with ``out_bytes`` its bytes; the gate's ``state``, last
    stamp, scratch and configuration (``lane_gate``) and the estimator's arrays as
    ``ObserverBase.run`` passes them to ``kernels.estimator_run`` (``kind`` the estimator);
    with ``matched``, the encoder-step watch ``steps``, the blend state and the mu observer's
    arrays (``ms`` ..., ``mout`` its output rows) as ``AdhesionEstimator.run`` uses them; bit
    4: the encoder
    steps ask for ``AdhesionEstimator.match_encoder``."""
    size = layout[L_SIZE]
    n = gate.shape[1]
    position, velocity, effort = layout[L_POSITION], layout[L_VELOCITY], layout[L_EFFORT]
    velocity_end = velocity + 8 * layout[L_VELOCITY_COUNT]
    if not (len(raw) == size and _same(raw, template, 0, 4) and _same(raw, template, 12, position)
            and _same(raw, template, position + 8 * n, velocity)
            and _same(raw, template, velocity_end, effort)
            and _same(raw, template, effort + 8 * n, size)):
        return 0, math.nan
    sec = raw[4] | raw[5] << 8 | raw[6] << 16 | raw[7] << 24
    if sec >= 2 ** 31:
        sec -= 2 ** 32
    nanosec = raw[8] | raw[9] << 8 | raw[10] << 16 | raw[11] << 24
    stamp = sec + nanosec * 1e-9
    _copy(input_bytes, 0, raw, position, 8 * n)
    _copy(input_bytes, 8 * n, raw, effort, 8 * n)
    if not lane_gate(stamp, last_stamp, inputs, gate, gate_scratch, gate_config):
        return 0, math.nan
    kn.estimator_run(kind, s, base, g, f, c, over, bound, needed, inputs[0:1], inputs[1:2],
                     inputs[2:3], active, True, out)
    code = 1
    if matched:
        kn.estimator_run(kind, ms, mbase, mg, f, c, mover, mbound, needed, inputs[0:1],
                         inputs[1:2], inputs[2:3], active, False, mout)
        kn.take_matched(out, mout, blend, inputs[2:3], faster)
        if kn.encoder_steps(steps, inputs[0:1], inputs[2:3], active, 0)[1]:
            code |= 4
    for i in range(n):
        if out[0, kn.DIVERGED, i] == 1.0:
            code |= 2
    _copy(message, 4, raw, 4, 8)
    for k in range(len(float_rows)):
        _copy(message, layout[L_FLOATS + k], out_bytes, 8 * n * float_rows[k], 8 * n)
    for k in range(len(bool_rows)):
        for i in range(n):
            message[layout[L_BOOLS + k] + i] = 1 if out[0, bool_rows[k], i] == 1.0 else 0
    return code, stamp


class MessageLane:
    """The compiled per-message path of one ``AdhesionPipeline`` (see the module doc)."""

    def __init__(self, pipeline: AdhesionPipeline):
        self.pipeline = pipeline
        self.layout: np.ndarray | None = None
        self.enabled = os.environ.get(LANE_SWITCH, "1") != "0"

    def learn(self, raw: bytes) -> None:
        """Take ``raw``'s layout as the usual message, if the lane can estimate it: the
        pipeline just estimated it (decoded by ``decode_joint_state``) on all its axles, the
        joints in the gate's order.
        Otherwise (or with LANE_SWITCH=0) the lane stays off until a message that can be
        learnt."""
        self.layout = None
        p = self.pipeline
        if not (self.enabled and p.estimator is not None):
            return
        try:
            _, _, frame_id, names, arrays = joint_state_offsets(raw)
        except ValueError:
            return
        (position, n_position), (velocity, n_velocity), (effort, n_effort) = arrays
        n = len(p.gate.joints)
        if names != p.gate.joints or n_position != n or n_effort != n:
            return
        template, offsets = estimate_layout(tuple(names), frame_id)
        self.template = np.frombuffer(raw, np.uint8).copy()
        self.message = np.frombuffer(template, np.uint8).copy()
        self.inputs = np.zeros((3, n))
        self.input_bytes = self.inputs.reshape(-1).view(np.uint8)
        self.active = np.ones((1, n), bool)
        self.out = np.zeros((1, len(kn.OUT_ROWS), n))
        self.matched_out = np.zeros_like(self.out)
        self.out_bytes = self.out.reshape(-1).view(np.uint8)
        self.gate_scratch = (np.zeros((3, n)), np.zeros((4, n)), np.zeros(1, np.int64),
                             np.zeros((1, n), np.int64), np.zeros((1, n), bool),
                             np.zeros((1, n), bool), np.zeros(1))
        self.layout = np.array([len(raw), position, velocity, n_velocity, effort,
                                *(offsets[name] for name in LAYOUT[L_FLOATS:])], np.int64)

    def process(self, raw: bytes) -> tuple[bytes, float] | None:
        """(serialised AdhesionEstimate, input stamp [s]) of ``raw`` if it is the usual
        message, accounted in the pipeline (``AdhesionPipeline.advanced``); None, nothing
        changed, when it is not (give it to the message path, then ``learn``)."""
        p = self.pipeline
        gate, estimator = p.gate, p.estimator
        if self.layout is None:
            return None
        observer, watch = estimator.observer, estimator.watch
        mu = estimator.mu_observer
        matched = (mu.state, mu.base, mu.gain_vector, estimator.mu_watch.over,
                   mu.gains.delta3) if mu is not None else \
            (observer.state, observer.base, observer.gain_vector, watch.over, 0.0)
        code, stamp = lane_step(
            raw, self.layout, self.template, self.message, FLOAT_ROWS, BOOL_ROWS, self.inputs,
            self.input_bytes, self.active, self.out, self.out_bytes, gate.state,
            gate.last_stamp, self.gate_scratch, gate.kernel_config(), observer.state,
            observer.base, observer.gain_vector, estimator.flag.state,
            estimator.flag.config_vector, watch.over, observer.gains.delta3, watch.samples,
            observer.KIND, mu is not None, estimator.steps, estimator.blend,
            estimator.matched_is_faster, *matched, self.matched_out)
        if code == 0:
            return None
        if code & 4:
            estimator.match_encoder()
        p.advanced(stamp, self.out[0], bool(code & 2))
        return self.message.tobytes(), stamp


def warm_up_lane(settings: ObserverSettings) -> None:
    """Compile (or load from numba's cache) ``lane_step`` and the message path's kernels
    (``estimator.warm_up``'s) on a throw-away pipeline of ``settings``, so that the node's
    first message costs no compile time."""
    pipeline = AdhesionPipeline(settings)
    lane = MessageLane(pipeline)
    joints = list(settings.joints) or ["axle_1_motor_joint"]
    m, n = 4, len(joints)
    stamps = np.arange(1, m + 1) * int(settings.nominal_period * 1e9)
    table = encode_joint_states(stamps, joints, np.full((m, n), 0.1) * np.arange(m)[:, None],
                                np.zeros((m, n)))
    for row in table:
        raw = row.tobytes()
        if lane.process(raw) is None:
            sample = decode_joint_state(raw)
            pipeline.process(sample.stamp, sample.name, sample.position, sample.effort)
            lane.learn(raw)
