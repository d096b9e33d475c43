"""Wheel-rail plant, paper eqs. (1)-(6), for every axle of one train (pure numpy).

Reconciling eqs. (3) and (5): with J_m the motor-shaft *equivalent* inertia (rotor plus the
wheelset reflected through the gearbox, J_m = J_rotor + J / R_g^2) and the rigid gear
v_d = omega r / R_g, eq. (5) multiplied by r / R_g is eq. (3):

    J_m d(omega)/dt = T_m - T_L,   T_L = F_s r / R_g                     (3), (4)
    <=> M_j dv_d/dt = F_t - F_s  with  M_j = J_m R_g^2 / r^2, F_t = T_m R_g / r   (5)

so the plant integrates one rotating-mass equation per axle. With the creep speed
v_s = v_d - v_t (1), the adhesion force F_s = mu(v_s) W g (2) and the train equation
M dv_t/dt = sum(F_s) - F_d(v_t) (6), the state is theta, omega per axle plus the train speed
v_t and position x (for rail patches), integrated by fixed-step RK4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    def add(self, patch: RailPatch) -> None:
        """Lay a patch (positions must be added in increasing order per axle)."""
        CurveParams.for_conditions(self.model, [patch.condition])
        axles = range(self.n_axles) if patch.axles is None else patch.axles
        for i in axles:
            self.patches[i].append((patch.start, patch.condition))
            self.patches[i].sort(key=lambda p: p[0])
        self._state = None

    def _params(self, names: tuple[str, ...]) -> CurveParams:
        if names not in self._cache:
            self._cache[names] = CurveParams.for_conditions(self.model, list(names))
        return self._cache[names]

    def curve(self, axle_positions: np.ndarray) -> BlendedCurve:
        """The blended adhesion curve of every axle at these positions [m]."""
        before, after, weight = [], [], np.empty(self.n_axles)
        for i, x in enumerate(axle_positions):
            patches = self.patches[i]
            k = max(j for j, (start, _) in enumerate(patches) if start <= x)
            start, name = patches[k]
            w = 1.0 if k == 0 else min(1.0, (x - start) / self.blend_length)
            before.append(patches[k - 1][1] if k > 0 and w < 1.0 else name)
            after.append(name)
            weight[i] = w
        state = (tuple(before), tuple(after), tuple(np.round(weight, 12)))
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
        ahead = [start - x for i, x in enumerate(axle_positions)
                 for start, _ in self.patches[i] if start > x]
        return min(ahead, default=np.inf)


class Plant:
    """Fixed-step RK4 integrator of the per-axle motor/wheelset equation (3)/(5) and the train
    equation (6). ``step`` [s] is the internal step, independent of any publish rate."""

    def __init__(self, vehicle: Vehicle, track: RailTrack, initial_speed: float,
                 step: float = 50e-6):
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
        self.offsets = -v.axle_spacing * np.arange(self.n)      # axle 0 leads
        self.time = 0.0
        self.position = 0.0
        self.train_speed = float(initial_speed)
        self.theta = np.zeros(self.n)
        self.omega = np.full(self.n, initial_speed / self.k_speed)
        self._curve = track.curve(self.axle_positions())
        self._free_distance = track.next_boundary(self.axle_positions())
        self.last_torque = np.zeros(self.n)
        self._peak_cache: tuple | None = None

    def axle_positions(self) -> np.ndarray:
        """Position of every axle along the track [m]."""
        return self.position + self.offsets

    def _derivatives(self, omega, v_t, torque, curve):
        v_s = omega * self.k_speed - v_t                                    # (1)
        mu = curve.mu(v_s, v_t)
        load = mu * self.k_torque                                          # (2), (4)
        d_omega = (torque - load) / self.vehicle.motor_inertia             # (3)
        traction = mu.sum() * self.vehicle.normal_force
        d_v = (traction - self.vehicle.davis_drag(v_t, self.n)) / self.mass  # (6)
        return d_omega, d_v

    def advance(self, t_end: float, torque_start: np.ndarray, torque_end: np.ndarray) -> None:
        """Integrate from the current time to t_end [s]; the motor torque T_m [N m] of each
        axle moves linearly from torque_start to torque_end over the interval (a ramp, or a
        zero-order hold when both are equal)."""
        h, curve = self.h, self._curve
        t_start = self.time
        span = t_end - t_start
        if span <= 0.0:
            return
        torque_rate = (np.asarray(torque_end, float) - torque_start) / span
        while self.time < t_end - 1e-12:
            dt = min(h, t_end - self.time)
            t = self.time
            tq0 = torque_start + torque_rate * (t - t_start)
            tq1 = tq0 + torque_rate * (0.5 * dt)
            tq2 = tq0 + torque_rate * dt
            w0, v0 = self.omega, self.train_speed
            a1, b1 = self._derivatives(w0, v0, tq0, curve)
            a2, b2 = self._derivatives(w0 + 0.5 * dt * a1, v0 + 0.5 * dt * b1, tq1, curve)
            a3, b3 = self._derivatives(w0 + 0.5 * dt * a2, v0 + 0.5 * dt * b2, tq1, curve)
            a4, b4 = self._derivatives(w0 + dt * a3, v0 + dt * b3, tq2, curve)
            # theta' = omega and x' = v_t are linear in the speeds: their RK4 increments are
            # the Simpson sums of the speed stages.
            self.theta = self.theta + dt / 6.0 * (6.0 * w0 + dt * (a1 + a2 + a3))
            travelled = dt / 6.0 * (6.0 * v0 + dt * (b1 + b2 + b3))
            self.position += travelled
            self.omega = w0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            self.train_speed = v0 + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            self.time = t + dt
            self.last_torque = tq2
            self._free_distance -= travelled
            if self._free_distance <= 0.0 or self.track.blending():
                curve = self._curve = self.track.curve(self.axle_positions())
                self._free_distance = self.track.next_boundary(self.axle_positions())

    def lay_patch(self, patch: RailPatch) -> None:
        """Add a rail patch ahead of (or under) the train during the run."""
        self.track.add(patch)
        self._curve = self.track.curve(self.axle_positions())
        self._free_distance = self.track.next_boundary(self.axle_positions())

    def truth(self) -> PlantTruth:
        """Ground truth at the current time, with exact time derivatives of mu and T_L."""
        _v, curve = self.vehicle, self._curve
        torque = self.last_torque
        v_t, omega = self.train_speed, self.omega
        v_s = omega * self.k_speed - v_t
        mu = curve.mu(v_s, v_t)
        d_omega, d_v = self._derivatives(omega, v_t, torque, curve)
        slope = curve.slope(v_s, v_t)
        blend_rate = np.where((curve.weight < 1.0), v_t / self.track.blend_length, 0.0)
        mu_dot = (slope * (d_omega * self.k_speed - d_v)
                  + curve.d_mu_d_train_speed(v_s, v_t) * d_v
                  + curve.d_mu_d_weight(v_s, v_t) * blend_rate)
        return PlantTruth(
            time=self.time, mu=mu, mu_dot=mu_dot, load_torque=mu * self.k_torque,
            load_torque_dot=mu_dot * self.k_torque, motor_torque=np.array(torque, float),
            motor_angle=self.theta.copy(), motor_speed=omega.copy(),
            wheel_speed=omega * self.k_speed, creep_speed=v_s, slope=slope,
            mu_max=self._mu_max(curve, v_t), rail_condition=self.track.labels(),
            train_speed=v_t)

    def _mu_max(self, curve: BlendedCurve, v_t: float) -> np.ndarray:
        key = (id(curve), tuple(curve.weight), round(v_t * 2.0) / 2.0)
        if self._peak_cache is None or self._peak_cache[0] != key:
            self._peak_cache = (key, curve.peak(v_t)[1])
        return self._peak_cache[1]
