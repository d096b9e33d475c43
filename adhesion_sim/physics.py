"""Wheel-rail plant, paper eqs. (1)-(6), for every axle of one train (pure numpy).

Reconciling eqs. (3) and (5): with J_m the motor-shaft *equivalent* inertia (rotor plus the
wheelset reflected through the gearbox, J_m = J_rotor + J / R_g^2) and the rigid gear
v_d = omega r / R_g, eq. (5) multiplied by r / R_g is eq. (3):

    J_m d(omega)/dt = T_m - T_L,   T_L = F_s r / R_g                     (3), (4)
    <=> M_j dv_d/dt = F_t - F_s  with  M_j = J_m R_g^2 / r^2, F_t = T_m R_g / r   (5)

so the plant integrates one rotating-mass equation per axle. With the creep speed
v_s = v_d - v_t (1), the adhesion force F_s = mu(v_s) W g (2) and the train equation
M dv_t/dt = sum(F_s) - F_d(v_t) - M g sin(atan(gradient)) (6, plus the gradient), the state is
theta, omega per axle plus the train speed v_t and position x (for rail patches), integrated by
fixed-step RK4 in the compiled ``plant_kernel``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from adhesion_sim import plant_kernel
from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
from adhesion_sim.vehicle import Vehicle


@dataclass(frozen=True)
class RailPatch:
    """From position ``start`` [m] (of each affected axle) on, the rail is ``condition``."""

    start: float
    condition: str
    axles: tuple[int, ...] | None = None  # None: every axle


@dataclass
class PlantTruth:
    """Ground truth of every axle at one instant (SI units)."""

    time: float
    mu: np.ndarray
    mu_dot: np.ndarray
    load_torque: np.ndarray
    load_torque_dot: np.ndarray
    motor_torque: np.ndarray
    motor_angle: np.ndarray
    motor_speed: np.ndarray
    wheel_speed: np.ndarray
    creep_speed: np.ndarray
    slope: np.ndarray
    mu_max: np.ndarray
    rail_condition: list[str]
    train_speed: float


class _Segments(NamedTuple):
    """Per axle, the rail patch it is on: its start [m] (-inf for the initial condition), the
    condition before it and its own, and the next patch's start (inf if none)."""

    start: np.ndarray
    before: tuple[str, ...]
    after: tuple[str, ...]
    next_start: np.ndarray


