"""Compiled RK4 integrator of the wheel-rail plant, paper eqs. (1)-(6) (numba, as the estimator
kernels: without numba the same Python runs, slower).

The adhesion formulas are those of ``adhesion_curves`` compiled as they are; ``Plant`` (physics)
owns the state and the rail schedule and calls ``advance`` between rail-patch boundaries.
"""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels import jit_calling
from adhesion_sim import adhesion_curves
from adhesion_sim.adhesion_curves import ADHESION_MODELS, exponential_mu, magic_mu, polach_mu

#: the kernels below call the adhesion formulas: their cache follows that file too
jit = jit_calling(adhesion_curves)

#: Model ids of the kernel (``axle_mu``), by registry name.
MODEL_IDS = {name: model.kernel_id for name, model in ADHESION_MODELS.items()}

#: Constant vector of ``derivatives``.
CONSTANTS = ("k_speed", "k_torque", "motor_inertia", "normal_force", "mass", "davis_a",
             "davis_b", "davis_c", "grade_accel")

_exponential = jit(exponential_mu)
_polach = jit(polach_mu)
_magic = jit(magic_mu)


@jit
def axle_mu(model, p, i, v_s, v_t):
    """mu of axle i at creep speed v_s and train speed v_t [m/s]; p (6, n) curve parameters."""
    if model == 0:
        return _exponential(v_s, p[0, i], p[1, i], p[2, i], p[3, i])
    if model == 1:
        return _polach(v_s, v_t, p[0, i], p[1, i], p[2, i], p[3, i], p[4, i], p[5, i])
    return _magic(v_s, p[0, i], p[1, i], p[2, i], p[3, i])


#: [m/s] wheel speed below which an electric brake fades (the motor torque against the
#: rotation falls linearly to 0 at standstill): a drive brakes a wheel down, it does not drive
#: it backwards
BRAKE_FADE_SPEED = 0.3


@jit
def applied_torque(torque, omega, k_speed):
    """The motor torque [N m] the drive applies at motor speed omega [rad/s] for the scheduled
    ``torque``: as scheduled, but a braking torque (against the rotation) fades below
    BRAKE_FADE_SPEED of wheel speed."""
    if torque * omega >= 0.0:
        return torque
    return torque * min(abs(omega * k_speed) / BRAKE_FADE_SPEED, 1.0)


@jit
def adhesion_force(mu, normal_force, transfer):
    """Total adhesion force F [N] of the axles with adhesion coefficients ``mu`` when axle i
    carries N_i = W g + transfer[i] F (weight transfer, ``transfer`` [-] summing to 0):
    F = sum mu_i N_i = W g sum mu / (1 - sum mu_i transfer[i])."""
    total, shifted = 0.0, 0.0
    for i in range(mu.size):
        total += mu[i]
        shifted += mu[i] * transfer[i]
    return normal_force * total / (1.0 - shifted)


@jit
def derivatives(omega, v_t, torque, model, p_from, p_to, weight, c, transfer, d_omega,
                scheduled=True):
    """d(omega)/dt of every axle into d_omega [rad/s^2]; returns dv_t/dt [m/s^2]. ``torque``:
    the scheduled motor torque (the drive applies it by ``applied_torque``), or with
    ``scheduled`` false the torque as applied.

    (1) v_s = v_d - v_t with v_d = omega r / R_g; (2), (4) T_L = mu(v_s) N r / R_g with mu
    blended (1 - w) mu_from + w mu_to and N = W g, or with weight transfer (``transfer`` not
    empty) N_i = W g + transfer[i] F (``adhesion_force``); (3) J_m d(omega)/dt = T_m - T_L;
    (6) M dv_t/dt = sum(F_s) - F_d(v_t) - M g sin(gradient), F_d = n (a sgn~(v) + b v +
    c v |v|)."""
    k_speed, k_torque, inertia, normal_force, mass = c[0], c[1], c[2], c[3], c[4]
    n = omega.size
    traction = 0.0
    for i in range(n):
        v_s = omega[i] * k_speed - v_t
        mu = axle_mu(model, p_to, i, v_s, v_t)
        w = weight[i]
        if w < 1.0:
            mu = (1.0 - w) * axle_mu(model, p_from, i, v_s, v_t) + w * mu
        d_omega[i] = mu
        traction += mu
    if transfer.size == 0:
        for i in range(n):
            applied = applied_torque(torque[i], omega[i], k_speed) if scheduled else torque[i]
            d_omega[i] = (applied - d_omega[i] * k_torque) / inertia
        force = traction * normal_force
    else:
        force = adhesion_force(d_omega, normal_force, transfer)
        for i in range(n):
            load = max(normal_force + transfer[i] * force, 0.0)
            applied = applied_torque(torque[i], omega[i], k_speed) if scheduled else torque[i]
            d_omega[i] = (applied - d_omega[i] * load * k_speed) / inertia
    drag = n * (math.tanh(v_t / 0.05) * c[5] + c[6] * v_t + c[7] * v_t * abs(v_t))
    return (force - drag) / mass - c[8]


