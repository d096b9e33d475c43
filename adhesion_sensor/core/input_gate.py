"""Validation of incoming joint samples, shared by the observer node and the replay tool.

Every joint sample of every message ends as exactly one of: passed to the estimator, or a
counted rejection with a reason (``REASONS``). Nothing is dropped silently.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from adhesion_sensor.core.checks import checked_number
from adhesion_sensor.core.kernels.gate import (
    AXLE_CODES,
    DROPPED,
    LAST_JOINT_STAMP,
    LAST_RAW,
    MESSAGE_FLAGS,
    TIME_RESET,
    UNWRAPPED,
    gate_block,
)
from adhesion_sensor.core.kernels.layout import GateOut, plain

REASONS = {
    "mismatched_arrays": "position/effort length differs from name length: message rejected",
    "bad_stamp": "stamp not finite: message rejected",
    "duplicate_stamp": "stamp equal to the previous one: message dropped",
    "out_of_order": "stamp older than the previous one (less than the reset threshold): dropped",
    "time_reset": "stamp jumped back past the reset threshold: every axle re-initialised",
    "gap": "no sample of the joint for longer than the gap threshold: axle re-initialised",
    "non_finite": "NaN/Inf position or effort: joint sample skipped, state kept",
    "implausible_torque": "|effort| above max_abs_torque: joint sample skipped",
    "unknown_joint": "joint not in the observed list: ignored",
    "missing_joint": "observed joint absent from the message: axle not advanced",
    "duplicate_joint": "joint name repeated in one message: message rejected",
    "no_valid_joint": "no observed joint of the message was usable: message dropped",
    "undecodable": "serialised message no decoder could read: message dropped",
}

#: Reasons that account for a whole message (every received message is either estimated or
#: counted under exactly one of these).
MESSAGE_REASONS = ("mismatched_arrays", "bad_stamp", "duplicate_stamp", "out_of_order",
                   "duplicate_joint", "no_valid_joint", "undecodable")


@dataclass
class GateConfig:
    """Validation thresholds."""

    gap_threshold: float = 0.1          # [s] longer silence of a joint re-initialises it
    time_reset_threshold: float = 0.5   # [s] a jump back this far resets every axle
    max_abs_torque: float = 1e6         # [N m] beyond this an effort is implausible
    unwrap_period: float = 0.0          # [rad] 0 = angles are continuous; 2 pi for +-pi wrap

    def __post_init__(self) -> None:
        for name in ("gap_threshold", "time_reset_threshold", "max_abs_torque"):
            checked_number(name, getattr(self, name), positive=True)
        checked_number("unwrap_period", self.unwrap_period, non_negative=True,
                       note=" (0 = off)")


@dataclass
class GateResult:
    """What to feed the estimator for one message."""

    stamp: float
    theta: np.ndarray
    torque: np.ndarray
    dt: np.ndarray
    active: np.ndarray                 # axles advanced by this message
    reset: np.ndarray                  # axles to re-initialise before the step
    time_reset: bool = False           # the resets come from a time reset (else from gaps)


@dataclass
class GateBlock:
    """What to feed the estimator for the k messages of a block that are estimated, in their
    order: their positions in the block (k,), and per message and axle (k, n) the unwrapped
    angle [rad], the torque [N m] (0 where the axle does not advance), dt [s], whether the
    axle advances and whether it is re-initialised first; ``time_reset`` (k,): the message's
    resets come from a time reset (else from gaps)."""

    index: np.ndarray
    theta: np.ndarray
    torque: np.ndarray
    dt: np.ndarray
    active: np.ndarray
    reset: np.ndarray
    time_reset: np.ndarray


class InputGate:
    """Maps JointState-like samples onto the observed axles and validates them.

    ``joints`` fixes the observed axles; empty means: the joints of the first valid message.
    """

    def __init__(self, joints: list[str] | tuple[str, ...], config: GateConfig,
                 nominal_period: float):
        self.config = config
        self.joints: list[str] = list(joints)
        self.nominal_period = nominal_period
        self.counts: Counter = Counter()
        self.axle_counts: dict[str, Counter] = {}
        self.unknown_names: set[str] = set()
        self.last_stamp = -math.inf
        self.received = 0
        self._init_axles()

    def _init_axles(self) -> None:
        n = len(self.joints)
        self.index = {name: i for i, name in enumerate(self.joints)}
        # per axle (``gate_kernel`` rows): last stamp heard, last raw and unwrapped angle;
        # the three attributes are views of ``state``, which the compiled gates update
        self.state = np.zeros((3, n))
        self.state[LAST_JOINT_STAMP] = -np.inf
        self.last_joint_stamp = self.state[LAST_JOINT_STAMP]
        self.last_raw = self.state[LAST_RAW]
        self.unwrapped = self.state[UNWRAPPED]
        self.axle_counts = {name: Counter() for name in self.joints}

    def kernel_config(self) -> np.ndarray:
        """The compiled gates' settings (``kernels.gate.GATE_CONFIG``: gap and time-reset
        thresholds [s], max_abs_torque [N m], unwrap_period [rad], nominal period [s]); built
        again only when the config or the period is replaced
        (``AdhesionPipeline.reconfigure``), not per message."""
        cached = getattr(self, "_kernel_config", None)
        if cached is None or cached[0] is not self.config or cached[1] != self.nominal_period:
            c = self.config
            vector = np.array([c.gap_threshold, c.time_reset_threshold, c.max_abs_torque,
                               c.unwrap_period, self.nominal_period])
            self._kernel_config = cached = (c, self.nominal_period, vector)
        return cached[2]

    @property
    def locked(self) -> bool:
        """True once the observed joints are known."""
        return bool(self.joints)

    def _count(self, reason: str, joint: str | None = None, n: int = 1) -> None:
        self.counts[reason] += n
        if joint is not None and joint in self.axle_counts:
            self.axle_counts[joint][reason] += n

    def reject(self, reason: str) -> None:
        """Count a received message that never reached ``process`` (e.g. ``undecodable``)."""
        self.received += 1
        self._count(reason)

    def process(self, stamp: float, names: Sequence[str], position: ArrayLike,
                effort: ArrayLike) -> GateResult | None:
        """Validate one message (stamp [s], joint names, positions [rad], efforts [N m]).
        Returns None when the whole message is rejected (counted)."""
        self.received += 1
        names = list(names)
        position = np.asarray(position, float)
        effort = np.asarray(effort, float)
        if len(position) != len(names) or len(effort) != len(names):
            self._count("mismatched_arrays")
            return None
        if len(set(names)) != len(names):
            self._count("duplicate_joint")
            return None
        if not math.isfinite(stamp):
            self._count("bad_stamp")
            return None
        if not self.locked:
            self.joints = names
            self._init_axles()
        if names == self.joints:      # the observed layout: the compiled gate on one sample
            return self._process_one(stamp, names, position, effort)
        return self._process_joints(stamp, names, position, effort)

    def _process_joints(self, stamp: float, names: list[str], position: np.ndarray,
                        effort: np.ndarray) -> GateResult | None:
        """``process`` of any other layout (unknown, missing or reordered joints): the checks
        one joint at a time."""
        n = len(self.joints)
        result = GateResult(stamp, np.zeros(n), np.zeros(n), np.full(n, self.nominal_period),
                            np.zeros(n, bool), np.zeros(n, bool))
        if stamp == self.last_stamp:
            self._count("duplicate_stamp")
            return None
        if stamp < self.last_stamp:
            if self.last_stamp - stamp < self.config.time_reset_threshold:
                self._count("out_of_order")
                return None
            self._count("time_reset")
            result.time_reset = True
            self.last_joint_stamp[:] = -np.inf
            result.reset[:] = True
        self.last_stamp = stamp
        seen = np.zeros(n, bool)
        for name, p, e in zip(names, position, effort):
            i = self.index.get(name)
            if i is None:
                self.unknown_names.add(name)
                self._count("unknown_joint")
                continue
            seen[i] = True
            if not (math.isfinite(p) and math.isfinite(e)):
                self._count("non_finite", name)
                continue
            if abs(e) > self.config.max_abs_torque:
                self._count("implausible_torque", name)
                continue
            since = stamp - self.last_joint_stamp[i]
            if np.isfinite(since) and since > self.config.gap_threshold:
                self._count("gap", name)
                result.reset[i] = True
            first = not np.isfinite(self.last_joint_stamp[i]) or result.reset[i]
            result.theta[i] = self._unwrap(i, p, first)
            result.torque[i] = e
            result.dt[i] = self.nominal_period if first else since
            result.active[i] = True
            self.last_joint_stamp[i] = stamp
        for i in np.flatnonzero(~seen):
            self._count("missing_joint", self.joints[i])
        if not result.active.any():
            self._count("no_valid_joint")
            return None
        return result

    def _process_one(self, stamp: float, names: list[str], position: np.ndarray,
                     effort: np.ndarray) -> GateResult | None:
        """``process`` of a message of the observed layout: ``process_block`` on it alone
        (already counted as received)."""
        self.received -= 1
        gated = self.process_block(np.array([stamp]), names, position[None, :], effort[None, :])
        if gated is None or not len(gated.index):
            return None
        return GateResult(stamp, gated.theta[0], gated.torque[0], gated.dt[0], gated.active[0],
                          gated.reset[0], bool(gated.time_reset[0]))

    def process_block(self, stamp: np.ndarray, names: list[str], position: np.ndarray,
                      effort: np.ndarray) -> GateBlock | None:
        """Validate m messages of one layout at once: stamps (m,) [s], the joint names they
        share, positions and efforts (m, n). Every decision ``process`` takes message by
        message (stamps repeated, out of order or reset, gaps, NaN and implausible efforts,
        unwrapping) is taken per sample by one compiled loop (``gate_kernel.gate_block``) and
        counted as ``process`` counts it. None, with nothing changed, when the names are not
        the observed joints in order (a layout with unknown, missing or repeated joints:
        validate those messages one by one)."""
        n = len(self.joints)
        m = len(stamp)
        if not (self.locked and list(names) == self.joints and m
                and position.shape == effort.shape == (m, n)):
            return None
        out = GateOut(np.empty((m, n)), np.empty((m, n)), np.empty((m, n)),
                      np.empty((m, n), bool), np.empty((m, n), bool), np.empty(m, np.int64),
                      np.empty((m, n), np.int64))
        self.last_stamp = gate_block(
            np.ascontiguousarray(stamp, float), np.ascontiguousarray(position, float),
            np.ascontiguousarray(effort, float), float(self.last_stamp), self.state,
            self.kernel_config(), plain(out))
        theta, torque, dt, active, reset, flags, codes = out
        self.received += m
        if flags.any():
            for reason, bit in MESSAGE_FLAGS.items():
                count = int(np.count_nonzero(flags & bit))
                if count:
                    self._count(reason, n=count)
        if codes.any():
            for code, reason in enumerate(AXLE_CODES[1:], 1):
                per_axle = np.count_nonzero(codes == code, axis=0)
                for i in np.flatnonzero(per_axle):
                    self._count(reason, self.joints[i], int(per_axle[i]))
        taken = (flags & DROPPED) == 0
        if taken.all():                     # the usual block: no copies
            return GateBlock(np.arange(m), theta, torque, dt, active, reset,
                             (flags & TIME_RESET) != 0)
        return GateBlock(np.flatnonzero(taken), theta[taken], torque[taken], dt[taken],
                         active[taken], reset[taken], (flags[taken] & TIME_RESET) != 0)

    def _unwrap(self, i: int, raw: float, first: bool) -> float:
        period = self.config.unwrap_period
        if period <= 0.0:
            return raw
        if first:
            self.unwrapped[i] = raw
        else:
            step = raw - self.last_raw[i]
            step -= period * round(step / period)
            self.unwrapped[i] += step
        self.last_raw[i] = raw
        return float(self.unwrapped[i])