class RailTrack:
    """Rail condition under each axle as a blend over distance travelled.

    A patch starting at position x0 blends the previous condition into the new one linearly over
    ``blend_length`` metres of the axle's travel, so a change passes each axle at train speed.
    """

    def __init__(self, model: str, initial: str, n_axles: int, blend_length: float):
        self.model = model
        self.n_axles = n_axles
        self.blend_length = blend_length
        self.patches: list[list[tuple[float, str]]] = [[(-np.inf, initial)] for _ in
                                                       range(n_axles)]
        CurveParams.for_conditions(model, [initial])  # validates the name
        self._cache: dict[tuple, CurveParams] = {}
        self._state: tuple | None = None
        self._curve: BlendedCurve | None = None
        self._segments: _Segments | None = None

    def add(self, patch: RailPatch) -> None:
        """Lay a patch (positions must be added in increasing order per axle)."""
        CurveParams.for_conditions(self.model, [patch.condition])
        axles = range(self.n_axles) if patch.axles is None else patch.axles
        for i in axles:
            self.patches[i].append((patch.start, patch.condition))
            self.patches[i].sort(key=lambda p: p[0])
        self._state = None
        self._segments = None

    def _params(self, names: tuple[str, ...]) -> CurveParams:
        if names not in self._cache:
            self._cache[names] = CurveParams.for_conditions(self.model, list(names))
        return self._cache[names]

    def _lookup(self, axle_positions: np.ndarray) -> _Segments:
        """Per axle: the start [m] of the patch it is on (-inf for the initial one), the
        previous condition, the patch's condition, and the next patch's start (inf if none).
        Cached while every axle stays on its patch (the patches change only by ``add``)."""
        x = np.asarray(axle_positions, float)
        cached = self._segments
        if cached is not None and np.all(x >= cached.start) and np.all(x < cached.next_start):
            return cached
        starts, before, after, upper = [], [], [], []
        for i, xi in enumerate(x):
            patches = self.patches[i]          # the first one starts at -inf
            k = max(j for j, (start, _) in enumerate(patches) if start <= xi)
            start, name = patches[k]
            starts.append(start)
            before.append(patches[k - 1][1] if k > 0 else name)
            after.append(name)
            upper.append(patches[k + 1][0] if k + 1 < len(patches) else np.inf)
        self._segments = _Segments(np.array(starts, float), tuple(before), tuple(after),
                                   np.array(upper, float))
        return self._segments

    def segment(self, axle_positions: np.ndarray
                ) -> tuple[CurveParams, CurveParams, np.ndarray]:
        """Curve parameters before and after the patch each axle is on, and that patch's start
        [m] (-inf for the initial condition), valid until an axle reaches the next start."""
        starts, before, after, _ = self._lookup(axle_positions)
        return self._params(before), self._params(after), starts

    def curve(self, axle_positions: np.ndarray) -> BlendedCurve:
        """The blended adhesion curve of every axle at these positions [m]."""
        starts, previous, names, _ = self._lookup(axle_positions)
        weight = np.minimum(1.0, (np.asarray(axle_positions, float) - starts)
                            / self.blend_length)
        blended = weight < 1.0
        before = tuple(p if b else a for p, a, b in zip(previous, names, blended.tolist()))
        state = (before, names, tuple(np.round(weight, 12).tolist()))
        if state != self._state:
            self._state = state
            self._curve = BlendedCurve(self._params(state[0]), self._params(state[1]), weight)
        return self._curve

    def labels(self) -> list[str]:
        """Condition label of each axle: 'wet', or 'dry->wet' while blending."""
        before, after, weight = self._state
        return [a if b == a or w >= 1.0 else f"{b}->{a}" for b, a, w in zip(before, after, weight)]

    def blending(self) -> bool:
        """True while some axle is inside a blend zone."""
        return self._state is not None and any(w < 1.0 for w in self._state[2])

    def next_boundary(self, axle_positions: np.ndarray) -> float:
        """Distance the train can travel before any axle reaches a patch start [m]."""
        upper = self._lookup(axle_positions).next_start
        return float(np.min(upper - np.asarray(axle_positions, float)))