@jit
def blend_weights(position, offsets, starts, blend_length, weight):
    """Weight of the newer rail condition under each axle (0 at a patch start, 1 after
    ``blend_length`` [m]); axles whose patch has no finite start get 1."""
    blending = False
    for i in range(offsets.size):
        if math.isinf(starts[i]):
            weight[i] = 1.0
        else:
            weight[i] = min(1.0, max(0.0, (position + offsets[i] - starts[i]) / blend_length))
        blending = blending or weight[i] < 1.0
    return blending


@jit
def blended_mu(model, p_from, p_to, weight, i, v_s, v_t):
    """mu of axle i on its blended curve."""
    mu = axle_mu(model, p_to, i, v_s, v_t)
    w = weight[i]
    if w < 1.0:
        mu = (1.0 - w) * axle_mu(model, p_from, i, v_s, v_t) + w * mu
    return mu


@jit
def blended_slope(model, p_from, p_to, weight, i, v_s, v_t, step):
    """d(mu)/dv_s [s/m] of axle i on its blended curve, by central differences of ``step``."""
    return (blended_mu(model, p_from, p_to, weight, i, v_s + step, v_t)
            - blended_mu(model, p_from, p_to, weight, i, v_s - step, v_t)) / (2.0 * step)


#: RK4 is stable on y' = -lambda y for h lambda < 2.785; past RK4_GUARD the step is shortened
#: to 1/lambda (``stable_step``)
RK4_GUARD = 2.0
#: steps between two checks of the stiffness within one ``advance`` call
GUARD_EVERY = 16


@jit
def stable_step(omega, v_t, torque, model, p_from, p_to, weight, c, transfer, h, scratch):
    """The integration step [s] for the state: ``h``, unless h lambda > RK4_GUARD, lambda being
    the largest d(d omega/dt)/d(omega) of the axles [1/s] (the creep's own stiffness by eqs.
    (1)-(4): |d(mu)/dv_s| N_i k_speed^2 / J_m, plus a fading brake's), then 1/lambda. A train
    slowing under its design speed meets a steeper curve (Polach's creep ratio grows as
    1/v_t), where a fixed step would ring at the edge of RK4's stability. ``scratch``: an
    array of one value per axle it may overwrite."""
    k_speed, k_torque, inertia, normal_force = c[0], c[1], c[2], c[3]
    force = 0.0
    if transfer.size:
        for i in range(omega.size):
            scratch[i] = blended_mu(model, p_from, p_to, weight, i, omega[i] * k_speed - v_t,
                                    v_t)
        force = adhesion_force(scratch, normal_force, transfer)
    stiffness = 0.0
    for i in range(omega.size):
        v_s = omega[i] * k_speed - v_t
        slope = abs(blended_slope(model, p_from, p_to, weight, i, v_s, v_t, 1e-5))
        load = k_torque if transfer.size == 0 else \
            max(normal_force + transfer[i] * force, 0.0) * k_speed
        axle = slope * k_speed * load / inertia
        if torque[i] * omega[i] < 0.0 and abs(omega[i] * k_speed) < BRAKE_FADE_SPEED:
            axle += abs(torque[i]) * k_speed / (BRAKE_FADE_SPEED * inertia)
        stiffness = max(stiffness, axle)
    return h if h * stiffness <= RK4_GUARD else 1.0 / stiffness


