"""Any estimator over a block of samples: its per-axle step, the weight transfer, the peak flag
on converged axles and the divergence watch, in one compiled loop."""

from __future__ import annotations

import math

import numpy as np

from adhesion_sensor.core.kernels.baselines import baseline_axle, baseline_hold
from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.flag import peak_axle, reset_flag
from adhesion_sensor.core.kernels.layout import (
    ACCEL,
    CONVERGED,
    DIVERGED,
    FLAG,
    L_SHARE,
    L_WEIGHT,
    MU,
    MU_DOT,
    OUT_ROWS,
    PEAK,
    SMO_IMPLICIT,
    TORQUE_RATE,
    TORQUE_SURGE,
)
from adhesion_sensor.core.kernels.smo import smo_axle, smo_hold, smo_implicit_axle
from adhesion_sensor.core.kernels.start import reset_start
from adhesion_sensor.core.kernels.watch import diverged, finite_outputs


@jit
def weight_transfer(rows, load):
    """mu and d(mu)/dt of every axle of one sample (``rows``, axles x OUT_ROWS, filled with
    the static axle load) on its dynamic normal load. The total adhesion force of the axles
    F = sum W_j g mu_j [N] (the same as sum T_L,j R_g / r) loads axle i with
    N_i = W_i g rho_i, rho_i = 1 + s_i F (s_i = c_i / (1000 W_i), ``layout.LOAD_ROWS``), so
    by (9)-(10) mu_i = mu_static,i / rho_i and
    d(mu_i)/dt = (d(mu_static,i)/dt - mu_i s_i dF/dt) / rho_i. Axles without a finite mu do
    not count in F; rho is kept >= 0.1 (a weight transfer is refused beyond half the load at
    mu 0.6, ``AxleParameters``)."""
    force = 0.0
    rate = 0.0
    for i in range(rows.shape[0]):
        if math.isfinite(rows[i, MU]) and math.isfinite(rows[i, MU_DOT]):
            force += load[L_WEIGHT, i] * rows[i, MU]
            rate += load[L_WEIGHT, i] * rows[i, MU_DOT]
    for i in range(rows.shape[0]):
        ratio = max(1.0 + load[L_SHARE, i] * force, 0.1)
        mu = rows[i, MU] / ratio
        rows[i, MU_DOT] = (rows[i, MU_DOT] - mu * load[L_SHARE, i] * rate) / ratio
        rows[i, MU] = mu


@jit
def estimator_run(observer, flag, watch, samples, out):
    """The estimator ``observer`` (a ``layout.Observer``: its kind in ``ESTIMATOR_KINDS``, its
    state, the shared start-up and flag signals, the gains ``GAINS``, the weight transfer
    ``LOAD_ROWS``) and, if ``flag.on``, the peak flag (``layout.Flag``) on converged axles,
    over a block of ``samples`` (``layout.Samples``, (m, n)); out (m, len(OUT_ROWS), n). Each
    sample runs every axle's estimator, then the weight transfer (``weight_transfer``, when
    any axle has one), then each axle's flag and watch. An axle whose residual diverges
    (``diverged`` with the ``layout.Watch``) is reset: not converged, no flag, DIVERGED set on
    that sample."""
    kind, s, base, g, load = observer
    f, c, with_flag = flag
    over, bound, needed = watch
    theta, torque, dt, active = samples
    m, n = theta.shape
    rows = np.empty((n, len(OUT_ROWS)))
    work = np.empty((3, 4, 4))
    smo = kind <= SMO_IMPLICIT
    implicit = kind == SMO_IMPLICIT
    transfer = False
    for i in range(n):
        transfer = transfer or load[L_SHARE, i] != 0.0
    for k in range(m):
        for i in range(n):
            row = rows[i]
            if active[k, i] and smo and implicit:
                smo_implicit_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            elif active[k, i] and smo:
                smo_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            elif active[k, i]:
                baseline_axle(kind, s, base, g, i, theta[k, i], torque[k, i], dt[k, i], work,
                              row)
            elif smo:
                smo_hold(s, base, g, i, implicit, row)
            else:
                baseline_hold(kind, s, base, g, i, row)
        if transfer:
            weight_transfer(rows, load)
        for i in range(n):
            row = rows[i]
            if with_flag:
                # a non-finite estimate is no evidence: the watch below resets the axle
                if active[k, i] and row[CONVERGED] == 1.0 and finite_outputs(row):
                    peak_axle(f, c, i, row[MU], row[MU_DOT], row[ACCEL], row[TORQUE_RATE],
                              row[TORQUE_SURGE], torque[k, i], dt[k, i])
                row[PEAK] = 1.0 if f[FLAG, i] == 1.0 and row[CONVERGED] == 1.0 else 0.0
            else:
                row[PEAK] = 0.0
            row[DIVERGED] = 0.0
            if active[k, i] and diverged(over, i, row, bound[i], needed):
                reset_start(base, i)
                if with_flag:
                    reset_flag(f, i)
                row[CONVERGED] = row[PEAK] = 0.0
                row[DIVERGED] = 1.0
            for r in range(len(OUT_ROWS)):
                out[k, r, i] = row[r]