class Plant:
    """Fixed-step RK4 integrator of the per-axle motor/wheelset equation (3)/(5) and the train
    equation (6). ``step`` [s] is the internal step, independent of any publish rate."""

    def __init__(self, vehicle: Vehicle, track: RailTrack, initial_speed: float,
                 step: float = 50e-6, gradient: float = 0.0):
        if not step > 0:
            raise ValueError(f"integration step must be > 0, got {step}")
        self.vehicle = vehicle
        self.track = track
        self.n = track.n_axles
        self.h = step
        v = vehicle
        self.k_speed = v.wheel_radius / v.gear_ratio            # v_d per omega [m/rad]
        self.k_torque = v.normal_force * self.k_speed          # T_L per mu [N m]
        self.mass = v.train_mass_per_axle * self.n
        self.transfer = v.transfer_shares(self.n)               # [-] N_i per N of adhesion
        self.gradient = float(gradient)   # rise over run [-], > 0 uphill
        self.constants = np.array([
            self.k_speed, self.k_torque, v.motor_inertia, v.normal_force, self.mass,
            v.davis_a, v.davis_b, v.davis_c,
            v.gravity * math.sin(math.atan(self.gradient))], float)
        self.model = plant_kernel.MODEL_IDS[track.model]
        self.offsets = -v.axle_spacing * np.arange(self.n)      # axle 0 leads
        self.time = 0.0
        self.position = 0.0
        self.train_speed = float(initial_speed)
        self.theta = np.zeros(self.n)
        self.omega = np.full(self.n, initial_speed / self.k_speed)
        self._curve = track.curve(self.axle_positions())
        self.last_torque = np.zeros(self.n)
        self._peak_cache: dict[tuple, float] = {}
        self._padded_cache: dict[int, tuple[CurveParams, np.ndarray]] = {}

    def axle_positions(self) -> np.ndarray:
        """Position of every axle along the track [m]."""
        return self.position + self.offsets

    def _padded(self, params: CurveParams) -> np.ndarray:
        """Curve parameters as the kernel's (6, n) array (cached per parameter set)."""
        key = id(params)
        if key not in self._padded_cache:
            values = np.zeros((6, params.values.shape[1]))
            values[:len(params.values)] = params.values
            self._padded_cache[key] = (params, values)
        return self._padded_cache[key][1]

    def advance(self, t_end: float, torque_start: np.ndarray, torque_end: np.ndarray) -> None:
        """Integrate from the current time to t_end [s]; the motor torque T_m [N m] of each
        axle moves linearly from torque_start to torque_end over the interval (a ramp, or a
        zero-order hold when both are equal)."""
        t_start = self.time
        span = t_end - t_start
        if span <= 0.0:
            return
        torque_start = np.asarray(torque_start, float)
        torque_rate = (np.asarray(torque_end, float) - torque_start) / span
        self._integrate(t_end, t_start, torque_start, torque_rate)

    def _integrate(self, t_end: float, t_start: float, torque_start: np.ndarray,
                   torque_rate: np.ndarray) -> None:
        """The rest of one ``advance`` from the current state: T_m = torque_start +
        torque_rate (t - t_start), one kernel call per rail segment crossed."""
        state = np.array([self.time, self.position, self.train_speed])
        while state[0] < t_end - 1e-12:
            params_from, params_to, starts = self.track.segment(self.axle_positions())
            free = self.track.next_boundary(self.axle_positions())
            plant_kernel.advance(
                state, self.theta, self.omega, self.last_torque, t_end, self.h, t_start,
                torque_start, torque_rate, self.model, self._padded(params_from),
                self._padded(params_to), self.offsets, starts, self.track.blend_length,
                self.constants, self.transfer, free)
            self.time, self.position, self.train_speed = (float(x) for x in state)
        self._curve = self.track.curve(self.axle_positions())

    def advance_periods(self, t_ends: np.ndarray, torque_ends: np.ndarray,
                        torque_start: np.ndarray) -> tuple[int, bool, dict[str, np.ndarray]]:
        """Consecutive ``advance`` calls in one compiled call (``plant_kernel.advance_samples``),
        with the same numbers: period k ends at t_ends[k] [s], the torque ramping from the
        previous end (torque_start [N m] for the first) to torque_ends[k]; it stops at a
        rail-patch boundary. Returns (m, finished, records): the first m periods were recorded
        (records: 'state' (m, 3) time, position, train speed; 'theta', 'omega', 'torque',
        'weight' (blend weights) (m, n); 'truth' (m, 4, n) rows of ``plant_kernel.truth``);
        ``finished``: period m reached a patch and was finished with ``advance``'s own loop
        (``truth()`` gives its ground truth)."""
        k_max, n = len(t_ends), self.n
        params_from, params_to, starts = self.track.segment(self.axle_positions())
        upper = self.track._lookup(self.axle_positions()).next_start
        records = {"state": np.empty((k_max, 3)), "theta": np.empty((k_max, n)),
                   "omega": np.empty((k_max, n)), "torque": np.empty((k_max, n)),
                   "weight": np.empty((k_max, n)), "truth": np.empty((k_max, 4, n))}
        state = np.array([self.time, self.position, self.train_speed])
        torque_start = np.asarray(torque_start, float)
        m, started = plant_kernel.advance_samples(
            state, self.theta, self.omega, self.last_torque, np.asarray(t_ends, float),
            np.ascontiguousarray(torque_ends, float), torque_start, self.h, self.model,
            self._padded(params_from), self._padded(params_to), self.offsets, starts, upper,
            self.track.blend_length, self.constants, self.transfer, records["state"],
            records["theta"], records["omega"], records["torque"], records["weight"],
            records["truth"])
        t_begin = self.time
        self.time, self.position, self.train_speed = (float(x) for x in state)
        if started:          # period m reached a patch: finish it with advance's own loop
            t_start = float(records["state"][m - 1, 0]) if m else t_begin
            from_torque = torque_ends[m - 1] if m else torque_start
            rate = (np.asarray(torque_ends[m], float) - from_torque) / (t_ends[m] - t_start)
            self._integrate(float(t_ends[m]), t_start, from_torque, rate)
        else:
            self._curve = self.track.curve(self.axle_positions())
        return m, started, {key: value[:m] for key, value in records.items()}

    def lay_patch(self, patch: RailPatch) -> None:
        """Add a rail patch ahead of (or under) the train during the run."""
        self.track.add(patch)
        self._curve = self.track.curve(self.axle_positions())

    def truth(self) -> PlantTruth:
        """Ground truth at the current time, with exact time derivatives of mu and T_L."""
        curve, torque, v_t, omega = self._curve, self.last_torque, self.train_speed, self.omega
        rows = np.empty((4, self.n))
        plant_kernel.truth(omega, v_t, torque, self.model, self._padded(curve.params_from),
                           self._padded(curve.params_to), np.asarray(curve.weight, float),
                           self.constants, self.transfer, self.track.blend_length, rows)
        return PlantTruth(
            time=self.time, **self.truth_arrays(rows, np.array(torque, float),
                                                self.theta.copy(), omega.copy()),
            mu_max=self._mu_max(curve, v_t), rail_condition=self.track.labels(),
            train_speed=v_t)

    def truth_arrays(self, rows: np.ndarray, torque: np.ndarray, theta: np.ndarray,
                     omega: np.ndarray) -> dict[str, np.ndarray]:
        """PlantTruth's per-axle fields but mu_max from ``plant_kernel.truth`` rows (mu,
        d(mu)/dt, slope, v_s: axis -2) and the motor torque, angle and speed: one sample or
        a block of them (``Simulation.step_block``)."""
        mu, mu_dot, slope, v_s = np.moveaxis(rows, -2, 0)
        load_torque, load_torque_dot = mu * self.k_torque, mu_dot * self.k_torque
        if self.transfer.size:      # T_L = mu N r / R_g with N_i = W g + transfer_i F
            normal = self.vehicle.normal_force
            total = np.sum(mu, axis=-1, keepdims=True)
            shifted = 1.0 - np.sum(mu * self.transfer, axis=-1, keepdims=True)
            force = normal * total / shifted
            force_dot = normal * (np.sum(mu_dot, axis=-1, keepdims=True) * shifted + total
                                  * np.sum(mu_dot * self.transfer, axis=-1, keepdims=True)) \
                / shifted ** 2
            load = np.maximum(normal + self.transfer * force, 0.0) * self.k_speed
            load_torque = mu * load
            load_torque_dot = mu_dot * load + mu * self.transfer * force_dot * self.k_speed
        return {"mu": mu, "mu_dot": mu_dot, "load_torque": load_torque,
                "load_torque_dot": load_torque_dot, "motor_torque": torque,
                "motor_angle": theta, "motor_speed": omega, "wheel_speed": omega * self.k_speed,
                "creep_speed": v_s, "slope": slope}

    def _mu_max(self, curve: BlendedCurve, v_t: float) -> np.ndarray:
        """Peak of each axle's curve, at blend weights rounded to 0.01 and the train speed to
        0.5 m/s (cached: the grid search is the costly part of the truth)."""
        return self.peak_at(curve, round(v_t * 2.0) / 2.0)

    def peak_at(self, curve: BlendedCurve, speed: float) -> np.ndarray:
        """``_mu_max`` at a train speed already rounded to 0.5 m/s. Cached per axle (while a
        patch passes under one axle the others' peaks stay put); the axles not cached are
        searched together, with the same numbers as all at once."""
        weight = np.round(np.asarray(curve.weight, float), 2) * np.ones(self.n)
        source, target = curve.params_from, curve.params_to
        keys = [(source.model, source.values[:, i].tobytes(), target.model,
                 target.values[:, i].tobytes(), w, speed) for i, w in enumerate(weight.tolist())]
        cache = self._peak_cache
        missing = [i for i, key in enumerate(keys) if key not in cache]
        if missing and len(cache) > PEAK_CACHE_SIZE:
            cache.clear()
            missing = list(range(self.n))
        if missing:
            rounded = BlendedCurve(_columns(source, missing), _columns(target, missing),
                                   weight[missing])
            for i, value in zip(missing, rounded.peak(max(speed, 0.1))[1].tolist()):
                cache[keys[i]] = value
        return np.array([cache[key] for key in keys])


PEAK_CACHE_SIZE = 4096      # peaks kept (curves, weight, speed) before starting afresh


def _columns(params: CurveParams, axles: list[int]) -> CurveParams:
    """The parameters of some axles only."""
    return CurveParams(params.model, params.values[:, axles])
