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
from typing import NamedTuple

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.interfaces import ESTIMATE_BOOLS, ESTIMATE_FLOATS
from adhesion_sensor.core.kernels import gate as gate_kernel
from adhesion_sensor.core.kernels import jit, jit_calling, plain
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


class LaneBuffers(NamedTuple):
    """The lane's own arrays for one learnt layout (``MessageLane.learn``)."""

    layout: np.ndarray        # LAYOUT offsets (int64)
    template: np.ndarray      # the learnt JointState's bytes
    message: np.ndarray       # the AdhesionEstimate being written (bytes)
    float_rows: np.ndarray    # FLOAT_ROWS
    bool_rows: np.ndarray     # BOOL_ROWS
    inputs: np.ndarray        # (3, n): position or unwrapped angle [rad], effort [N m], dt [s]
    input_bytes: np.ndarray   # the bytes of ``inputs``
    active: np.ndarray        # (1, n) True
    out: np.ndarray           # (1, len(OUT_ROWS), n): the sample's output rows
    out_bytes: np.ndarray     # the bytes of ``out``
    matched_out: np.ndarray   # (1, len(OUT_ROWS), n): the encoder-matched twin's rows
    gate_state: np.ndarray    # (3, n): the copy of the gate's state the gate works on
    gate_out: kn.GateOut      # the gate's decisions on the one message (1, n)
    stamps: np.ndarray        # (1,): the message's stamp [s]


@jit_calling(gate_kernel)
def lane_gate(stamp, last_stamp, lane, gate, config):
    """The input gate on one decoded message (the lane's ``inputs`` rows 0, 1: position
    [rad], effort [N m]) as ``gate_kernel.gate_block`` decides it (``config``: its settings), on a
    copy of the gate's state ``gate``: True when the message advances every axle with
    nothing to count and no re-initialisation (then the copy becomes the state, inputs row 0
    holds the unwrapped angles and row 2 dt [s]); False, nothing changed, for anything the
    message path must count or reset."""
    inputs, state, out, stamps = lane[5], lane[11], lane[12], lane[13]
    theta, _, dt, active, reset, message_code, axle_code = out
    n = gate.shape[1]
    state[:, :] = gate
    stamps[0] = stamp
    gate_kernel.gate_block(stamps, inputs[0:1], inputs[1:2], last_stamp, state, config, out)
    if message_code[0] != 0:
        return False
    for i in range(n):
        if axle_code[0, i] != 0 or reset[0, i] or not active[0, i]:
            return False
    gate[:, :] = state
    for i in range(n):
        inputs[0, i] = theta[0, i]
        inputs[2, i] = dt[0, i]
    return True


#: ``lane_step``'s inertia-watch argument when the pipeline has none
NO_RING = (np.zeros(1), np.zeros((1, 3, 1)), np.zeros(2, np.int64), False)


@jit_calling(kn, gate_kernel)
def lane_step(raw, lane, gate, gate_config, last_stamp, estimator, matched, faster, ring):
    """Estimate the serialised JointState ``raw`` (bytes) if it is the learnt usual message:
    returns (code, stamp [s]); code 0: not taken, nothing changed; else bit 1: estimated,
    the lane's ``message`` holds the AdhesionEstimate; bit 2: an axle diverged (its row DIVERGED
    is set); bit 4: the encoder steps ask for ``AdhesionEstimator.match_encoder``. ``lane``:
    the lane's buffers (``LaneBuffers``, plain); the gate's state, settings and last stamp
    (``lane_gate``); the estimator's arrays (``AdhesionEstimator.kernel_arrays``), with
    ``matched`` its
    encoder-matched twin run and blended in as ``AdhesionEstimator.run`` does (``faster``:
    the twin is the faster observer); ``ring``: the pipeline's inertia watch
    (``InertiaWatch.arrays``, or NO_RING), fed the estimated sample."""
    layout, template, message, float_rows, bool_rows, inputs, input_bytes, active, out, \
        out_bytes, matched_out = lane[:11]
    observer, flag, watch, twin, twin_watch, steps, blend = estimator
    n = gate.shape[1]
    size = layout[L_SIZE]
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
    if not lane_gate(stamp, last_stamp, lane, gate, gate_config):
        return 0, math.nan
    samples = (inputs[0:1], inputs[1:2], inputs[2:3], active)
    kn.estimator_run(observer, flag, watch, samples, out)
    code = 1
    if matched:
        kn.estimator_run(twin, (flag[0], flag[1], False), twin_watch, samples, matched_out)
        kn.take_matched(out, matched_out, blend, inputs[2:3], faster)
        if kn.encoder_steps(steps, inputs[0:1], inputs[2:3], active, 0)[1]:
            code |= 4
    for i in range(n):
        if out[0, kn.DIVERGED, i] == 1.0:
            code |= 2
    times, samples, count, watching = ring
    if watching:
        kn.ring_put(times, samples, count, stamp, inputs[0], inputs[1], active[0])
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
        inputs = np.zeros((3, n))
        out = np.zeros((1, len(kn.OUT_ROWS), n))
        layout = np.array([len(raw), position, velocity, n_velocity, effort,
                           *(offsets[name] for name in LAYOUT[L_FLOATS:])], np.int64)
        self.buffers = buffers = LaneBuffers(
            layout, np.frombuffer(raw, np.uint8).copy(),
            np.frombuffer(template, np.uint8).copy(), FLOAT_ROWS, BOOL_ROWS, inputs,
            inputs.reshape(-1).view(np.uint8), np.ones((1, n), bool),
            out, out.reshape(-1).view(np.uint8), np.zeros_like(out), np.zeros((3, n)),
            kn.GateOut(np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n)),
                       np.zeros((1, n), bool), np.zeros((1, n), bool), np.zeros(1, np.int64),
                       np.zeros((1, n), np.int64)), np.zeros(1))
        self.kernel_buffers = plain(buffers)
        self.layout = layout

    def process(self, raw: bytes) -> tuple[bytes, float] | None:
        """(serialised AdhesionEstimate, input stamp [s]) of ``raw`` if it is the usual
        message, accounted in the pipeline (``AdhesionPipeline.advanced``); None, nothing
        changed, when it is not (give it to the message path, then ``learn``)."""
        p = self.pipeline
        gate, estimator = p.gate, p.estimator
        if self.layout is None:
            return None
        code, stamp = lane_step(raw, self.kernel_buffers, gate.state, gate.kernel_config(),
                                gate.last_stamp, estimator.kernel_arrays(),
                                estimator.mu_observer is not None, estimator.matched_is_faster,
                                NO_RING if p.inertia_watch is None else p.inertia_watch.arrays)
        if code == 0:
            return None
        if code & 4:
            estimator.match_encoder()
        p.advanced(stamp, self.buffers.out[0], bool(code & 2))
        return self.buffers.message.tobytes(), stamp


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