@jit
def advance(state, theta, omega, last_torque, t_end, h, t_start, torque_start, torque_rate,
            model, p_from, p_to, offsets, starts, blend_length, c, transfer, free_distance):
    """RK4 from state = [time, position, train_speed] to t_end [s] with T_m moving linearly from
    torque_start at t_start at torque_rate [N m/s], at the fixed step h, shortened where the
    state is too stiff for it (``stable_step``, checked every GUARD_EVERY steps); stops early
    once the train has travelled ``free_distance`` [m] (an axle reached a new patch). theta,
    omega, last_torque and state are updated in place; returns True if it stopped early."""
    n = theta.size
    weight = omega.copy()
    a1, a2, a3, a4 = omega.copy(), omega.copy(), omega.copy(), omega.copy()
    tq0, tq1, tq2, w = omega.copy(), omega.copy(), omega.copy(), omega.copy()
    travelled_total = 0.0
    blending = blend_weights(state[1], offsets, starts, blend_length, weight)
    steps = 0
    step = h
    while state[0] < t_end - 1e-12:
        t = state[0]
        for i in range(n):
            tq0[i] = torque_start[i] + torque_rate[i] * (t - t_start)
        if steps % GUARD_EVERY == 0:
            step = stable_step(omega, state[2], tq0, model, p_from, p_to, weight, c, transfer,
                               h, w)
        steps += 1
        dt = min(step, t_end - t)
        for i in range(n):
            tq1[i] = tq0[i] + torque_rate[i] * (0.5 * dt)
            tq2[i] = tq0[i] + torque_rate[i] * dt
        v0 = state[2]
        b1 = derivatives(omega, v0, tq0, model, p_from, p_to, weight, c, transfer, a1)
        for i in range(n):
            w[i] = omega[i] + 0.5 * dt * a1[i]
        b2 = derivatives(w, v0 + 0.5 * dt * b1, tq1, model, p_from, p_to, weight, c, transfer,
                         a2)
        for i in range(n):
            w[i] = omega[i] + 0.5 * dt * a2[i]
        b3 = derivatives(w, v0 + 0.5 * dt * b2, tq1, model, p_from, p_to, weight, c, transfer,
                         a3)
        for i in range(n):
            w[i] = omega[i] + dt * a3[i]
        b4 = derivatives(w, v0 + dt * b3, tq2, model, p_from, p_to, weight, c, transfer, a4)
        # theta' = omega and x' = v_t are linear in the speeds: their RK4 increments are the
        # Simpson sums of the speed stages.
        for i in range(n):
            theta[i] += dt / 6.0 * (6.0 * omega[i] + dt * (a1[i] + a2[i] + a3[i]))
            omega[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
            last_torque[i] = applied_torque(tq2[i], omega[i], c[0])
        travelled = dt / 6.0 * (6.0 * v0 + dt * (b1 + b2 + b3))
        state[1] += travelled
        state[2] = v0 + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        state[0] = t + dt
        travelled_total += travelled
        if travelled_total >= free_distance:
            return True
        if blending:
            blending = blend_weights(state[1], offsets, starts, blend_length, weight)
    return False


@jit
def truth(omega, v_t, torque, model, p_from, p_to, weight, c, transfer, blend_length, out):
    """Ground truth of every axle into out rows (mu, d(mu)/dt [1/s], slope d(mu)/dv_s [s/m],
    creep speed [m/s]) at the motor torque ``torque`` as applied (``last_torque``); returns
    dv_t/dt. d(mu)/dt = slope dv_s/dt + d(mu)/dv_t dv_t/dt + d(mu)/dw dw/dt, the partial
    derivatives by central differences of 1e-5 m/s."""
    n = omega.size
    d_omega = omega.copy()
    d_v = derivatives(omega, v_t, torque, model, p_from, p_to, weight, c, transfer, d_omega,
                      False)
    step = 1e-5
    for i in range(n):
        v_s = omega[i] * c[0] - v_t
        mu = blended_mu(model, p_from, p_to, weight, i, v_s, v_t)
        slope = blended_slope(model, p_from, p_to, weight, i, v_s, v_t, step)
        rate = slope * (d_omega[i] * c[0] - d_v)
        if model == 1:
            rate += (blended_mu(model, p_from, p_to, weight, i, v_s, v_t + step)
                     - blended_mu(model, p_from, p_to, weight, i, v_s, v_t - step)) \
                / (2.0 * step) * d_v
        if weight[i] < 1.0:
            rate += (axle_mu(model, p_to, i, v_s, v_t) - axle_mu(model, p_from, i, v_s, v_t)) \
                * v_t / blend_length
        out[0, i], out[1, i], out[2, i], out[3, i] = mu, rate, slope, v_s
    return d_v


@jit
def advance_samples(state, theta, omega, last_torque, t_ends, torque_ends, torque_start, h,
                    model, p_from, p_to, offsets, starts, upper, blend_length, c, transfer,
                    out_state, out_theta, out_omega, out_torque, out_weight, out_truth):
    """Consecutive publish periods in one call, each exactly as ``physics.Plant.advance``
    integrates it: period k ends at t_ends[k] [s] with the motor torque moving linearly from
    the previous period's end (torque_start for the first) to torque_ends[k] [N m]. After each
    period its state goes to out_state[k] (time, position, train speed), out_theta/omega/
    torque[k], the blend weight of each axle (as ``RailTrack.curve`` computes it) to
    out_weight[k] and its ground truth rows (``truth``) to out_truth[k]. Stops where Python
    must decide: before a period that starts off the rail segment (starts, upper [m] per
    axle), or inside/at the end of one whose integration reached the next patch. Returns
    (periods recorded, True if the next one was started)."""
    n = theta.size
    start = torque_start.copy()
    rate = torque_start.copy()
    for k in range(t_ends.size):
        position = state[1]
        free = math.inf
        for i in range(n):
            x = position + offsets[i]
            if not (x >= starts[i] and x < upper[i]):
                return k, False
            free = min(free, upper[i] - x)
        t_start = state[0]
        span = t_ends[k] - t_start
        for i in range(n):
            rate[i] = (torque_ends[k, i] - start[i]) / span
        if advance(state, theta, omega, last_torque, t_ends[k], h, t_start, start, rate, model,
                   p_from, p_to, offsets, starts, blend_length, c, transfer, free):
            return k, True
        out_state[k, 0], out_state[k, 1], out_state[k, 2] = state[0], state[1], state[2]
        for i in range(n):
            out_theta[k, i] = theta[i]
            out_omega[k, i] = omega[i]
            out_torque[k, i] = last_torque[i]
            start[i] = torque_ends[k, i]
            out_weight[k, i] = min(1.0, (state[1] + offsets[i] - starts[i]) / blend_length)
        truth(omega, state[2], last_torque, model, p_from, p_to, out_weight[k], c, transfer,
              blend_length, out_truth[k])
    return t_ends.size, False
